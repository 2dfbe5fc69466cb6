// A small analytic scene for the localization tests: a closed room with interior boxes and
// pillars (axis-aligned boxes), exact ray casting (slab method) for simulated scans, and a dense
// surface sampling as the prior map. Independent of the simulator and of the VDB map, so the
// tests are not circular.
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "vdbloc/core/point_cloud.hpp"
#include "vdbloc/core/pose.hpp"
#include "vdbloc/sensor/sensor_model.hpp"

namespace vdbloc::test {

struct Box {
  Eigen::Vector3d lo, hi;
};

struct RoomScene {
  Box room{{0, 0, 0}, {24, 16, 4}};  ///< seen from inside
  std::vector<Box> solids{
      {{3, 3, 0}, {4, 5, 1.2}},        {{8, 10, 0}, {8.6, 10.6, 4}},  {{14, 4, 0}, {14.6, 4.6, 4}},
      {{18, 11, 0}, {21, 12.2, 2.0}},  {{6, 13.5, 0}, {10, 16, 2.5}}, {{20, 2, 0}, {24, 3, 1.0}},
      {{11, 9.5, 0}, {12.5, 10.7, 0.8}},  {{1, 9, 0}, {1.8, 9.8, 3.0}},  {{16, 14, 0}, {16.5, 14.5, 1.5}},
  };

  /// Nearest hit of origin + t * d (d unit), t in (0, tmax]; infinity when none.
  double cast(const Eigen::Vector3d& o, const Eigen::Vector3d& d, double tmax) const {
    double best = std::numeric_limits<double>::infinity();
    // Room: exit distance from inside.
    double t_exit = std::numeric_limits<double>::infinity();
    for (int a = 0; a < 3; ++a) {
      if (std::abs(d[a]) < 1e-12) continue;
      const double t = ((d[a] > 0 ? room.hi[a] : room.lo[a]) - o[a]) / d[a];
      if (t > 0) t_exit = std::min(t_exit, t);
    }
    best = t_exit;
    for (const auto& b : solids) {
      double t0 = 0, t1 = std::numeric_limits<double>::infinity();
      bool miss = false;
      for (int a = 0; a < 3 && !miss; ++a) {
        if (std::abs(d[a]) < 1e-12) {
          if (o[a] < b.lo[a] || o[a] > b.hi[a]) miss = true;
          continue;
        }
        double ta = (b.lo[a] - o[a]) / d[a], tb = (b.hi[a] - o[a]) / d[a];
        if (ta > tb) std::swap(ta, tb);
        t0 = std::max(t0, ta);
        t1 = std::min(t1, tb);
        if (t0 > t1) miss = true;
      }
      if (!miss && t0 > 1e-9 && t0 < best) best = t0;
    }
    return best <= tmax ? best : std::numeric_limits<double>::infinity();
  }

  /// Dense samples on every visible surface (room walls, floor, ceiling; box faces) at `step`.
  PointCloud mapCloud(double step = 0.1) const {
    PointCloud c;
    auto face = [&](const Eigen::Vector3d& o, const Eigen::Vector3d& u, const Eigen::Vector3d& v) {
      const int nu = std::max(1, int(u.norm() / step)), nv = std::max(1, int(v.norm() / step));
      for (int i = 0; i <= nu; ++i)
        for (int j = 0; j <= nv; ++j) {
          const Eigen::Vector3d p = o + u * (double(i) / nu) + v * (double(j) / nv);
          c.push_back(p.cast<float>());
        }
    };
    auto boxFaces = [&](const Box& b, bool with_bottom) {
      const Eigen::Vector3d e = b.hi - b.lo;
      const Eigen::Vector3d X(e.x(), 0, 0), Y(0, e.y(), 0), Z(0, 0, e.z());
      face(b.lo, X, Z);
      face(b.lo + Y, X, Z);
      face(b.lo, Y, Z);
      face(b.lo + X, Y, Z);
      face(b.lo + Z, X, Y);
      if (with_bottom) face(b.lo, X, Y);
    };
    boxFaces(room, true);
    for (const auto& b : solids) boxFaces(b, false);
    return c;
  }

  /// A simulated scan (sensor frame) at T_world_lidar with range noise.
  PointCloud scan(const SensorModel& s, const Pose3& T, std::mt19937& rng, double noise_m = 0.01, int column_stride = 2) const {
    std::normal_distribution<double> n(0.0, noise_m);
    PointCloud c;
    const auto dirs = s.directions();
    for (std::size_t b = 0; b < s.beams(); ++b)
      for (std::size_t col = 0; col < s.cols(); col += std::size_t(column_stride)) {
        const Eigen::Vector3d d = dirs[b * s.cols() + col].cast<double>();
        const double t = cast(T.translation(), T.rotation() * d, s.max_range_m);
        if (!std::isfinite(t) || t < s.min_range_m) continue;
        c.push_back(((t + n(rng)) * d).cast<float>());
      }
    return c;
  }
};

/// A path through the room: x from 4 to 20 along y = 7.5 with a gentle curve, sensor 0.7 m up.
inline Pose3 roomPath(double s) {
  const double x = 5.0 + 14.0 * s, y = 6.0 + 1.2 * std::sin(3.0 * s);
  const double yaw = std::atan2(1.2 * 3.0 * std::cos(3.0 * s), 14.0);
  return poseFromXYZRPY(x, y, 0.7, 0.01 * std::sin(20 * s), 0.01 * std::cos(17 * s), yaw);
}

}  // namespace vdbloc::test
