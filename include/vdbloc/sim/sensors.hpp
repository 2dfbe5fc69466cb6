/// @file sensors.hpp
/// @brief Simulated range sensors on an analytic Scene: a terrestrial laser scanner survey (the prior
/// map, like a Trimble X7 campaign: several stations, dense spherical scans, millimetre noise,
/// natural occlusion shadows) and spinning LiDAR scans with a SensorModel (beam elevations,
/// columns, ray order `beam * columns + column`, range limits, range noise, dropouts).
///
/// Every ray is intersected exactly with the scene's primitives. Random draws are counter-based per
/// (key, ray), so results do not depend on thread count or scheduling.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include "vdbloc/core/point_cloud.hpp"
#include "vdbloc/core/pose.hpp"
#include "vdbloc/sensor/sensor_model.hpp"
#include "vdbloc/sim/scene.hpp"

namespace vdbloc::sim {

/// Progress callback: fraction done in [0, 1].
using ProgressFn = std::function<void(double)>;

/// Terrestrial laser scanner survey parameters.
struct SurveySettings {
  double azimuth_step_deg = 0.3;     ///< horizontal angular step [deg] (5 cm spacing at 10 m)
  double elevation_step_deg = 0.3;   ///< vertical angular step [deg]
  double elevation_min_deg = -55.0;  ///< lowest beam (the tripod blocks below) [deg]
  double elevation_max_deg = 90.0;   ///< highest beam [deg]
  double min_range_m = 0.6;          ///< returns closer than this are dropped [m]
  double max_range_m = 80.0;         ///< [m]
  double range_noise_sigma_m = 0.002;///< Gaussian range noise [m]
  double max_incidence_deg = 85.0;   ///< grazing returns beyond this incidence angle are lost [deg]
  double voxel_m = 0.05;             ///< the merged survey is thinned to one point per voxel of this edge [m]
                                     ///< (0.05 keeps the default map near 2 M points; 0 = no thinning)
};

/// One station: points in the world frame (x y z, intensity in [0, 255]), unthinned.
PointCloud simulateStation(const Scene& scene, const Eigen::Vector3d& station_world, const SurveySettings& settings,
                           std::uint64_t key);

/// Every station, merged in the world frame and thinned (voxel centroid, settings.voxel_m).
/// Throws InvalidInput for bad settings or no stations.
PointCloud simulateSurvey(const Scene& scene, const std::vector<Eigen::Vector3d>& stations, const SurveySettings& settings,
                          std::uint64_t seed, const ProgressFn& progress = {});

/// LiDAR scan simulation settings.
struct ScanSettings {
  /// false (default): every ray of a scan is cast from the pose at the scan stamp and time_offset is
  /// 0 for all points. true: ray of column c is cast from the pose at stamp + c / (columns * rate)
  /// (sweep starts at the stamp), points are expressed in the sensor frame at the stamp (as a real
  /// spinning sensor reports them, i.e. distorted by the motion) and time_offset holds the firing
  /// time relative to the stamp.
  bool motion_distortion = false;
  double max_incidence_deg = 88.0;   ///< grazing returns beyond this incidence angle are lost [deg]
  float intensity_scale = 255.f;     ///< intensity = scale * reflectivity * |cos(incidence)|
};

/// One scan. `T_world_lidar_at(t)` gives the sensor pose at absolute time t. The scene list is
/// searched for the nearest hit (static site + per-scan dynamic objects). Points are in the sensor
/// frame, in ray order, with intensity, ring (= beam) and time_offset; rays without a return
/// (no hit, out of range, dropout, grazing) produce no point. Throws InvalidInput for a sensor
/// model that is not a spinning LiDAR or planar scanner, or that fails validate().
PointCloud simulateScan(const std::vector<const Scene*>& scenes, const SensorModel& sensor,
                        const std::function<Pose3(double)>& T_world_lidar_at, double stamp, const ScanSettings& settings,
                        std::uint64_t key);

}  // namespace vdbloc::sim
