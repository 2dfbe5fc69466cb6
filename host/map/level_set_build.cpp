// LevelSetMap::build: surfels (PCA normals + per-point radius) -> exact distance to the union of
// surfels in a narrow band, computed per 8^3 leaf in parallel -> NanoVDB FloatGrid (phi = u - w)
// and Int32Grid (nearest surfel). No OpenVDB: nanovdb::GridBuilder suffices and keeps this TU light.
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <nanovdb/util/GridBuilder.h>
#include <spdlog/spdlog.h>

#include "map/level_set_map_impl.hpp"
#include "vdbloc/core/errors.hpp"

namespace vdbloc {
namespace {

constexpr int kLeafLog2 = 3;
constexpr int kLeafDim = 1 << kLeafLog2;
constexpr int kLeafSize = kLeafDim * kLeafDim * kLeafDim;
constexpr int kKeyBits = 21;
constexpr std::int64_t kKeyOffset = std::int64_t(1) << (kKeyBits - 1);
constexpr float kMaxCoordinate = 1e6f;  // points farther out on any axis are dropped (with a warning) [m]

std::uint64_t leafKey(int i, int j, int k) {  // leaf coordinates (index >> 3)
  const std::uint64_t m = (std::uint64_t(1) << kKeyBits) - 1;
  return ((std::uint64_t(i + kKeyOffset) & m) << (2 * kKeyBits)) | ((std::uint64_t(j + kKeyOffset) & m) << kKeyBits) |
         (std::uint64_t(k + kKeyOffset) & m);
}
void leafFromKey(std::uint64_t key, int& i, int& j, int& k) {
  const std::uint64_t m = (std::uint64_t(1) << kKeyBits) - 1;
  i = int(std::int64_t((key >> (2 * kKeyBits)) & m) - kKeyOffset);
  j = int(std::int64_t((key >> kKeyBits) & m) - kKeyOffset);
  k = int(std::int64_t(key & m) - kKeyOffset);
}

struct Pair {
  std::uint64_t key;
  std::uint32_t point;
  bool operator<(const Pair& o) const { return key < o.key || (key == o.key && point < o.point); }
};

std::string nowUtc() {
  std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

void validateSettings(const LevelSetBuildSettings& s) {
  auto bad = [](const std::string& m) { throw InvalidInput("LevelSetMap::build: " + m); };
  if (!(s.voxel_m > 1e-4 && s.voxel_m < 100.0)) bad("voxel_m must be in (1e-4, 100) m, got " + std::to_string(s.voxel_m));
  if (!(s.half_thickness_voxels >= 0.5 && s.half_thickness_voxels <= 8.0))
    bad("half_thickness_voxels must be in [0.5, 8], got " + std::to_string(s.half_thickness_voxels));
  if (s.band_voxels < 1 || s.band_voxels > 16) bad("band_voxels must be in [1, 16]");
  if (!(s.surfel_radius_m >= 0.0 && s.surfel_radius_m < 1e3)) bad("surfel_radius_m must be >= 0");
  if (!(s.surfel_radius_scale > 0.0)) bad("surfel_radius_scale must be > 0");
  if (!(s.max_surfel_radius_voxels >= 0.5 && s.max_surfel_radius_voxels <= 16))
    bad("max_surfel_radius_voxels must be in [0.5, 16]");
  if (s.normal_neighbors < 3 || s.normal_neighbors > 100) bad("normal_neighbors must be in [3, 100]");
  if (!(s.max_extent_m >= 0.0)) bad("max_extent_m must be >= 0 (0: no check), got " + std::to_string(s.max_extent_m));
}

}  // namespace

namespace detail {

void fillGridInfo(LevelSetMap::Impl& impl) {
  const nanovdb::FloatGrid* g = impl.floatGrid();
  impl.info.grid_bytes = impl.grid.size();
  impl.info.index_grid_bytes = impl.index_grid.size();
  impl.info.active_voxels = g ? g->activeVoxelCount() : 0;
  if (g && g->activeVoxelCount() > 0) {
    const auto bb = g->indexBBox();
    const double v = impl.info.voxel_m;
    impl.info.grid_min = Eigen::Vector3d(bb.min()[0], bb.min()[1], bb.min()[2]) * v;
    impl.info.grid_max = Eigen::Vector3d(bb.max()[0], bb.max()[1], bb.max()[2]) * v;
  }
}

std::shared_ptr<LevelSetMap::Impl> buildImpl(const PointCloud& cloud, const LevelSetBuildSettings& s) {
  validateSettings(s);
  const double v = s.voxel_m;
  const float vf = float(v);
  const float w = float(s.half_thickness_voxels * v);
  const float band = float(s.band_voxels * v);
  auto impl = std::make_shared<LevelSetMap::Impl>();
  PointCloud& pts = impl->points;
  pts.frame_id = cloud.frame_id.empty() ? "map" : cloud.frame_id;
  const bool have_normals = cloud.hasNormals() && cloud.normals.size() == cloud.size();
  pts.reserve(cloud.size());
  std::size_t far_points = 0;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const Eigen::Vector4f& p = cloud.points[i];
    if (!std::isfinite(p.x()) || !std::isfinite(p.y()) || !std::isfinite(p.z())) continue;
    if (std::abs(p.x()) > kMaxCoordinate || std::abs(p.y()) > kMaxCoordinate || std::abs(p.z()) > kMaxCoordinate) {
      ++far_points;
      continue;
    }
    pts.points.emplace_back(p.x(), p.y(), p.z(), 1.f);
    Eigen::Vector4f n = Eigen::Vector4f::Zero();
    if (have_normals) {
      n = cloud.normals[i];
      n.w() = 0.f;
      if (!n.allFinite() || n.norm() < 0.5f) n.setZero();
      else n.normalize();
    }
    pts.normals.push_back(n);
  }
  // errors about the cloud name its file when the caller gave one (settings.source)
  const std::string what = s.source.empty() ? std::string("LevelSetMap::build") : s.source;
  if (far_points > 0)
    spdlog::warn("{}: dropped {} of {} map points with a coordinate beyond {:g} m", what, far_points, cloud.size(),
                 double(kMaxCoordinate));
  const std::size_t N = pts.size();
  if (N == 0)
    throw InvalidInput(what + ": the map cloud has no finite points" +
                       (far_points ? " within " + std::to_string(int(kMaxCoordinate)) + " m of the origin" : std::string()));
  if (N >= std::size_t(INT32_MAX)) throw InvalidInput(what + ": too many points");
  const double index_limit = double(kKeyOffset) * kLeafDim * 0.99;
  {
    Eigen::Vector3f lo, hi;
    pts.bounds(lo, hi);
    const double extent = double((hi - lo).maxCoeff());
    if (s.max_extent_m > 0.0 && extent > s.max_extent_m) {
      char buf[512];
      std::snprintf(buf, sizeof buf,
                    ": the map cloud spans %.6g m (bounding box [%.6g %.6g %.6g] .. [%.6g %.6g %.6g]), more than "
                    "max_extent_m = %.6g m; wrong unit (millimetres?): vdbloc maps are in metres. Convert it, or "
                    "raise the limit (vdbloc map build --max-extent-m M; 0 = no check)",
                    extent, lo.x(), lo.y(), lo.z(), hi.x(), hi.y(), hi.z(), s.max_extent_m);
      throw InvalidInput(what + buf);
    }
    if (std::max(lo.cwiseAbs().maxCoeff(), hi.cwiseAbs().maxCoeff()) / v > index_limit)
      throw InvalidInput(what + ": the map extends beyond the index range for voxel " + std::to_string(v) +
                         " m (coordinates up to " + std::to_string(index_limit * v) + " m)");
  }

  // ---- neighbours (kd-tree), normals (PCA) and radii
  pcl::PointCloud<pcl::PointXYZ>::Ptr pc(new pcl::PointCloud<pcl::PointXYZ>);
  pc->resize(N);
  for (std::size_t i = 0; i < N; ++i) (*pc)[i] = pcl::PointXYZ(pts.points[i].x(), pts.points[i].y(), pts.points[i].z());
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(pc);
  const int k = std::min<int>(s.normal_neighbors + 1, int(N));
  impl->radii.assign(N, float(s.surfel_radius_m));
  const float rmin = 0.5f * vf, rmax = float(s.max_surfel_radius_voxels) * vf;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, N, 512), [&](const tbb::blocked_range<std::size_t>& r) {
    std::vector<int> idx(k);
    std::vector<float> d2(k);
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      const int found = tree.nearestKSearch((*pc)[i], k, idx, d2);
      if (s.surfel_radius_m <= 0.0) {
        const int kk = std::min(found - 1, 4);  // 4th neighbour (index 0 is the point itself)
        const float dk = kk >= 1 ? std::sqrt(d2[kk]) : rmax;
        impl->radii[i] = std::clamp(float(s.surfel_radius_scale) * dk, rmin, rmax);
      }
      if (have_normals && pts.normals[i].squaredNorm() > 0.f) continue;
      Eigen::Vector3f n = Eigen::Vector3f::Zero();
      if (found >= 4) {
        // neighbours farther than 4 surfel radii do not describe the local plane
        const float rn = 4.f * std::max(impl->radii[i], 2.f * vf);
        const float rr = rn * rn;
        Eigen::Vector3f mean = Eigen::Vector3f::Zero();
        int m = 0;
        for (int j = 0; j < found; ++j)
          if (d2[j] <= rr) {
            mean += pts.points[idx[j]].head<3>();
            ++m;
          }
        if (m >= 4) {
          mean /= float(m);
          Eigen::Matrix3f C = Eigen::Matrix3f::Zero();
          for (int j = 0; j < found; ++j)
            if (d2[j] <= rr) {
              const Eigen::Vector3f q = pts.points[idx[j]].head<3>() - mean;
              C += q * q.transpose();
            }
          Eigen::SelfAdjointEigenSolver<Eigen::Matrix3f> es(C);
          const Eigen::Vector3f ev = es.eigenvalues();  // ascending
          // planar if the smallest spread is well below the middle one; else keep a ball
          if (ev(1) > 1e-12f && ev(0) < 0.25f * ev(1)) n = es.eigenvectors().col(0).normalized();
        }
      }
      pts.normals[i] = Eigen::Vector4f(n.x(), n.y(), n.z(), 0.f);
    }
  });

  // ---- (leaf, point) pairs: every leaf a surfel's influence box overlaps
  std::vector<std::array<int, 6>> boxes(N);
  std::vector<std::uint32_t> count(N);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, N, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      const float H = impl->radii[i] + w + band;
      auto& b = boxes[i];
      std::uint32_t c = 1;
      for (int a = 0; a < 3; ++a) {
        b[a] = int(std::ceil((pts.points[i][a] - H) / vf));
        b[3 + a] = int(std::floor((pts.points[i][a] + H) / vf));
        c *= std::uint32_t((b[3 + a] >> kLeafLog2) - (b[a] >> kLeafLog2) + 1);
      }
      count[i] = c;
    }
  });
  std::vector<std::size_t> offset(N + 1, 0);
  for (std::size_t i = 0; i < N; ++i) offset[i + 1] = offset[i] + count[i];
  std::vector<Pair> pairs(offset[N]);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, N, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      const auto& b = boxes[i];
      std::size_t o = offset[i];
      for (int li = b[0] >> kLeafLog2; li <= (b[3] >> kLeafLog2); ++li)
        for (int lj = b[1] >> kLeafLog2; lj <= (b[4] >> kLeafLog2); ++lj)
          for (int lk = b[2] >> kLeafLog2; lk <= (b[5] >> kLeafLog2); ++lk) pairs[o++] = {leafKey(li, lj, lk), std::uint32_t(i)};
    }
  });
  tbb::parallel_sort(pairs.begin(), pairs.end());
  std::vector<std::size_t> group;  // start of each leaf's run
  for (std::size_t i = 0; i < pairs.size(); ++i)
    if (i == 0 || pairs[i].key != pairs[i - 1].key) group.push_back(i);
  group.push_back(pairs.size());
  const std::size_t L = group.size() - 1;

  // ---- distance to the union of surfels per leaf (parallel), then into the NanoVDB builders
  nanovdb::GridBuilder<float> fb(band, nanovdb::GridClass::LevelSet);
  nanovdb::GridBuilder<int32_t> ib(-1, nanovdb::GridClass::Unknown);
  auto facc = fb.getAccessor();
  auto iacc = ib.getAccessor();
  const std::size_t chunk = 4096;
  std::vector<float> val(chunk * kLeafSize);
  std::vector<std::int32_t> arg(chunk * kLeafSize);
  for (std::size_t c0 = 0; c0 < L; c0 += chunk) {
    const std::size_t c1 = std::min(L, c0 + chunk);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(c0, c1, 8), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t g = r.begin(); g != r.end(); ++g) {
        float* V = &val[(g - c0) * kLeafSize];
        std::int32_t* A = &arg[(g - c0) * kLeafSize];
        std::fill(V, V + kLeafSize, band);
        std::fill(A, A + kLeafSize, -1);
        int li, lj, lk;
        leafFromKey(pairs[group[g]].key, li, lj, lk);
        const int ox = li * kLeafDim, oy = lj * kLeafDim, oz = lk * kLeafDim;
        for (std::size_t q = group[g]; q < group[g + 1]; ++q) {
          const std::uint32_t pi = pairs[q].point;
          const auto& b = boxes[pi];
          const Eigen::Vector3f p = pts.points[pi].head<3>();
          const Eigen::Vector3f n = pts.normals[pi].head<3>();
          const float R = impl->radii[pi];
          const int x0 = std::max(b[0], ox), x1 = std::min(b[3], ox + kLeafDim - 1);
          const int y0 = std::max(b[1], oy), y1 = std::min(b[4], oy + kLeafDim - 1);
          const int z0 = std::max(b[2], oz), z1 = std::min(b[5], oz + kLeafDim - 1);
          for (int x = x0; x <= x1; ++x)
            for (int y = y0; y <= y1; ++y)
              for (int z = z0; z <= z1; ++z) {
                const Eigen::Vector3f dv(float(x) * vf - p.x(), float(y) * vf - p.y(), float(z) * vf - p.z());
                const float a = n.dot(dv);
                const float l = std::sqrt(std::max(0.f, dv.squaredNorm() - a * a));
                const float e = std::max(0.f, l - R);
                const float phi = std::sqrt(a * a + e * e) - w;
                const int off = ((x - ox) << (2 * kLeafLog2)) | ((y - oy) << kLeafLog2) | (z - oz);
                if (phi < V[off]) {
                  V[off] = phi;
                  A[off] = std::int32_t(pi);
                }
              }
        }
      }
    });
    for (std::size_t g = c0; g < c1; ++g) {
      const float* V = &val[(g - c0) * kLeafSize];
      const std::int32_t* A = &arg[(g - c0) * kLeafSize];
      int li, lj, lk;
      leafFromKey(pairs[group[g]].key, li, lj, lk);
      for (int off = 0; off < kLeafSize; ++off) {
        if (!(V[off] < band)) continue;
        const nanovdb::Coord ijk(li * kLeafDim + (off >> (2 * kLeafLog2)), lj * kLeafDim + ((off >> kLeafLog2) & 7),
                                 lk * kLeafDim + (off & 7));
        facc.setValue(ijk, V[off]);
        iacc.setValue(ijk, A[off]);
      }
    }
  }
  impl->grid = fb.getHandle(v, nanovdb::Vec3d(0.0), "vdbloc_phi");
  impl->index_grid = ib.getHandle(v, nanovdb::Vec3d(0.0), "vdbloc_nearest_point");

  LevelSetMapInfo& info = impl->info;
  info.source = s.source;
  info.created_utc = nowUtc();
  info.voxel_m = v;
  info.half_thickness_m = w;
  info.band_m = band;
  info.surfel_radius_m = s.surfel_radius_m;
  std::vector<float> rs = impl->radii;
  std::nth_element(rs.begin(), rs.begin() + rs.size() / 2, rs.end());
  info.median_surfel_radius_m = rs[rs.size() / 2];
  info.normal_neighbors = s.normal_neighbors;
  info.point_count = N;
  Eigen::Vector3f lo, hi;
  pts.bounds(lo, hi);
  info.points_min = lo.cast<double>();
  info.points_max = hi.cast<double>();
  fillGridInfo(*impl);
  return impl;
}

}  // namespace detail
}  // namespace vdbloc
