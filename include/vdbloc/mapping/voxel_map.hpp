/// @file voxel_map.hpp
/// @brief Point-cloud mapping: scans accumulated by their poses into a voxel map that keeps at most
/// a few points per voxel and drops near-duplicates, exported as a cloud (PCD/PLY) or straight to
/// the NanoVDB level set (vdbloc/map/level_set_map.hpp); and the projection of a 3D map to a 2D
/// occupancy grid (ROS map_server PGM + YAML) for the 2D localizers.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "vdbloc/core/point_cloud.hpp"
#include "vdbloc/core/pose.hpp"

namespace vdbloc {

/// Settings of VoxelMap.
struct VoxelMapSettings {
  double voxel_m = 0.1;                ///< voxel edge
  int max_points_per_voxel = 4;        ///< cap: later points of a full voxel are dropped
  double min_point_distance_m = 0.03;  ///< de-duplication: a point this close to one already in its voxel is dropped
  double min_range_m = 0.5;            ///< scan points nearer than this to the sensor are dropped (robot body)
  double max_range_m = 80.0;           ///< and farther (stray returns at hundreds of metres)
};

/// Counters of VoxelMap::insert() calls.
struct VoxelMapStats {
  std::size_t scans = 0;
  std::size_t points_in = 0;       ///< points offered
  std::size_t points_kept = 0;     ///< points stored
  std::size_t dropped_range = 0;   ///< outside [min_range, max_range]
  std::size_t dropped_non_finite = 0;
  std::size_t dropped_duplicate = 0;
  std::size_t dropped_full = 0;    ///< voxel already had max_points_per_voxel
};

/// A sparse voxel map of points (hash map of voxels, each a small list of points with intensity).
class VoxelMap {
public:
  explicit VoxelMap(const VoxelMapSettings& settings = {});
  ~VoxelMap();
  VoxelMap(VoxelMap&&) noexcept;
  VoxelMap& operator=(VoxelMap&&) noexcept;

  /// Transforms a scan (sensor frame) by T_world_sensor and inserts its points. Returns the points
  /// kept. Throws InvalidInput for a non-finite pose.
  std::size_t insert(const PointCloud& scan, const Pose3& T_world_sensor);
  std::size_t numPoints() const noexcept;
  std::size_t numVoxels() const noexcept;
  const VoxelMapStats& stats() const noexcept;
  const VoxelMapSettings& settings() const noexcept;
  /// All points (frame "map"), with intensity when every inserted scan had it. Deterministic order
  /// (sorted by voxel key, then insertion).
  PointCloud toCloud() const;

private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Scans of a folder (*.pcd, *.ply, *.bin sorted by name), one pose per scan, accumulated.
struct AccumulateOptions {
  VoxelMapSettings map;      ///< voxel map settings
  std::size_t first = 0;     ///< first scan index
  std::size_t count = 0;     ///< 0 = all
  std::size_t every = 1;     ///< use every n-th scan
};
/// Reads the poses (TUM, KITTI or BALM by detection, T_world_sensor), pairs the i-th pose with the
/// i-th scan file and accumulates. Throws IoError / InvalidInput (no scans, count mismatch).
VoxelMap accumulateScans(const std::string& scan_dir, const std::string& poses_path, const AccumulateOptions& options = {});

/// Settings of projectTo2d().
struct Projection2dSettings {
  double resolution_m = 0.05;        ///< grid cell
  double ground_cell_m = 1.0;        ///< ground height: per cell of this size a low z percentile, then the 3x3 minimum
  double ground_percentile = 0.05;   ///< that percentile (robust to stray points below the ground)
  double ground_tolerance_m = 0.15;  ///< points this close above the ground are ground (free space)
  double obstacle_min_m = 0.2;       ///< points from this height above the ground ...
  double obstacle_max_m = 2.0;       ///< ... up to this one are obstacles (a robot's height)
  int min_obstacle_points = 1;       ///< points an obstacle cell needs
  double margin_m = 0.5;             ///< grid border around the map
};

/// Counts of projectTo2d().
struct Projection2dStats {
  int width = 0, height = 0;
  std::size_t occupied = 0, free = 0, unknown = 0;
  std::size_t ground_points = 0, obstacle_points = 0, other_points = 0;
};

/// Projects a 3D map (z up) to a 2D grid and writes it as map_server YAML + PGM (same stem):
/// cells with obstacle points are occupied, cells with only ground points free, the rest unknown.
/// Throws InvalidInput for an empty map or bad settings, IoError if it cannot write.
Projection2dStats projectTo2d(const PointCloud& map, const std::string& yaml_path, const Projection2dSettings& settings = {});

}  // namespace vdbloc
