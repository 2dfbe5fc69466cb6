// Voxel thinning for the simulator (internal). TEMPORARY minimal version until core/filters.hpp
// (voxelDownsample) lands in main: one point per voxel at the centroid, intensity averaged,
// deterministic order (sorted by voxel key).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <vector>

#include "vdbloc/core/point_cloud.hpp"

namespace vdbloc::sim::detail {
inline PointCloud voxelThin(const PointCloud& cloud, double leaf) {
  struct K {
    std::int64_t x, y, z;
    std::uint32_t i;
  };
  std::vector<K> keys(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const auto& p = cloud.points[i];
    keys[i] = {static_cast<std::int64_t>(std::floor(p.x() / leaf)), static_cast<std::int64_t>(std::floor(p.y() / leaf)),
               static_cast<std::int64_t>(std::floor(p.z() / leaf)), static_cast<std::uint32_t>(i)};
  }
  std::sort(keys.begin(), keys.end(), [](const K& a, const K& b) {
    if (a.x != b.x) return a.x < b.x;
    if (a.y != b.y) return a.y < b.y;
    if (a.z != b.z) return a.z < b.z;
    return a.i < b.i;
  });
  PointCloud out;
  out.frame_id = cloud.frame_id;
  out.stamp = cloud.stamp;
  const bool hi = cloud.hasIntensity();
  for (std::size_t a = 0; a < keys.size();) {
    std::size_t b = a;
    Eigen::Vector3d s = Eigen::Vector3d::Zero();
    double si = 0;
    while (b < keys.size() && keys[b].x == keys[a].x && keys[b].y == keys[a].y && keys[b].z == keys[a].z) {
      s += cloud.points[keys[b].i].head<3>().cast<double>();
      if (hi) si += cloud.intensity[keys[b].i];
      ++b;
    }
    const double n = static_cast<double>(b - a);
    out.push_back((s / n).cast<float>());
    if (hi) out.intensity.push_back(static_cast<float>(si / n));
    a = b;
  }
  return out;
}
}  // namespace vdbloc::sim::detail
