/// @file time_sync.hpp
/// @brief Synchronisation of two sensor streams at different rates (e.g. a 40 Hz 2D lidar and a
/// 30 Hz depth camera): one-to-one nearest-timestamp pairing within a tolerance, with statistics of
/// what was paired and dropped, and motion compensation between the paired stamps by pose
/// interpolation of the base trajectory.
#pragma once

#include <cstddef>
#include <vector>

#include "vdbloc/core/point_cloud.hpp"
#include "vdbloc/core/pose.hpp"

namespace vdbloc {

/// Settings of pairNearest().
struct SyncSettings {
  double tolerance_s = 0.0125;  ///< largest |t_a - t_b| of a pair [s] (default: half a 40 Hz period)
  bool one_to_one = true;       ///< each stamp of either stream is used at most once
};

/// A pair: indices into the two stamp lists and t_b - t_a.
struct SyncPair {
  std::size_t a = 0;
  std::size_t b = 0;
  double dt_s = 0.0;
};

/// What pairNearest() did.
struct SyncStats {
  std::size_t a_total = 0, b_total = 0;
  std::size_t paired = 0;
  std::size_t a_dropped = 0;   ///< stamps of stream a without a partner
  std::size_t b_unused = 0;    ///< stamps of stream b without a partner
  double mean_abs_dt_s = 0.0;  ///< over the pairs
  double max_abs_dt_s = 0.0;
};

/// Pairs each stamp of `a` with the nearest stamp of `b` within the tolerance. With one_to_one,
/// candidate pairs are taken in order of increasing |dt| so that each stamp joins at most one pair.
/// Stamps must be finite and sorted ascending (InvalidInput otherwise). Pairs come sorted by `a`.
std::vector<SyncPair> pairNearest(const std::vector<double>& a, const std::vector<double>& b,
                                  const SyncSettings& settings = {}, SyncStats* stats = nullptr);

/// Motion of the base between two stamps, from a trajectory of T_world_base poses (interpolated,
/// clamped at the ends): returns T_base(t_to)_base(t_from), which maps points expressed in the base
/// frame at t_from into the base frame at t_to.
Pose3 baseMotion(const Trajectory& T_world_base, double t_from, double t_to);

/// Points of a sensor measured at `t_sensor` expressed in the base frame at `t_ref`:
/// p = T_base(t_ref)_base(t_sensor) * T_base_sensor * p_sensor.
PointCloud toBaseAt(const PointCloud& sensor_cloud, const Pose3& T_base_sensor, const Trajectory& T_world_base,
                    double t_sensor, double t_ref);

}  // namespace vdbloc
