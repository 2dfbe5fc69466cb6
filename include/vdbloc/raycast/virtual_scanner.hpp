/// @file virtual_scanner.hpp
/// @brief Virtual LiDAR: casts a sensor model's rays into a LevelSetMap at one pose or a batch of
/// poses, on CPU (TBB), CUDA or Vulkan, with sub-voxel hits and normals; and submap extraction
/// (the real map points a virtual scan sees, de-duplicated; radius crop as the baseline).
///
/// Ray order: result index = pose * rays_per_pose + ray, ray as in SensorModel (beam * columns +
/// column; camera v * width + u). Ranges are along the unit ray [m] (for a depth camera, depth =
/// range * direction.z()).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <vector>

#include "vdbloc/core/backend.hpp"
#include "vdbloc/core/point_cloud.hpp"
#include "vdbloc/core/pose.hpp"
#include "vdbloc/map/level_set_map.hpp"
#include "vdbloc/sensor/sensor_model.hpp"

namespace vdbloc {

/// What the raycaster computes and returns.
struct RaycastSettings {
  /// Sub-voxel zero crossing + shell correction. false: voxel-level hits, the naive NanoVDB
  /// ZeroCrossing-equivalent result: every ray ends at the first shell voxel it enters (grazing
  /// rays are not resolved). It holds for the submap too, on every backend: a voxel-level submap is
  /// the nearest map points of those voxels. Near the ground most rays then end at a brush of the
  /// shell within the minimum range (hdl_map, OS0-128 at the bench's poses: 253 submap points
  /// against 6,985 refined), so it is a baseline, not a cheaper submap.
  bool refine = true;
  bool want_points = true;     ///< fill point_sensor / point_map
  bool want_normals = true;    ///< fill normal_map
  bool want_map_points = true; ///< fill map_point (nearest map point index per hit)
  bool naive_zero_crossing = false;  ///< baseline: plain nanovdb::ZeroCrossing (voxel-quantised, no normal,
                                     ///< hits on the shell, i.e. biased short by w); for benchmarks
  /// Refined cast: a ray that has brushed the shell this many times without meeting the surface
  /// ends as a miss (1..255; default kern::kMaxBrushes = 8). Every backend applies it. A lower
  /// limit never adds a hit or moves one; it only ends grazing rays sooner. Those rays set the
  /// latency of a one-pose GPU cast (docs/raycast.md). hdl_map, OS0-128 x 4 poses: limit 4 drops
  /// 717 of 325,317 hits, limit 2 drops 2,354.
  int max_brushes = 8;
  static constexpr int kMaxBrushesUpperBound = 255;  ///< the largest max_brushes accepted
};

/// Per-ray results of one cast (one or many poses), structure of arrays.
struct ScanResult {
  std::size_t num_poses = 0;
  std::size_t rays_per_pose = 0;
  std::vector<std::uint8_t> hit;                 ///< 1 if the ray hit the map within [min, max] range
  std::vector<float> range_m;                    ///< range along the ray [m]; 0 when no hit
  std::vector<Eigen::Vector4f> point_sensor;     ///< hit point, sensor frame (x,y,z,1); zero when no hit
  std::vector<Eigen::Vector4f> point_map;        ///< hit point, map frame
  std::vector<Eigen::Vector4f> normal_map;       ///< unit surface normal (map frame), facing the sensor
  std::vector<std::int32_t> map_point;           ///< index into LevelSetMap::points(), -1 when no hit
  Backend backend = Backend::Cpu;                ///< backend that actually ran
  double ms = 0.0;                               ///< wall time of the cast (upload + kernel + download)
  double kernel_ms = 0.0;                        ///< the raycast alone: GPU kernel time from device timers
                                                 ///< (CUDA events; Vulkan: = ms); CPU: = ms

  std::size_t size() const noexcept { return hit.size(); }
  std::size_t hitCount() const noexcept;
  /// Hits of one pose as a cloud in the map frame, or the sensor frame (normals rotated by the
  /// inverse of T_world_sensor). Needs want_points.
  PointCloud hitCloud(std::size_t pose, bool in_map_frame, const Pose3& T_world_sensor) const;
};

/// A submap: real map points (indices into LevelSetMap::points(), ascending, unique) and the cloud.
struct Submap {
  std::vector<std::uint32_t> indices;
  PointCloud cloud;           ///< the map points (with normals), map frame
  std::size_t rays = 0;       ///< rays cast
  std::size_t hits = 0;       ///< rays that hit
  Backend backend = Backend::Cpu;
  double ms = 0.0;            ///< wall time (raycast + de-duplication + gather of the points)
  double kernel_ms = 0.0;     ///< CUDA: device time of raycast + de-duplication + compaction; else = ms
};

/// Casts a sensor model into a map. Holds the map resident on the chosen device across calls.
/// Not thread-safe for concurrent casts on a GPU backend (serialise or use one scanner per thread).
class VirtualScanner {
public:
  /// Throws BackendUnavailable for an explicit backend that is not built or has no device,
  /// InvalidInput for an invalid sensor model. Backend::Auto follows the backend rule.
  VirtualScanner(LevelSetMap map, SensorModel sensor, Backend backend = Backend::Auto,
                 RaycastSettings settings = {});
  ~VirtualScanner();
  VirtualScanner(VirtualScanner&&) noexcept;
  VirtualScanner& operator=(VirtualScanner&&) noexcept;

  Backend backend() const noexcept;           ///< resolved backend (never Auto)
  const SensorModel& sensor() const noexcept;
  const LevelSetMap& map() const noexcept;
  const RaycastSettings& settings() const noexcept;
  void setSettings(const RaycastSettings& s);

  /// One pose. Non-finite poses throw InvalidInput.
  ScanResult cast(const Pose3& T_world_sensor) const;
  /// Many poses in one launch (particle filters, pose search). Empty input gives an empty result.
  ScanResult castBatch(const std::vector<Pose3>& T_world_sensor) const;
  /// Arbitrary rays (map frame): origins and directions as float4; zero/NaN directions never hit.
  ScanResult castRays(const std::vector<Eigen::Vector4f>& origins, const std::vector<Eigen::Vector4f>& directions,
                      float min_range_m, float max_range_m) const;

  /// Raycast submap: the map points the virtual scan at this pose hits, de-duplicated (on the GPU
  /// for CUDA). The registration target for a scan taken at (near) this pose.
  Submap extractSubmap(const Pose3& T_world_sensor) const;

  struct Impl;

private:
  std::unique_ptr<Impl> impl_;
};

/// Radius-crop submap (baseline): every map point within radius_m of the pose's position.
Submap radiusCropSubmap(const LevelSetMap& map, const Pose3& T_world_sensor, float radius_m);

}  // namespace vdbloc
