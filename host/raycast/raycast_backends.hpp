// Internal: the raycast entry points of the GPU backends (kernels/raycast.cu, host/vulkan/raycast_vk.cpp).
#pragma once
#include "vdbloc/config.hpp"

#include <cstddef>
#include <cstdint>
#include <memory>
#include <cstring>
#include <string>
#include <vector>

#include "vdbloc/map/level_set_map.hpp"
#include "vdbloc/raycast/kernels/raycast_math.hpp"

namespace vdbloc::detail {

/// Host pointers for the per-ray outputs (n_poses * n_rays entries each; null = not wanted).
struct RayOutputs {
  std::uint8_t* hit = nullptr;
  float* range = nullptr;
  float* p_sensor = nullptr;  ///< float4
  float* p_map = nullptr;     ///< float4
  float* normal = nullptr;    ///< float4
  std::int32_t* map_point = nullptr;
  float* steps = nullptr;  ///< diagnostics: loop iterations per ray (Vulkan refined cast only; others leave it)
};

/// One batched cast: every pose with every direction of the table.
struct RayBatch {
  const kern::Rigid3f* poses = nullptr;  ///< sensor -> map
  std::size_t n_poses = 0;
  const float* dirs = nullptr;           ///< float4 sensor-frame directions
  std::size_t n_rays = 0;
  /// Nonzero: the owner's key for the contents of dirs (the same key always means the same table,
  /// so a device holding it skips the compare of the resident copy: 2 MB for OS0-128); 0: compare.
  std::uint64_t dirs_key = 0;
  float min_range = 0.f, max_range = 0.f;
  int mode = kern::kCastShell;
  kern::CastParams params;
};

/// The CPU march masks (kern::MarchMasks) of a FloatGrid and the storage they point into (bit n of
/// leaf l: value n < 0; bit n of lower node k: child leaf n exists with minimum < 0). masks stays
/// null for a grid without leaves. The masks point into the grid: keep it alive and unmoved.
struct MarchMaskStore {
  std::vector<std::uint64_t> leaf_neg, lower_neg;
  std::vector<std::uint8_t> lower_dist;  ///< kern::MarchMasks::lower_dist (4096 per lower node)
  std::vector<std::uint8_t> leaf_dist;   ///< kern::MarchMasks::leaf_dist (512 per leaf)
  kern::MarchMasks masks;
};
/// index_grid (optional, an Int32Grid): sets masks.index_first_leaf when its leaves are the float
/// grid's (same count and origins in the same order). distances = false leaves lower_dist empty and
/// masks.lower_dist null (a march that does not use them: the GLSL twin, CUDA with dist=0).
/// voxel_distances = true also builds masks.leaf_dist (512 bytes per leaf).
void buildMarchMasks(const void* float_grid, MarchMaskStore& out, const void* index_grid = nullptr,
                     bool distances = true, bool voxel_distances = false);

/// The direction table a device holds: a host copy and the owner's key (RayBatch::dirs_key).
struct ResidentDirections {
  std::vector<float> host;
  std::uint64_t key = 0;
  /// Calls upload() when b's table differs from the resident one (by key when b has one, else by
  /// contents), then records b's as resident (not when upload throws).
  template <typename Upload>
  void sync(const RayBatch& b, Upload&& upload) {
    const bool same = b.dirs_key != 0 ? b.dirs_key == key
                                      : host.size() == b.n_rays * 4 && std::memcmp(host.data(), b.dirs, b.n_rays * 16) == 0;
    if (!same) {
      upload();
      host.assign(b.dirs, b.dirs + b.n_rays * 4);
    }
    key = b.dirs_key;
  }
};

/// The map points the rays hit (hit[i] and 0 <= map_point[i] < n_points), ascending and
/// de-duplicated, into indices; returns how many rays hit. One bit per map point (0.1 MB for the
/// 0.8 M points of the Spot scenario: cheaper to clear and scan word by word than a byte per point
/// or sorting the hits).
std::size_t hitMapPoints(const std::uint8_t* hit, const std::int32_t* map_point, std::size_t n_rays,
                         std::size_t n_points, std::vector<std::uint32_t>& indices);

/// The cast constants of map m (voxel, shell half thickness, active index box; refine on or off),
/// as every backend of the scanner uses them.
kern::CastParams castParamsOf(const LevelSetMap& m, bool refine = true, int max_brushes = kern::kMaxBrushes);

/// A map resident on a GPU backend, with reusable ray/result buffers.
class RaycastDevice {
public:
  virtual ~RaycastDevice() = default;
  virtual void cast(const RayBatch& b, const RayOutputs& out) = 0;
  /// Submap: flags the map points hit by the batch (one pose); indices receives them ascending
  /// (resized to their count), hits the number of rays that hit.
  virtual void submap(const RayBatch& b, std::vector<std::uint32_t>& indices, std::size_t* hits) = 0;
  /// Device time of the last cast/submap (kernels only, from device timers) [ms].
  virtual double lastKernelMs() const = 0;
};

#if VDBLOC_WITH_CUDA
/// Throws BackendUnavailable-style std::runtime_error on CUDA errors.
std::unique_ptr<RaycastDevice> makeCudaRaycast(const void* grid, std::size_t grid_bytes, const void* igrid,
                                               std::size_t igrid_bytes, std::size_t n_points);
#endif
#if VDBLOC_WITH_VULKAN
std::unique_ptr<RaycastDevice> makeVulkanRaycast(const void* grid, std::size_t grid_bytes, const void* igrid,
                                                 std::size_t igrid_bytes, std::size_t n_points);
#endif

}  // namespace vdbloc::detail
