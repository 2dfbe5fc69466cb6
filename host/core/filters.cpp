#include "vdbloc/core/filters.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/parallel_sort.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "vdbloc/core/errors.hpp"

namespace vdbloc {
namespace {

inline bool finite3(const Eigen::Vector4f& p) { return std::isfinite(p.x()) && std::isfinite(p.y()) && std::isfinite(p.z()); }

/// Parallel mask, serial compaction (keeps the order), then select().
template <typename Keep>
PointCloud filterByMask(const PointCloud& cloud, Keep keep) {
  const std::size_t n = cloud.size();
  std::vector<std::uint8_t> mask(n);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const auto& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) mask[i] = keep(cloud.points[i]) ? 1 : 0;
  });
  std::vector<std::size_t> idx;
  idx.reserve(n);
  for (std::size_t i = 0; i < n; ++i)
    if (mask[i]) idx.push_back(i);
  return cloud.select(idx);
}

struct Coord {
  std::int64_t x, y, z;
};

}  // namespace

PointCloud voxelDownsample(const PointCloud& cloud, double leaf_m, const VoxelDownsampleSettings& s) {
  if (!(leaf_m > 0.0) || !std::isfinite(leaf_m))
    throw InvalidInput("voxelDownsample: leaf size must be positive and finite, got " + std::to_string(leaf_m));
  cloud.validate();
  const std::size_t n = cloud.size();
  const double inv = 1.0 / leaf_m;
  // 1. Integer voxel coordinates per point (64-bit per axis: no overflow for any float extent
  //    that floor(p / leaf) can represent below 2^62).
  constexpr double kLimit = 4.611686018427387904e18;  // 2^62
  std::vector<Coord> coord(n);
  std::vector<std::uint8_t> valid(n);
  std::size_t first_bad = n, first_far = n;
  {
    std::array<std::size_t, 2> bad = tbb::parallel_reduce(
        tbb::blocked_range<std::size_t>(0, n, 4096), std::array<std::size_t, 2>{n, n},
        [&](const auto& r, std::array<std::size_t, 2> acc) {
          for (std::size_t i = r.begin(); i != r.end(); ++i) {
            const auto& p = cloud.points[i];
            if (!finite3(p)) {
              valid[i] = 0;
              acc[0] = std::min(acc[0], i);
              continue;
            }
            const double fx = std::floor(p.x() * inv), fy = std::floor(p.y() * inv), fz = std::floor(p.z() * inv);
            if (!(std::abs(fx) < kLimit && std::abs(fy) < kLimit && std::abs(fz) < kLimit)) {
              valid[i] = 0;
              acc[1] = std::min(acc[1], i);
              continue;
            }
            valid[i] = 1;
            coord[i] = {static_cast<std::int64_t>(fx), static_cast<std::int64_t>(fy), static_cast<std::int64_t>(fz)};
          }
          return acc;
        },
        [](std::array<std::size_t, 2> a, std::array<std::size_t, 2> b) {
          return std::array<std::size_t, 2>{std::min(a[0], b[0]), std::min(a[1], b[1])};
        });
    first_bad = bad[0];
    first_far = bad[1];
  }
  if (first_bad < n && !s.skip_non_finite)
    throw InvalidInput("voxelDownsample: point " + std::to_string(first_bad) + " is not finite");
  if (first_far < n)
    throw InvalidInput("voxelDownsample: point " + std::to_string(first_far) + " is too far from the origin for leaf " +
                       std::to_string(leaf_m) + " m (voxel index beyond 2^62)");
  std::vector<std::size_t> order;
  order.reserve(n);
  for (std::size_t i = 0; i < n; ++i)
    if (valid[i]) order.push_back(i);
  PointCloud out;
  out.stamp = cloud.stamp;
  out.frame_id = cloud.frame_id;
  if (order.empty()) return out;

  // 2. Sort by voxel (x, then y, then z index; ties by point index). When the three axis spans
  //    fit together in 63 bits they are packed into one key (x in the high bits, so numeric order
  //    is the lexicographic order) and sorted by a stable LSD radix sort (11-bit digits, only as
  //    many passes as the key has bits); otherwise the 3 x 64-bit tuples are compared.
  Coord mn{std::numeric_limits<std::int64_t>::max(), std::numeric_limits<std::int64_t>::max(),
           std::numeric_limits<std::int64_t>::max()};
  Coord mx{std::numeric_limits<std::int64_t>::min(), std::numeric_limits<std::int64_t>::min(),
           std::numeric_limits<std::int64_t>::min()};
  for (std::size_t i : order) {
    const Coord& c = coord[i];
    mn = {std::min(mn.x, c.x), std::min(mn.y, c.y), std::min(mn.z, c.z)};
    mx = {std::max(mx.x, c.x), std::max(mx.y, c.y), std::max(mx.z, c.z)};
  }
  // Differences in unsigned arithmetic: |coord| < 2^62, so mx - mn < 2^63 fits.
  auto span = [](std::int64_t a, std::int64_t b) { return static_cast<std::uint64_t>(b) - static_cast<std::uint64_t>(a); };
  auto bitsFor = [](std::uint64_t v) { int b = 0; while (b < 64 && (v >> b) != 0) ++b; return b; };
  const int bx = bitsFor(span(mn.x, mx.x)), by = bitsFor(span(mn.y, mx.y)), bz = bitsFor(span(mn.z, mx.z));
  const bool packed = bx + by + bz <= 63 && order.size() <= std::numeric_limits<std::uint32_t>::max();
  std::vector<std::size_t> start;  // first sorted position of each voxel, then order.size()
  start.reserve(order.size() / 4 + 2);
  if (packed) {
    const std::size_t m = order.size();
    std::vector<std::uint64_t> key(m), key2(m);
    std::vector<std::uint32_t> idx(m), idx2(m);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, m, 4096), [&](const auto& r) {
      for (std::size_t k = r.begin(); k != r.end(); ++k) {
        const Coord& c = coord[order[k]];
        key[k] = (span(mn.x, c.x) << (by + bz)) | (span(mn.y, c.y) << bz) | span(mn.z, c.z);
        idx[k] = static_cast<std::uint32_t>(order[k]);
      }
    });
    constexpr int kDigit = 11;
    constexpr std::size_t kBuckets = std::size_t(1) << kDigit;
    std::vector<std::size_t> hist(kBuckets);
    for (int shift = 0; shift < bx + by + bz; shift += kDigit) {
      std::fill(hist.begin(), hist.end(), 0);
      for (std::size_t k = 0; k < m; ++k) ++hist[(key[k] >> shift) & (kBuckets - 1)];
      std::size_t sum = 0;
      for (auto& h : hist) { const std::size_t c = h; h = sum; sum += c; }
      for (std::size_t k = 0; k < m; ++k) {
        const std::size_t dst = hist[(key[k] >> shift) & (kBuckets - 1)]++;
        key2[dst] = key[k];
        idx2[dst] = idx[k];
      }
      key.swap(key2);
      idx.swap(idx2);
    }
    for (std::size_t k = 0; k < m; ++k) {
      order[k] = idx[k];
      if (k == 0 || key[k] != key[k - 1]) start.push_back(k);
    }
  } else {
    tbb::parallel_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
      const Coord &ca = coord[a], &cb = coord[b];
      if (ca.x != cb.x) return ca.x < cb.x;
      if (ca.y != cb.y) return ca.y < cb.y;
      if (ca.z != cb.z) return ca.z < cb.z;
      return a < b;
    });
    for (std::size_t k = 0; k < order.size(); ++k) {
      const std::size_t a = order[k];
      if (k == 0 || coord[a].x != coord[order[k - 1]].x || coord[a].y != coord[order[k - 1]].y ||
          coord[a].z != coord[order[k - 1]].z)
        start.push_back(k);
    }
  }
  start.push_back(order.size());
  // 3. One output point per voxel run (parallel over runs).
  std::vector<std::size_t> runs;
  runs.reserve(start.size());
  for (std::size_t r = 0; r + 1 < start.size(); ++r)
    if (start[r + 1] - start[r] >= s.min_points_per_voxel) runs.push_back(r);
  const std::size_t m = runs.size();
  out.points.resize(m);
  if (cloud.hasIntensity()) out.intensity.resize(m);
  if (cloud.hasTimeOffset()) out.time_offset.resize(m);
  if (cloud.hasNormals()) out.normals.resize(m);
  if (cloud.hasRing()) out.ring.resize(m);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, m, 1024), [&](const auto& rr) {
    for (std::size_t j = rr.begin(); j != rr.end(); ++j) {
      const std::size_t b = start[runs[j]], e = start[runs[j] + 1];
      Eigen::Vector3d sum = Eigen::Vector3d::Zero(), nsum = Eigen::Vector3d::Zero();
      double isum = 0, tsum = 0;
      for (std::size_t k = b; k < e; ++k) {
        const std::size_t i = order[k];
        sum += cloud.points[i].head<3>().cast<double>();
        if (cloud.hasIntensity()) isum += cloud.intensity[i];
        if (cloud.hasTimeOffset()) tsum += cloud.time_offset[i];
        if (cloud.hasNormals()) nsum += cloud.normals[i].head<3>().cast<double>();
      }
      const double cnt = static_cast<double>(e - b);
      const Eigen::Vector3f c = (sum / cnt).cast<float>();
      out.points[j] = Eigen::Vector4f(c.x(), c.y(), c.z(), 1.f);
      if (cloud.hasIntensity()) out.intensity[j] = static_cast<float>(isum / cnt);
      if (cloud.hasTimeOffset()) out.time_offset[j] = static_cast<float>(tsum / cnt);
      if (cloud.hasNormals()) {
        const double nn = nsum.norm();
        const Eigen::Vector3f nv = nn > 1e-12 ? Eigen::Vector3f((nsum / nn).cast<float>()) : Eigen::Vector3f::Zero();
        out.normals[j] = Eigen::Vector4f(nv.x(), nv.y(), nv.z(), 0.f);
      }
      if (cloud.hasRing()) out.ring[j] = cloud.ring[order[b]];  // lowest input index (ties sorted by index)
    }
  });
  return out;
}

PointCloud removeNonFinite(const PointCloud& cloud) {
  return filterByMask(cloud, [](const Eigen::Vector4f& p) { return finite3(p); });
}

PointCloud rangeFilter(const PointCloud& cloud, double min_m, double max_m) {
  if (!(min_m >= 0.0) || !(max_m >= min_m))
    throw InvalidInput("rangeFilter: need 0 <= min_m <= max_m, got min_m " + std::to_string(min_m) + ", max_m " +
                       std::to_string(max_m));
  const double lo2 = min_m * min_m, hi2 = max_m * max_m;
  return filterByMask(cloud, [=](const Eigen::Vector4f& p) {
    if (!finite3(p)) return false;
    const double r2 = p.head<3>().cast<double>().squaredNorm();
    return r2 >= lo2 && r2 <= hi2;
  });
}

PointCloud cropBox(const PointCloud& cloud, const Eigen::Vector3f& mn, const Eigen::Vector3f& mx, bool negative) {
  if (!(mn.array() <= mx.array()).all())
    throw InvalidInput("cropBox: min must be <= max on every axis");
  return filterByMask(cloud, [=](const Eigen::Vector4f& p) {
    if (!finite3(p)) return false;
    const bool in = (p.head<3>().array() >= mn.array()).all() && (p.head<3>().array() <= mx.array()).all();
    return in != negative;
  });
}

PointCloud radiusCrop(const PointCloud& cloud, const Eigen::Vector3f& center, double radius_m) {
  if (!(radius_m >= 0.0) || !center.allFinite())
    throw InvalidInput("radiusCrop: radius must be >= 0 and the center finite");
  const double r2 = radius_m * radius_m;
  const Eigen::Vector3d c = center.cast<double>();
  return filterByMask(cloud, [=](const Eigen::Vector4f& p) {
    if (!finite3(p)) return false;
    return (p.head<3>().cast<double>() - c).squaredNorm() <= r2;
  });
}

}  // namespace vdbloc
