// Test helpers: point samplings of analytic shapes and their exact ray intersections.
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <limits>
#include <random>

#include "vdbloc/core/point_cloud.hpp"

namespace vdbloc::test {

/// Fibonacci sampling of a sphere with about `spacing` between neighbours.
inline PointCloud sphereCloud(const Eigen::Vector3f& c, float R, float spacing) {
  const int n = int(4.0 * M_PI * R * R / (spacing * spacing)) + 1;
  PointCloud pc;
  const double ga = M_PI * (3.0 - std::sqrt(5.0));
  for (int i = 0; i < n; ++i) {
    const double z = 1.0 - 2.0 * (i + 0.5) / n, r = std::sqrt(1.0 - z * z), th = ga * i;
    pc.push_back(c + R * Eigen::Vector3f(float(r * std::cos(th)), float(r * std::sin(th)), float(z)));
  }
  return pc;
}

/// Grid of points on the rectangle centre c, spanned by unit vectors u, v, half sizes a, b.
inline PointCloud planeCloud(const Eigen::Vector3f& c, const Eigen::Vector3f& u, const Eigen::Vector3f& v, float a,
                             float b, float spacing) {
  PointCloud pc;
  for (float x = -a; x <= a + 1e-6f; x += spacing)
    for (float y = -b; y <= b + 1e-6f; y += spacing) pc.push_back(c + x * u + y * v);
  return pc;
}

/// The six faces of an axis-aligned box (a room), centre c, half extents h.
inline PointCloud boxCloud(const Eigen::Vector3f& c, const Eigen::Vector3f& h, float spacing) {
  PointCloud pc;
  const Eigen::Vector3f ex = Eigen::Vector3f::UnitX(), ey = Eigen::Vector3f::UnitY(), ez = Eigen::Vector3f::UnitZ();
  for (int s = -1; s <= 1; s += 2) {
    pc.append(planeCloud(c + s * h.x() * ex, ey, ez, h.y(), h.z(), spacing));
    pc.append(planeCloud(c + s * h.y() * ey, ex, ez, h.x(), h.z(), spacing));
    pc.append(planeCloud(c + s * h.z() * ez, ex, ey, h.x(), h.y(), spacing));
  }
  return pc;
}

/// Ray-sphere: first t > 0 or +inf.
inline float raySphere(const Eigen::Vector3f& o, const Eigen::Vector3f& d, const Eigen::Vector3f& c, float R) {
  const Eigen::Vector3f oc = o - c;
  const float b = oc.dot(d), cc = oc.squaredNorm() - R * R, disc = b * b - cc;
  if (disc < 0) return std::numeric_limits<float>::infinity();
  const float s = std::sqrt(disc);
  const float t = -b - s > 0 ? -b - s : -b + s;
  return t > 0 ? t : std::numeric_limits<float>::infinity();
}

/// Ray from inside an axis-aligned box to its boundary.
inline float rayBoxInside(const Eigen::Vector3f& o, const Eigen::Vector3f& d, const Eigen::Vector3f& c,
                          const Eigen::Vector3f& h, int* axis = nullptr) {
  float t = std::numeric_limits<float>::infinity();
  for (int a = 0; a < 3; ++a) {
    if (std::abs(d[a]) < 1e-9f) continue;
    const float ta = ((d[a] > 0 ? c[a] + h[a] : c[a] - h[a]) - o[a]) / d[a];
    if (ta > 0 && ta < t) {
      t = ta;
      if (axis) *axis = a;
    }
  }
  return t;
}

}  // namespace vdbloc::test
