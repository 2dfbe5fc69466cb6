// Test clouds for the scan preprocessing (tests/test_preprocess.cpp, tests/gpu/test_preprocess_cuda.cpp,
// bench/bench_preprocess.cpp) and a bitwise comparison of two clouds.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <random>
#include <sstream>
#include <string>

#include "vdbloc/core/filters.hpp"
#include "vdbloc/core/point_cloud.hpp"
#include "vdbloc/core/preprocess.hpp"

namespace vdbloc::test {

/// The preprocessing's CPU reference: rangeFilter, then voxelDownsample (leaf > 0, non-empty).
inline PointCloud referencePreprocess(const PointCloud& scan, double lo, double hi, double leaf) {
  const PointCloud f = rangeFilter(scan, lo, hi);
  return (leaf > 0 && !f.empty()) ? voxelDownsample(f, leaf) : f;
}
inline PointCloud referencePreprocess(const PointCloud& scan, const ScanPreprocessSettings& s) {
  return referencePreprocess(scan, s.min_range_m, s.max_range_m, s.voxel_m);
}

/// An OS0-128-sized scan (128 beams over +-45 deg x 1024 columns = 131,072 points) of a box room
/// 30 x 20 x 8 m around the sensor with 1 cm range noise, plus what the preprocessing must drop or
/// get exactly right: NaN and Inf points, points nearer than 0.5 m and farther than 80 m, points
/// exactly at 0.5 m / 80 m, coordinates on voxel boundaries (multiples of 0.25 m, -0.0).
/// `attributes`: intensity, time offset, ring and unit normals too.
inline PointCloud os0LikeScan(unsigned seed, bool attributes) {
  constexpr int kBeams = 128, kColumns = 1024;
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.01);
  std::uniform_real_distribution<float> u01(0.f, 1.f);
  const double lo[3] = {-12.0, -9.0, -1.5}, hi[3] = {18.0, 11.0, 6.5};
  PointCloud c;
  c.stamp = 12.5;
  c.frame_id = "os_lidar";
  c.reserve(std::size_t(kBeams) * kColumns);
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  for (int col = 0; col < kColumns; ++col) {
    const double az = 2.0 * M_PI * col / kColumns;
    for (int b = 0; b < kBeams; ++b) {
      const double el = (-45.0 + 90.0 * b / (kBeams - 1)) * M_PI / 180.0;
      const double d[3] = {std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el)};
      double t = std::numeric_limits<double>::infinity();
      for (int a = 0; a < 3; ++a) {
        if (d[a] > 1e-9) t = std::min(t, hi[a] / d[a]);
        if (d[a] < -1e-9) t = std::min(t, lo[a] / d[a]);
      }
      t += noise(rng);
      Eigen::Vector3f p(float(t * d[0]), float(t * d[1]), float(t * d[2]));
      const std::size_t i = c.size();
      if (i % 97 == 5) p.x() = nan;
      if (i % 211 == 7) p.y() = (i % 2) ? inf : -inf;
      if (i % 131 == 3) p *= 0.02f;                       // inside the robot body (< 0.5 m)
      if (i % 173 == 11) p *= 9.f;                        // beyond 80 m (the room is at most 22 m away)
      if (i % 499 == 13) p = Eigen::Vector3f(0.5f, 0.f, 0.f);   // exactly at min range: kept
      if (i % 503 == 17) p = Eigen::Vector3f(0.f, -80.f, 0.f);  // exactly at max range: kept
      if (i % 509 == 19) p = Eigen::Vector3f(2.25f, -0.f, 1.f); // on voxel boundaries, -0.0
      if (i % 521 == 23) p = Eigen::Vector3f(std::round(p.x() * 4.f) / 4.f, std::round(p.y() * 4.f) / 4.f, p.z());
      c.push_back(p);
      if (attributes) {
        c.intensity.push_back(100.f * u01(rng));
        c.time_offset.push_back(0.1f * float(col) / kColumns);
        c.ring.push_back(static_cast<std::uint16_t>(b));
        Eigen::Vector3f n(u01(rng) - 0.5f, u01(rng) - 0.5f, u01(rng) - 0.5f);
        if (i % 307 == 1) n = Eigen::Vector3f(1.f, 0.f, 0.f);
        n.normalize();
        c.normals.emplace_back(n.x(), n.y(), n.z(), 0.f);
      }
    }
  }
  return c;
}

/// Empty when a and b are equal bit for bit (points, every attribute, stamp, frame), else what differs first.
inline std::string bitwiseDifference(const PointCloud& a, const PointCloud& b) {
  std::ostringstream os;
  if (a.size() != b.size()) return (os << "size " << a.size() << " vs " << b.size(), os.str());
  if (a.stamp != b.stamp || a.frame_id != b.frame_id) return "stamp or frame_id";
  if (a.hasIntensity() != b.hasIntensity() || a.hasTimeOffset() != b.hasTimeOffset() || a.hasNormals() != b.hasNormals() ||
      a.hasRing() != b.hasRing())
    return "attribute presence";
  auto same = [](const void* x, const void* y, std::size_t bytes) { return bytes == 0 || std::memcmp(x, y, bytes) == 0; };
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (!same(a.points[i].data(), b.points[i].data(), sizeof(float) * 4))
      return (os << "point " << i << ": " << a.points[i].transpose() << " vs " << b.points[i].transpose(), os.str());
    if (a.hasIntensity() && !same(&a.intensity[i], &b.intensity[i], sizeof(float)))
      return (os << "intensity " << i << ": " << a.intensity[i] << " vs " << b.intensity[i], os.str());
    if (a.hasTimeOffset() && !same(&a.time_offset[i], &b.time_offset[i], sizeof(float)))
      return (os << "time_offset " << i, os.str());
    if (a.hasNormals() && !same(a.normals[i].data(), b.normals[i].data(), sizeof(float) * 4))
      return (os << "normal " << i << ": " << a.normals[i].transpose() << " vs " << b.normals[i].transpose(), os.str());
    if (a.hasRing() && a.ring[i] != b.ring[i]) return (os << "ring " << i, os.str());
  }
  return {};
}

}  // namespace vdbloc::test
