/// @file pose.hpp
/// @brief SE(3) poses on Eigen. Variables carry frame names: `T_world_lidar` maps lidar-frame
/// points into the world frame (p_world = T_world_lidar * p_lidar).
#pragma once

#include <Eigen/Geometry>
#include <vector>

namespace vdbloc {

using Pose3 = Eigen::Isometry3d;

/// Roll/pitch/yaw in radians, intrinsic Z-Y-X (yaw about z, then pitch about y, then roll about x),
/// as ROS tf and PCL use: R = Rz(yaw) * Ry(pitch) * Rx(roll).
Pose3 poseFromXYZRPY(double x, double y, double z, double roll, double pitch, double yaw);
/// Inverse of poseFromXYZRPY: returns (x, y, z, roll, pitch, yaw).
Eigen::Matrix<double, 6, 1> poseToXYZRPY(const Pose3& T);
/// Re-orthonormalises the rotation part (e.g. after reading 3x4 text with rounding).
Pose3 orthonormalized(const Eigen::Matrix4d& M);
/// Geodesic interpolation: translation linear, rotation slerp, s in [0,1].
Pose3 interpolate(const Pose3& a, const Pose3& b, double s);
/// Rotation angle of T in radians, in [0, pi].
double rotationAngle(const Pose3& T);
/// SE(3) exponential of a twist (rho, phi): first three translation, last three rotation.
Pose3 expSE3(const Eigen::Matrix<double, 6, 1>& xi);
/// Rotation vector of R (SO(3) log).
Eigen::Vector3d logSO3(const Eigen::Matrix3d& R);

/// A pose with a time stamp in seconds.
struct StampedPose {
  double stamp = 0.0;  ///< [s]
  Pose3 T = Pose3::Identity();
};
using Trajectory = std::vector<StampedPose>;

/// Pose at time t by interpolation between the neighbouring stamps (clamped at the ends).
/// Throws InvalidInput for an empty trajectory.
Pose3 poseAt(const Trajectory& traj, double t);

}  // namespace vdbloc
