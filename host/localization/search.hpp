// Internal: candidate pose grids and their scoring by batched virtual scans (re-localization and
// global initialization of the Localizer).
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <optional>
#include <vector>

#include "vdbloc/core/point_cloud.hpp"
#include "vdbloc/core/pose.hpp"

namespace vdbloc {
class VirtualScanner;
}

namespace vdbloc::search {

/// Scan rays in the sensor frame: unit directions and measured ranges.
struct ScanRays {
  std::vector<Eigen::Vector3f> dirs;
  std::vector<float> ranges;
  std::size_t size() const noexcept { return dirs.size(); }
};

/// Up to n rays from the cloud (evenly spaced by index; points at the origin are skipped).
ScanRays sampleRays(const PointCloud& scan_lidar, std::size_t n);

/// A horizontal grid of positions (disc of radius_m, step_m) times yaw offsets (+/- yaw_range_rad
/// by yaw_step_rad; a range of pi gives the full circle without duplicates).
struct GridSpec {
  double radius_m = 0.0;
  double step_m = 1.0;
  double yaw_range_rad = 0.0;
  double yaw_step_rad = 1.0;
};

/// Candidates around each centre: positions offset in world x/y, yaw rotated about world z; roll,
/// pitch and height are the centre's.
std::vector<Pose3> gridCandidates(const std::vector<Pose3>& centers, const GridSpec& spec);
/// Candidates over an x/y box at height z, roll = pitch = 0 (global initialization).
std::vector<Pose3> boxCandidates(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, double z, const GridSpec& spec);

/// Height of the sensor at T above the map surface straight below it (a ray cast down, up to
/// max_m); nullopt when nothing is hit.
std::optional<double> groundClearance(const VirtualScanner& scanner, const Pose3& T, double max_m = 5.0);
/// Candidates that follow the map surface: at each distinct position of `cands` (candidates of one
/// position consecutive, as gridCandidates emits them) a ray is cast down from probe_m above it, and
/// that position's candidates are repeated at `clearance_m` above the surface hit when that height
/// differs from theirs by more than 0.1 m (stairs, ramps, platforms). Returns only the new ones.
std::vector<Pose3> terrainCandidates(const VirtualScanner& scanner, const std::vector<Pose3>& cands, double clearance_m,
                                     double probe_m);

/// Candidates tilted like the map surface: for each candidate the surface height is sampled (rays
/// cast down from probe_m above) at its position and half_base_m ahead of and behind it along its
/// heading; the surface's pitch along the heading plus `mount_pitch_rad` (the sensor's pitch over
/// the surface, e.g. measured at the last good pose with surfacePitch) gives the pitch of a new
/// candidate (roll 0, same yaw, `clearance_m` above the surface) when it differs from the
/// candidate's by more than min_diff_rad (a kidnapping from a staircase onto a landing: the
/// prediction's pitch is the stairs'). Returns only the new ones.
std::vector<Pose3> slopeCandidates(const VirtualScanner& scanner, const std::vector<Pose3>& cands, double clearance_m, double probe_m,
                                   double mount_pitch_rad, double half_base_m = 0.6, double min_diff_rad = 5.0 * M_PI / 180.0);
/// The map surface's pitch along T's heading (heights sampled as in slopeCandidates, probing from
/// probe_m above T); nullopt when a sample misses.
std::optional<double> surfacePitch(const VirtualScanner& scanner, const Pose3& T, double probe_m, double half_base_m = 0.6);

/// Casts the rays from every candidate (one castRays launch per chunk) and returns per candidate
/// the share of rays whose virtual range agrees with the measured one within tol_m.
std::vector<double> scoreCandidates(const VirtualScanner& scanner, const ScanRays& rays, const std::vector<Pose3>& cands,
                                    double tol_m, float min_range_m, float max_range_m);

struct Scored {
  Pose3 T = Pose3::Identity();
  double score = 0.0;
};
/// The k best candidates, best first, each at least min_separation_m (or one yaw step) from the
/// better ones kept (non-maximum suppression).
std::vector<Scored> topK(const std::vector<Pose3>& cands, const std::vector<double>& scores, std::size_t k,
                         double min_separation_m);

}  // namespace vdbloc::search
