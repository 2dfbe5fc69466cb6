/// @file pose2.hpp
/// @brief Planar poses (x, y, theta) for the 2D localization module.
///
/// `T_a_b` convention as in 3D: a Pose2 named T_map_base maps base-frame points into the map frame.
#pragma once

#include <cmath>

#include "vdbloc/core/pose.hpp"

namespace vdbloc::twod {

/// Wraps an angle to (-pi, pi].
inline double normalizeAngle(double a) {
  a = std::fmod(a + M_PI, 2.0 * M_PI);
  if (a <= 0.0) a += 2.0 * M_PI;
  return a - M_PI;
}

/// Planar rigid transform: rotation by theta, then translation (x, y).
struct Pose2 {
  double x = 0.0;      ///< [m]
  double y = 0.0;      ///< [m]
  double theta = 0.0;  ///< [rad]

  Pose2() = default;
  Pose2(double x_, double y_, double theta_) : x(x_), y(y_), theta(theta_) {}

  /// this * o (apply o first, then this).
  Pose2 operator*(const Pose2& o) const {
    const double c = std::cos(theta), s = std::sin(theta);
    return {x + c * o.x - s * o.y, y + s * o.x + c * o.y, normalizeAngle(theta + o.theta)};
  }
  Pose2 inverse() const {
    const double c = std::cos(theta), s = std::sin(theta);
    return {-c * x - s * y, s * x - c * y, normalizeAngle(-theta)};
  }
  /// Transforms a point (px, py) of this pose's child frame into its parent frame.
  void apply(double px, double py, double& ox, double& oy) const {
    const double c = std::cos(theta), s = std::sin(theta);
    ox = x + c * px - s * py;
    oy = y + s * px + c * py;
  }
  /// As a 3D pose (z = 0, yaw = theta).
  Pose3 toPose3() const { return poseFromXYZRPY(x, y, 0.0, 0.0, 0.0, theta); }
  static Pose2 fromPose3(const Pose3& T) {
    return {T.translation().x(), T.translation().y(), std::atan2(T.linear()(1, 0), T.linear()(0, 0))};
  }
};

/// Relative pose a^-1 * b ("b in the frame of a").
inline Pose2 between(const Pose2& a, const Pose2& b) { return a.inverse() * b; }

/// Interpolation between a and b (translation linear, angle along the shortest arc), s in [0,1].
inline Pose2 interpolate(const Pose2& a, const Pose2& b, double s) {
  return {a.x + s * (b.x - a.x), a.y + s * (b.y - a.y), normalizeAngle(a.theta + s * normalizeAngle(b.theta - a.theta))};
}

}  // namespace vdbloc::twod
