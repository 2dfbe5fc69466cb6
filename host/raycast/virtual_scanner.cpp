// VirtualScanner: dispatch, the CPU (TBB) path, submaps.
#include "vdbloc/raycast/virtual_scanner.hpp"

#include <tbb/parallel_for.h>

#include <atomic>
#include <cstdlib>
#include <chrono>
#include <cmath>

#include "map/level_set_map_impl.hpp"
#include "raycast/raycast_backends.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/transform.hpp"

namespace vdbloc {

namespace {
double msSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

void checkPose(const Pose3& T) {
  if (!T.matrix().allFinite()) throw InvalidInput("VirtualScanner: pose has non-finite entries");
}

void checkSettings(const RaycastSettings& s) {
  if (s.max_brushes < 1 || s.max_brushes > RaycastSettings::kMaxBrushesUpperBound)
    throw InvalidInput("VirtualScanner: max_brushes must be in 1.." + std::to_string(RaycastSettings::kMaxBrushesUpperBound) +
                       " (got " + std::to_string(s.max_brushes) + ")");
}
static_assert(RaycastSettings().max_brushes == kern::kMaxBrushes, "RaycastSettings::max_brushes defaults to kern::kMaxBrushes");

/// Largest number of rays in one call: results for 2^31 rays would exceed any sane memory budget.
constexpr std::size_t kMaxRaysPerCall = std::size_t(1) << 31;
}  // namespace

namespace detail {
namespace {
/// Chebyshev distances in an N^3 block of cells from its set cells (clipped to the block), by
/// repeated 3x3x3 dilation. bits: the N^3 cells as a bit set, bit (x * N + y) * N + z (a leaf's or
/// a lower node's offset order); dist[(x * N + y) * N + z] gets the distance of cell (x, y, z), 0
/// for a set one. With no cell set dist is left as it is. The dilation works on rows of N bits
/// along z (row x * N + y).
template <typename RowT, int N>
void chebyshevDistances(const std::uint64_t* bits, std::uint8_t* dist) {
  static_assert(sizeof(RowT) * 8 == N && 64 % N == 0, "one bit per cell of a row");
  RowT cur[N * N], grown[N * N], tmp[N * N], seen[N * N] = {};
  bool any = false;
  for (int r = 0; r < N * N; ++r) {
    cur[r] = RowT(bits[(r * N) >> 6] >> ((r * N) & 63));
    any = any || cur[r] != 0;
  }
  if (!any) return;
  for (int k = 0; k < N; ++k) {
    bool full = true;
    for (int r = 0; r < N * N; ++r) {
      for (std::uint32_t b = std::uint32_t(cur[r] & ~seen[r]); b != 0; b &= b - 1)
        dist[r * N + __builtin_ctz(b)] = std::uint8_t(k);
      seen[r] = cur[r];
      full = full && cur[r] == RowT(~RowT(0));
    }
    if (full) break;  // every cell has its distance
    for (int r = 0; r < N * N; ++r) tmp[r] = RowT(cur[r] | (cur[r] << 1) | (cur[r] >> 1));
    for (int x = 0; x < N; ++x)
      for (int y = 0; y < N; ++y)
        grown[x * N + y] = RowT(tmp[x * N + y] | (y > 0 ? tmp[x * N + y - 1] : 0) | (y < N - 1 ? tmp[x * N + y + 1] : 0));
    for (int x = 0; x < N; ++x)
      for (int y = 0; y < N; ++y)
        cur[x * N + y] =
            RowT(grown[x * N + y] | (x > 0 ? grown[(x - 1) * N + y] : 0) | (x < N - 1 ? grown[(x + 1) * N + y] : 0));
  }
}
}  // namespace

void buildMarchMasks(const void* float_grid, MarchMaskStore& out, const void* index_grid, bool distances,
                     bool voxel_distances) {
  const auto* grid = static_cast<const nanovdb::FloatGrid*>(float_grid);
  const auto& tree = grid->tree();
  const std::size_t n_leaf = tree.nodeCount(0), n_lower = tree.nodeCount(1);
  out.leaf_neg.assign(8 * n_leaf, 0);
  out.lower_neg.assign(64 * n_lower, 0);
  out.lower_dist.assign(distances ? 4096 * n_lower : 0, 255);
  out.leaf_dist.assign(voxel_distances ? 512 * n_leaf : 0, 255);
  out.masks = kern::MarchMasks();
  if (n_leaf == 0 || n_lower == 0) return;
  const auto* leaf0 = tree.getFirstLeaf();
  const auto* lower0 = tree.getFirstLower();
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n_leaf, 256), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t l = r.begin(); l != r.end(); ++l) {
      std::uint64_t* w = &out.leaf_neg[8 * l];
      for (std::uint32_t n = 0; n < 512; ++n)
        if (leaf0[l].getValue(n) < 0.0f) w[n >> 6] |= std::uint64_t(1) << (n & 63);
      // Chebyshev distance (in voxels, within the leaf) to the nearest negative voxel
      if (voxel_distances) chebyshevDistances<std::uint8_t, 8>(w, &out.leaf_dist[512 * l]);
    }
  });
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n_lower, 4), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t l = r.begin(); l != r.end(); ++l) {
      const auto& lower = lower0[l];
      std::uint64_t* w = &out.lower_neg[64 * l];
      for (auto it = lower.childMask().beginOn(); it; ++it) {
        const std::uint32_t n = *it;
        const auto* leaf = lower.probeChild(lower.offsetToGlobalCoord(n));
        if (leaf && leaf->minimum() < 0.0f) w[n >> 6] |= std::uint64_t(1) << (n & 63);
      }
      // Chebyshev distance (in leaf cells) to the nearest child slot with the bit set
      if (distances) chebyshevDistances<std::uint16_t, 16>(w, &out.lower_dist[4096 * l]);
    }
  });
  out.masks.leaf_neg = out.leaf_neg.data();
  out.masks.lower_neg = out.lower_neg.data();
  out.masks.lower_dist = out.lower_dist.empty() ? nullptr : out.lower_dist.data();
  out.masks.leaf_dist = out.leaf_dist.empty() ? nullptr : out.leaf_dist.data();
  out.masks.first_leaf = leaf0;
  out.masks.first_lower = lower0;
  if (index_grid) {  // the index grid's leaves at the float grid's positions: same count, same origins
    const auto& itree = static_cast<const nanovdb::Int32Grid*>(index_grid)->tree();
    if (itree.nodeCount(0) == n_leaf) {
      const auto* ileaf0 = itree.getFirstLeaf();
      bool same = true;
      for (std::size_t l = 0; l < n_leaf && same; ++l) same = ileaf0[l].origin() == leaf0[l].origin();
      if (same) out.masks.index_first_leaf = ileaf0;
    }
  }
}

std::size_t hitMapPoints(const std::uint8_t* hit, const std::int32_t* mp, std::size_t n_rays, std::size_t np,
                         std::vector<std::uint32_t>& indices) {
  std::vector<std::uint64_t> bits((np + 63) / 64, 0);
  std::size_t hits = 0, distinct = 0;
  for (std::size_t i = 0; i < n_rays; ++i) {
    hits += hit[i];
    if (hit[i] && mp[i] >= 0 && std::size_t(mp[i]) < np) {
      std::uint64_t& w = bits[std::size_t(mp[i]) >> 6];
      const std::uint64_t b = std::uint64_t(1) << (std::size_t(mp[i]) & 63);
      distinct += (w & b) == 0;
      w |= b;
    }
  }
  indices.clear();
  indices.reserve(distinct);
  for (std::size_t w = 0; w < bits.size(); ++w)
    for (std::uint64_t v = bits[w]; v != 0; v &= v - 1) indices.push_back(std::uint32_t(64 * w + std::size_t(__builtin_ctzll(v))));
  return hits;
}

kern::CastParams castParamsOf(const LevelSetMap& m, bool refine, int max_brushes) {
  kern::CastParams p;
  p.max_brushes = max_brushes;
  p.inv_voxel = float(1.0 / m.voxelSize());
  p.w_m = float(m.halfThickness());
  p.refine = refine ? 1 : 0;
  const auto bb = static_cast<const nanovdb::FloatGrid*>(m.gridData())->indexBBox();
  for (int a = 0; a < 3; ++a) {
    p.bbox_min[a] = bb.min()[a];
    p.bbox_max[a] = bb.max()[a];
  }
  return p;
}
}  // namespace detail

std::size_t ScanResult::hitCount() const noexcept {
  std::size_t n = 0;
  for (auto h : hit) n += h != 0;
  return n;
}

PointCloud ScanResult::hitCloud(std::size_t pose, bool in_map_frame, const Pose3& T_world_sensor) const {
  PointCloud c;
  c.frame_id = in_map_frame ? "map" : "sensor";
  if (pose >= num_poses) return c;
  const Eigen::Matrix3f Rt = T_world_sensor.rotation().cast<float>().transpose();
  const bool pts = in_map_frame ? !point_map.empty() : !point_sensor.empty();
  const bool nrm = !normal_map.empty();
  for (std::size_t r = 0; r < rays_per_pose; ++r) {
    const std::size_t i = pose * rays_per_pose + r;
    if (!hit[i]) continue;
    if (pts) c.points.push_back(in_map_frame ? point_map[i] : point_sensor[i]);
    else {
      // ranges only: reconstruct from the pose is not possible without directions; skip points
      continue;
    }
    if (nrm) {
      Eigen::Vector4f n = normal_map[i];
      if (!in_map_frame) n.head<3>() = Rt * n.head<3>();
      c.normals.push_back(n);
    }
  }
  return c;
}

struct VirtualScanner::Impl {
  LevelSetMap map;
  SensorModel sensor;
  Backend backend = Backend::Cpu;
  RaycastSettings settings;
  std::vector<Eigen::Vector4f> dirs;
  std::uint64_t dirs_key = 0;  ///< detail::RayBatch::dirs_key of dirs (unique per scanner)
  std::unique_ptr<detail::RaycastDevice> device;
  detail::MarchMaskStore masks;  // CPU backend: bit masks for the march (kern::MarchMasks)

  kern::CastParams params() const { return detail::castParamsOf(map, settings.refine, settings.max_brushes); }

  ScanResult run(const std::vector<kern::Rigid3f>& poses, const std::vector<Eigen::Vector4f>& d, float min_r, float max_r) const {
    const auto t0 = std::chrono::steady_clock::now();
    ScanResult res;
    res.backend = backend;
    res.num_poses = poses.size();
    res.rays_per_pose = d.size();
    const std::size_t n = poses.size() * d.size();
    if (d.size() != 0 && poses.size() > kMaxRaysPerCall / d.size())
      throw InvalidInput("VirtualScanner: " + std::to_string(poses.size()) + " poses x " + std::to_string(d.size()) +
                         " rays exceeds the per-call limit of 2^31 rays; split the batch");
    res.hit.assign(n, 0);
    res.range_m.assign(n, 0.f);
    if (settings.want_points) {
      res.point_sensor.assign(n, Eigen::Vector4f::Zero());
      res.point_map.assign(n, Eigen::Vector4f::Zero());
    }
    if (settings.want_normals) res.normal_map.assign(n, Eigen::Vector4f::Zero());
    if (settings.want_map_points) res.map_point.assign(n, -1);
    if (n == 0 || map.empty()) {
      res.ms = msSince(t0);
      return res;
    }
    detail::RayBatch b;
    b.poses = poses.data();
    b.n_poses = poses.size();
    b.dirs = d.front().data();
    b.n_rays = d.size();
    b.dirs_key = &d == &dirs ? dirs_key : 0;
    b.min_range = min_r;
    b.max_range = max_r;
    b.mode = settings.naive_zero_crossing ? kern::kCastNaive : kern::kCastShell;
    b.params = params();
    detail::RayOutputs o;
    o.hit = res.hit.data();
    o.range = res.range_m.data();
    if (settings.want_points) {
      o.p_sensor = res.point_sensor.front().data();
      o.p_map = res.point_map.front().data();
    }
    if (settings.want_normals) o.normal = res.normal_map.front().data();
    if (settings.want_map_points) o.map_point = res.map_point.data();
    if (device) device->cast(b, o);
    else castCpu(b, o);
    res.ms = msSince(t0);
    res.kernel_ms = device ? device->lastKernelMs() : res.ms;
    return res;
  }

  void castCpu(const detail::RayBatch& b, const detail::RayOutputs& o) const {
    const auto* grid = static_cast<const nanovdb::FloatGrid*>(map.gridData());
    const auto* igrid = static_cast<const nanovdb::Int32Grid*>(map.indexGridData());
    const std::size_t n = b.n_poses * b.n_rays;
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 256), [&](const tbb::blocked_range<std::size_t>& r) {
      auto acc = grid->getAccessor();
      auto iacc = igrid->getAccessor();
      kern::RayOut ro;
      for (std::size_t i = r.begin(); i != r.end(); ++i) {
        const std::size_t p = i / b.n_rays, k = i % b.n_rays;
        kern::castSensorRay(*grid, acc, o.map_point ? &iacc : nullptr, b.params, b.mode, b.poses[p], b.dirs + 4 * k,
                            b.min_range, b.max_range, ro, masks.masks.leaf_neg ? &masks.masks : nullptr);
        o.hit[i] = std::uint8_t(ro.hit);
        o.range[i] = ro.range;
        if (o.p_sensor) {
          float* ps = o.p_sensor + 4 * i;
          float* pm = o.p_map + 4 * i;
          for (int a = 0; a < 3; ++a) {
            ps[a] = ro.p_sensor[a];
            pm[a] = ro.p_map[a];
          }
          ps[3] = pm[3] = ro.hit ? 1.f : 0.f;
        }
        if (o.normal)
          for (int a = 0; a < 3; ++a) o.normal[4 * i + a] = ro.n_map[a];
        if (o.map_point) o.map_point[i] = ro.map_point;
      }
    });
  }
};

VirtualScanner::VirtualScanner(LevelSetMap map, SensorModel sensor, Backend backend, RaycastSettings settings)
    : impl_(std::make_unique<Impl>()) {
  sensor.validate();
  checkSettings(settings);
  impl_->map = std::move(map);
  impl_->sensor = std::move(sensor);
  impl_->settings = settings;
  for (const auto& d : impl_->sensor.directions()) impl_->dirs.emplace_back(d.x(), d.y(), d.z(), 0.f);
  static std::atomic<std::uint64_t> next_dirs_key{1};
  impl_->dirs_key = next_dirs_key.fetch_add(1);
  impl_->backend = resolveBackend(backend);
  const LevelSetMap& m = impl_->map;
  if (impl_->backend == Backend::Cpu && !m.empty()) {
    // the voxel distances in leaves (kern::MarchMasks::leaf_dist) only with VDBLOC_RAYCAST_VOXEL_DIST=1:
    // on the 2-core CPU they gain nothing (hdl_map 5 cm, OS0-128 x 4 poses: 133.2 against 133.6 ms;
    // 2.5x fewer voxel steps, but 8x the mask bytes per leaf) while CUDA and Vulkan use them
    const char* e = std::getenv("VDBLOC_RAYCAST_VOXEL_DIST");
    detail::buildMarchMasks(m.gridData(), impl_->masks, m.indexGridData(), true, e && std::atoi(e) != 0);
  }
  if (impl_->backend == Backend::Cuda && !m.empty()) {
#if VDBLOC_WITH_CUDA
    try {
      impl_->device = detail::makeCudaRaycast(m.gridData(), m.gridBytes(), m.indexGridData(), m.indexGridBytes(), m.points().size());
    } catch (const Error&) {
      throw;
    } catch (const std::exception& e) {
      throw BackendUnavailable(std::string("VirtualScanner: ") + e.what());
    }
#endif
  } else if (impl_->backend == Backend::Vulkan && !m.empty()) {
#if VDBLOC_WITH_VULKAN
    impl_->device = detail::makeVulkanRaycast(m.gridData(), m.gridBytes(), m.indexGridData(), m.indexGridBytes(), m.points().size());
#endif
  }
}

VirtualScanner::~VirtualScanner() = default;
VirtualScanner::VirtualScanner(VirtualScanner&&) noexcept = default;
VirtualScanner& VirtualScanner::operator=(VirtualScanner&&) noexcept = default;

Backend VirtualScanner::backend() const noexcept { return impl_->backend; }
const SensorModel& VirtualScanner::sensor() const noexcept { return impl_->sensor; }
const LevelSetMap& VirtualScanner::map() const noexcept { return impl_->map; }
const RaycastSettings& VirtualScanner::settings() const noexcept { return impl_->settings; }
void VirtualScanner::setSettings(const RaycastSettings& s) {
  checkSettings(s);
  impl_->settings = s;
}

ScanResult VirtualScanner::cast(const Pose3& T) const { return castBatch({T}); }

ScanResult VirtualScanner::castBatch(const std::vector<Pose3>& T) const {
  std::vector<kern::Rigid3f> poses;
  poses.reserve(T.size());
  for (const auto& p : T) {
    checkPose(p);
    poses.push_back(toRigid3f(p));
  }
  return impl_->run(poses, impl_->dirs, impl_->sensor.min_range_m, impl_->sensor.max_range_m);
}

ScanResult VirtualScanner::castRays(const std::vector<Eigen::Vector4f>& origins, const std::vector<Eigen::Vector4f>& directions,
                                    float min_range_m, float max_range_m) const {
  if (origins.size() != directions.size())
    throw InvalidInput("VirtualScanner::castRays: " + std::to_string(origins.size()) + " origins but " +
                       std::to_string(directions.size()) + " directions");
  if (!(min_range_m >= 0.f) || !(max_range_m >= min_range_m)) throw InvalidInput("VirtualScanner::castRays: bad range window");
  // Each ray becomes its own "pose" whose first rotation column is the direction; the direction
  // table is the single ray (1, 0, 0). Zero or NaN directions give a degenerate column: no hit.
  std::vector<kern::Rigid3f> poses(origins.size());
  for (std::size_t i = 0; i < origins.size(); ++i) {
    kern::Rigid3f& r = poses[i];
    for (float& x : r.m) x = 0.f;
    r.m[0] = directions[i].x();
    r.m[4] = directions[i].y();
    r.m[8] = directions[i].z();
    r.m[3] = origins[i].x();
    r.m[7] = origins[i].y();
    r.m[11] = origins[i].z();
  }
  ScanResult res = impl_->run(poses, {Eigen::Vector4f(1.f, 0.f, 0.f, 0.f)}, min_range_m, max_range_m);
  res.rays_per_pose = origins.size();
  res.num_poses = origins.empty() ? 0 : 1;
  return res;
}

Submap VirtualScanner::extractSubmap(const Pose3& T) const {
  checkPose(T);
  const auto t0 = std::chrono::steady_clock::now();
  Submap s;
  s.backend = impl_->backend;
  s.rays = impl_->dirs.size();
  const LevelSetMap& m = impl_->map;
  if (m.empty() || impl_->dirs.empty()) {
    s.ms = msSince(t0);
    return s;
  }
  // one pose, the sensor's rays: the same batch for the device and the CPU path
  const kern::Rigid3f R = toRigid3f(T);
  detail::RayBatch b;
  b.poses = &R;
  b.n_poses = 1;
  b.dirs = impl_->dirs.front().data();
  b.n_rays = impl_->dirs.size();
  b.dirs_key = impl_->dirs_key;
  b.min_range = impl_->sensor.min_range_m;
  b.max_range = impl_->sensor.max_range_m;
  b.params = impl_->params();
  if (impl_->device) {
    impl_->device->submap(b, s.indices, &s.hits);
    s.kernel_ms = impl_->device->lastKernelMs();
  } else {
    std::vector<std::int32_t> mp(impl_->dirs.size(), -1);
    std::vector<std::uint8_t> hit(impl_->dirs.size(), 0);
    std::vector<float> range(impl_->dirs.size(), 0.f);
    detail::RayOutputs o;
    o.hit = hit.data();
    o.range = range.data();
    o.map_point = mp.data();
    impl_->castCpu(b, o);
    s.hits = detail::hitMapPoints(hit.data(), mp.data(), mp.size(), m.points().size(), s.indices);
  }
  s.cloud = m.points().select(s.indices);
  s.cloud.frame_id = "map";
  s.ms = msSince(t0);
  if (!impl_->device) s.kernel_ms = s.ms;
  return s;
}

Submap radiusCropSubmap(const LevelSetMap& map, const Pose3& T, float radius_m) {
  checkPose(T);
  const auto t0 = std::chrono::steady_clock::now();
  Submap s;
  s.indices = map.radiusCrop(T.translation().cast<float>(), radius_m);
  std::vector<std::size_t> idx(s.indices.begin(), s.indices.end());
  s.cloud = map.points().select(idx);
  s.cloud.frame_id = "map";
  s.ms = msSince(t0);
  s.kernel_ms = s.ms;
  return s;
}

}  // namespace vdbloc
