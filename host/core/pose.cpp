#include "vdbloc/core/pose.hpp"

#include <algorithm>
#include <cmath>

#include "vdbloc/core/errors.hpp"

namespace vdbloc {

Pose3 poseFromXYZRPY(double x, double y, double z, double roll, double pitch, double yaw) {
  Pose3 T = Pose3::Identity();
  T.linear() = (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
                Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  T.translation() = Eigen::Vector3d(x, y, z);
  return T;
}

Eigen::Matrix<double, 6, 1> poseToXYZRPY(const Pose3& T) {
  const Eigen::Matrix3d R = T.rotation();
  Eigen::Matrix<double, 6, 1> v;
  v.head<3>() = T.translation();
  const double sp = std::clamp(-R(2, 0), -1.0, 1.0);
  v(4) = std::asin(sp);
  if (std::abs(sp) < 1.0 - 1e-12) {
    v(3) = std::atan2(R(2, 1), R(2, 2));
    v(5) = std::atan2(R(1, 0), R(0, 0));
  } else {  // gimbal lock: put everything into yaw
    v(3) = 0.0;
    v(5) = std::atan2(-R(0, 1), R(1, 1));
  }
  return v;
}

Pose3 orthonormalized(const Eigen::Matrix4d& M) {
  Pose3 T = Pose3::Identity();
  Eigen::Quaterniond q(M.block<3, 3>(0, 0));
  q.normalize();
  T.linear() = q.toRotationMatrix();
  T.translation() = M.block<3, 1>(0, 3);
  return T;
}

Pose3 interpolate(const Pose3& a, const Pose3& b, double s) {
  Pose3 T = Pose3::Identity();
  const Eigen::Quaterniond qa(a.rotation()), qb(b.rotation());
  T.linear() = qa.slerp(s, qb).toRotationMatrix();
  T.translation() = (1.0 - s) * a.translation() + s * b.translation();
  return T;
}

double rotationAngle(const Pose3& T) {
  const double c = std::clamp((T.rotation().trace() - 1.0) * 0.5, -1.0, 1.0);
  return std::acos(c);
}

static Eigen::Matrix3d hat(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

Pose3 expSE3(const Eigen::Matrix<double, 6, 1>& xi) {
  const Eigen::Vector3d rho = xi.head<3>(), phi = xi.tail<3>();
  const double th = phi.norm();
  const Eigen::Matrix3d W = hat(phi);
  Eigen::Matrix3d R, V;
  if (th < 1e-10) {
    R = Eigen::Matrix3d::Identity() + W;
    V = Eigen::Matrix3d::Identity() + 0.5 * W;
  } else {
    const double a = std::sin(th) / th, b = (1 - std::cos(th)) / (th * th), c = (1 - a) / (th * th);
    R = Eigen::Matrix3d::Identity() + a * W + b * W * W;
    V = Eigen::Matrix3d::Identity() + b * W + c * W * W;
  }
  Pose3 T = Pose3::Identity();
  T.linear() = R;
  T.translation() = V * rho;
  return T;
}

Eigen::Vector3d logSO3(const Eigen::Matrix3d& R) {
  const Eigen::AngleAxisd aa(R);
  return aa.angle() * aa.axis();
}

Pose3 poseAt(const Trajectory& traj, double t) {
  if (traj.empty()) throw InvalidInput("poseAt: empty trajectory");
  if (t <= traj.front().stamp) return traj.front().T;
  if (t >= traj.back().stamp) return traj.back().T;
  auto it = std::lower_bound(traj.begin(), traj.end(), t,
                             [](const StampedPose& p, double v) { return p.stamp < v; });
  const StampedPose& b = *it;
  const StampedPose& a = *(it - 1);
  const double dt = b.stamp - a.stamp;
  return interpolate(a.T, b.T, dt > 0 ? (t - a.stamp) / dt : 0.0);
}

}  // namespace vdbloc
