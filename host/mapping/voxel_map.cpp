#include "vdbloc/mapping/voxel_map.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <unordered_map>

#include "mapping/voxel_hash.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/io/trajectory_io.hpp"
#include "vdbloc/twod/occupancy_grid.hpp"

namespace vdbloc {

struct VoxelMap::Impl {
  VoxelMapSettings s;
  VoxelMapStats st;
  struct Voxel {
    std::vector<Eigen::Vector4f> pts;  // x y z intensity
    std::uint32_t order;               // first insertion (for a deterministic export)
  };
  std::unordered_map<detail::VoxelKey, Voxel, detail::VoxelKeyHash> vox;
  std::size_t points = 0;
  bool all_intensity = true;
};

VoxelMap::VoxelMap(const VoxelMapSettings& s) : impl_(std::make_unique<Impl>()) {
  if (!(s.voxel_m > 0) || !std::isfinite(s.voxel_m)) throw InvalidInput("VoxelMapSettings: voxel_m must be > 0");
  // Below this every point of a metre-scale scan falls outside the int32 voxel keys and was
  // dropped as out of range: `map accumulate --voxel 1e-9` then failed with "refusing to write an
  // empty point cloud", which names the wrong problem.
  if (s.voxel_m < 1e-4) throw InvalidInput("VoxelMapSettings: voxel_m must be >= 1e-4 m, got " + std::to_string(s.voxel_m));
  if (s.max_points_per_voxel < 1) throw InvalidInput("VoxelMapSettings: max_points_per_voxel must be >= 1");
  if (!(s.min_point_distance_m >= 0) || !(s.min_range_m >= 0) || !(s.max_range_m > s.min_range_m))
    throw InvalidInput("VoxelMapSettings: need min_point_distance_m >= 0 and 0 <= min_range_m < max_range_m");
  impl_->s = s;
}
VoxelMap::~VoxelMap() = default;
VoxelMap::VoxelMap(VoxelMap&&) noexcept = default;
VoxelMap& VoxelMap::operator=(VoxelMap&&) noexcept = default;

std::size_t VoxelMap::insert(const PointCloud& scan, const Pose3& T) {
  if (!T.matrix().allFinite()) throw InvalidInput("VoxelMap::insert: non-finite pose");
  Impl& m = *impl_;
  const double inv = 1.0 / m.s.voxel_m;
  const float r2min = static_cast<float>(m.s.min_range_m * m.s.min_range_m), r2max = static_cast<float>(m.s.max_range_m * m.s.max_range_m);
  const float d2min = static_cast<float>(m.s.min_point_distance_m * m.s.min_point_distance_m);
  const Eigen::Matrix3f R = T.linear().cast<float>();
  const Eigen::Vector3f t = T.translation().cast<float>();
  const bool has_i = scan.hasIntensity();
  if (!has_i && !scan.empty()) m.all_intensity = false;
  std::size_t kept = 0;
  ++m.st.scans;
  m.st.points_in += scan.size();
  for (std::size_t i = 0; i < scan.size(); ++i) {
    const Eigen::Vector3f p = scan.points[i].head<3>();
    if (!p.allFinite()) {
      ++m.st.dropped_non_finite;
      continue;
    }
    const float r2 = p.squaredNorm();
    if (r2 < r2min || r2 > r2max) {
      ++m.st.dropped_range;
      continue;
    }
    const Eigen::Vector3f w = R * p + t;
    if (std::abs(w.x()) * inv > 2e9 || std::abs(w.y()) * inv > 2e9 || std::abs(w.z()) * inv > 2e9) {
      ++m.st.dropped_range;
      continue;
    }
    auto [it, fresh] = m.vox.try_emplace(detail::voxelKey(w, inv));
    auto& v = it->second;
    if (fresh) v.order = static_cast<std::uint32_t>(m.vox.size() - 1);
    if (static_cast<int>(v.pts.size()) >= m.s.max_points_per_voxel) {
      ++m.st.dropped_full;
      continue;
    }
    bool dup = false;
    for (const auto& q : v.pts)
      if ((q.head<3>() - w).squaredNorm() < d2min) {
        dup = true;
        break;
      }
    if (dup) {
      ++m.st.dropped_duplicate;
      continue;
    }
    v.pts.emplace_back(w.x(), w.y(), w.z(), has_i ? scan.intensity[i] : 0.f);
    ++kept;
  }
  m.points += kept;
  m.st.points_kept += kept;
  return kept;
}

std::size_t VoxelMap::numPoints() const noexcept { return impl_->points; }
std::size_t VoxelMap::numVoxels() const noexcept { return impl_->vox.size(); }
const VoxelMapStats& VoxelMap::stats() const noexcept { return impl_->st; }
const VoxelMapSettings& VoxelMap::settings() const noexcept { return impl_->s; }

PointCloud VoxelMap::toCloud() const {
  std::vector<const Impl::Voxel*> v;
  v.reserve(impl_->vox.size());
  for (const auto& kv : impl_->vox)
    if (!kv.second.pts.empty()) v.push_back(&kv.second);
  std::sort(v.begin(), v.end(), [](const Impl::Voxel* a, const Impl::Voxel* b) { return a->order < b->order; });
  PointCloud c;
  c.frame_id = "map";
  c.reserve(impl_->points);
  const bool inten = impl_->all_intensity && impl_->points > 0;
  for (const auto* x : v)
    for (const auto& p : x->pts) {
      c.push_back(p.head<3>());
      if (inten) c.intensity.push_back(p.w());
    }
  return c;
}

VoxelMap accumulateScans(const std::string& dir, const std::string& poses_path, const AccumulateOptions& o) {
  namespace fs = std::filesystem;
  if (!fs::is_directory(dir)) throw IoError(dir, "not a folder of scans");
  if (o.every < 1) throw InvalidInput("accumulateScans: every must be >= 1");
  std::vector<std::string> files;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (!e.is_regular_file()) continue;
    std::string ext = e.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    if (ext == ".pcd" || ext == ".ply" || ext == ".bin") files.push_back(e.path().string());
  }
  std::sort(files.begin(), files.end());
  if (files.empty()) throw IoError(dir, "no scans (*.pcd, *.ply, *.bin) in the folder");
  const Trajectory poses = readTrajectory(poses_path);
  if (poses.size() != files.size())
    throw InvalidInput(poses_path + ": " + std::to_string(poses.size()) + " poses for " + std::to_string(files.size()) + " scans in " + dir);
  VoxelMap map(o.map);
  ReadOptions ro;
  ro.non_finite = NonFinitePolicy::Drop;
  const std::size_t end = o.count ? std::min(files.size(), o.first + o.count * o.every) : files.size();
  for (std::size_t i = o.first; i < end; i += o.every) map.insert(readPointCloud(files[i], ro), poses[i].T);
  if (map.stats().scans == 0) throw InvalidInput("accumulateScans: the selection holds no scan");
  return map;
}

Projection2dStats projectTo2d(const PointCloud& map, const std::string& yaml_path, const Projection2dSettings& s) {
  if (!(s.resolution_m > 0) || !(s.ground_cell_m >= s.resolution_m) || !(s.ground_tolerance_m >= 0) || !(s.ground_percentile >= 0 && s.ground_percentile < 1) ||
      !(s.obstacle_max_m > s.obstacle_min_m) || s.min_obstacle_points < 1 || !(s.margin_m >= 0))
    throw InvalidInput("Projection2dSettings: resolution > 0, ground_cell >= resolution, obstacle_max > obstacle_min, min_obstacle_points >= 1");
  std::vector<Eigen::Vector3f> P;
  for (const auto& p : map.points)
    if (p.head<3>().allFinite()) P.push_back(p.head<3>());
  if (P.empty()) throw InvalidInput("projectTo2d: the map has no finite point");
  Eigen::Vector3f lo = P[0], hi = P[0];
  for (const auto& p : P) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const double ox = lo.x() - s.margin_m, oy = lo.y() - s.margin_m;
  const double W = std::ceil((hi.x() + s.margin_m - ox) / s.resolution_m), H = std::ceil((hi.y() + s.margin_m - oy) / s.resolution_m);
  if (W * H > 4e8) throw InvalidInput("projectTo2d: grid would exceed 4e8 cells (units or resolution?)");
  const int w = std::max(1, static_cast<int>(W)), h = std::max(1, static_cast<int>(H));
  // ground height per coarse cell: the lowest point of the 3x3 neighbourhood
  const int gw = static_cast<int>(std::ceil(w * s.resolution_m / s.ground_cell_m)) + 1;
  const int gh = static_cast<int>(std::ceil(h * s.resolution_m / s.ground_cell_m)) + 1;
  std::vector<std::vector<float>> zs(static_cast<std::size_t>(gw) * gh);
  auto gidx = [&](const Eigen::Vector3f& p) {
    const int gx = std::clamp(static_cast<int>((p.x() - ox) / s.ground_cell_m), 0, gw - 1);
    const int gy = std::clamp(static_cast<int>((p.y() - oy) / s.ground_cell_m), 0, gh - 1);
    return std::make_pair(gx, gy);
  };
  for (const auto& p : P) {
    const auto [gx, gy] = gidx(p);
    zs[static_cast<std::size_t>(gy) * gw + gx].push_back(p.z());
  }
  // a low percentile, not the minimum: single points below the ground (multipath, noise) must not
  // pull a cell's ground down and turn its real ground into obstacles
  std::vector<float> gmin(zs.size(), std::numeric_limits<float>::infinity());
  for (std::size_t k = 0; k < zs.size(); ++k) {
    auto& z = zs[k];
    if (z.empty()) continue;
    const std::size_t q = static_cast<std::size_t>(s.ground_percentile * static_cast<double>(z.size() - 1));
    std::nth_element(z.begin(), z.begin() + static_cast<std::ptrdiff_t>(q), z.end());
    gmin[k] = z[q];
    std::vector<float>().swap(z);
  }
  std::vector<float> ground(gmin.size());
  for (int y = 0; y < gh; ++y)
    for (int x = 0; x < gw; ++x) {
      float m = std::numeric_limits<float>::infinity();
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const int xx = x + dx, yy = y + dy;
          if (xx >= 0 && yy >= 0 && xx < gw && yy < gh) m = std::min(m, gmin[static_cast<std::size_t>(yy) * gw + xx]);
        }
      ground[static_cast<std::size_t>(y) * gw + x] = m;
    }
  Projection2dStats st;
  st.width = w;
  st.height = h;
  std::vector<std::uint32_t> obst(static_cast<std::size_t>(w) * h, 0);
  std::vector<char> gnd(obst.size(), 0);
  for (const auto& p : P) {
    const auto [gx, gy] = gidx(p);
    const double above = p.z() - ground[static_cast<std::size_t>(gy) * gw + gx];
    const int cx = std::clamp(static_cast<int>((p.x() - ox) / s.resolution_m), 0, w - 1);
    const int cy = std::clamp(static_cast<int>((p.y() - oy) / s.resolution_m), 0, h - 1);
    const std::size_t k = static_cast<std::size_t>(cy) * w + cx;
    if (above <= s.ground_tolerance_m) {
      gnd[k] = 1;
      ++st.ground_points;
    } else if (above >= s.obstacle_min_m && above <= s.obstacle_max_m) {
      ++obst[k];
      ++st.obstacle_points;
    } else {
      ++st.other_points;
    }
  }
  twod::OccupancyGrid grid(w, h, s.resolution_m, ox, oy, twod::CellClass::Unknown);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const std::size_t k = static_cast<std::size_t>(y) * w + x;
      if (obst[k] >= static_cast<std::uint32_t>(s.min_obstacle_points)) {
        grid.set(x, y, twod::CellClass::Occupied);
        ++st.occupied;
      } else if (gnd[k]) {
        grid.set(x, y, twod::CellClass::Free);
        ++st.free;
      } else {
        ++st.unknown;
      }
    }
  grid.save(yaml_path);
  return st;
}

}  // namespace vdbloc
