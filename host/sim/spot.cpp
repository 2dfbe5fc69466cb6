#include "vdbloc/sim/spot.hpp"

#include <algorithm>
#include <cmath>

#include "random.hpp"
#include "vdbloc/core/errors.hpp"

namespace vdbloc::sim {

namespace {
constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;
double wrapPi(double a) {
  while (a > kPi) a -= 2 * kPi;
  while (a < -kPi) a += 2 * kPi;
  return a;
}
}  // namespace

SpotMotion::SpotMotion(const std::vector<Eigen::Vector3d>& path, const SpotSettings& st, std::uint64_t seed)
    : settings_(st) {
  if (path.size() < 2) throw InvalidInput("SpotMotion: the path needs at least two points");
  if (!(st.speed_mps > 0.05 && st.speed_mps < 3.0) || !(st.stairs_speed_mps > 0.05 && st.stairs_speed_mps <= st.speed_mps) ||
      !(st.accel_mps2 > 0) || !(st.max_yaw_rate_rps > 0) || !(st.start_speed_mps > 0) || !(st.gait_frequency_hz >= 0) ||
      !(st.body_height_m > 0))
    throw InvalidInput("SpotMotion: speeds, acceleration, yaw rate and body height must be positive (stairs speed <= speed)");
  const std::size_t n = path.size();
  // drop repeated points
  std::vector<Eigen::Vector3d> p;
  p.reserve(n);
  for (const auto& q : path)
    if (p.empty() || (q - p.back()).head<2>().norm() > 1e-6) p.push_back(q);
  if (p.size() < 2) throw InvalidInput("SpotMotion: the path has no length");
  const std::size_t m = p.size();
  // smoothed surface height: symmetric moving average over +-k points (about +-0.3 m of path);
  // symmetric in the point count so that a ramp stays an exact ramp
  std::vector<double> s2(m, 0.0);
  for (std::size_t i = 1; i < m; ++i) s2[i] = s2[i - 1] + (p[i] - p[i - 1]).head<2>().norm();
  z_.resize(m);
  {
    const double spacing = s2.back() / static_cast<double>(m - 1);
    const std::size_t k = std::max<std::size_t>(1, static_cast<std::size_t>(std::lround(0.3 / std::max(spacing, 1e-3))));
    for (std::size_t i = 0; i < m; ++i) {
      const std::size_t h = std::min({k, i, m - 1 - i});
      double sum = 0;
      for (std::size_t j = i - h; j <= i + h; ++j) sum += p[j].z();
      z_[i] = sum / static_cast<double>(2 * h + 1);
    }
  }
  // yaw from central differences over +-0.25 m, unwrapped
  yaw_.resize(m);
  {
    double prev = 0;
    for (std::size_t i = 0; i < m; ++i) {
      std::size_t a = i, b = i;
      while (a > 0 && s2[i] - s2[a] < 0.25) --a;
      while (b + 1 < m && s2[b] - s2[i] < 0.25) ++b;
      const Eigen::Vector2d d = (p[b] - p[a]).head<2>();
      double y = std::atan2(d.y(), d.x());
      if (i > 0) y = prev + wrapPi(y - prev);
      yaw_[i] = prev = y;
    }
  }
  // 3D arc length, pitch along the slope
  s_.assign(m, 0.0);
  pitch_.assign(m, 0.0);
  xy_.resize(m);
  for (std::size_t i = 0; i < m; ++i) xy_[i] = p[i].head<2>();
  for (std::size_t i = 1; i < m; ++i) s_[i] = s_[i - 1] + std::hypot(s2[i] - s2[i - 1], z_[i] - z_[i - 1]);
  for (std::size_t i = 0; i < m; ++i) {
    const std::size_t a = i > 0 ? i - 1 : i, b = i + 1 < m ? i + 1 : i;
    const double ds = s2[b] - s2[a];
    pitch_[i] = ds > 0 ? -std::atan2(z_[b] - z_[a], ds) : 0.0;
  }
  // speed profile
  std::vector<double> v(m);
  for (std::size_t i = 0; i < m; ++i) {
    const std::size_t a = i > 0 ? i - 1 : i, b = i + 1 < m ? i + 1 : i;
    const double ds = s2[b] - s2[a];
    const double curvature = ds > 0 ? std::abs(yaw_[b] - yaw_[a]) / ds : 0.0;
    double vmax = std::abs(pitch_[i]) > 0.1 ? st.stairs_speed_mps : st.speed_mps;
    if (curvature > 1e-9) vmax = std::min(vmax, st.max_yaw_rate_rps / curvature);
    v[i] = std::max(vmax, 0.1);
  }
  v[0] = std::min(v[0], st.start_speed_mps);
  for (std::size_t i = 1; i < m; ++i) v[i] = std::min(v[i], std::sqrt(v[i - 1] * v[i - 1] + 2 * st.accel_mps2 * (s_[i] - s_[i - 1])));
  v[m - 1] = std::min(v[m - 1], st.start_speed_mps);
  for (std::size_t i = m - 1; i-- > 0;) v[i] = std::min(v[i], std::sqrt(v[i + 1] * v[i + 1] + 2 * st.accel_mps2 * (s_[i + 1] - s_[i])));
  times_.assign(m, 0.0);
  for (std::size_t i = 1; i < m; ++i) times_[i] = times_[i - 1] + (s_[i] - s_[i - 1]) / (0.5 * (v[i] + v[i - 1]));

  detail::Rng rng(detail::hash3(seed, 0x5907, 0));
  phase_roll_ = rng.uniform(0, 2 * kPi);
  phase_pitch_ = phase_roll_ + kPi / 2;
  phase_bob_ = rng.uniform(0, 2 * kPi);
}

double SpotMotion::distanceAt(double t) const {
  if (t <= 0) return 0.0;
  if (t >= times_.back()) return s_.back();
  const auto it = std::upper_bound(times_.begin(), times_.end(), t);
  const std::size_t i = static_cast<std::size_t>(it - times_.begin()) - 1;
  const double u = (t - times_[i]) / (times_[i + 1] - times_[i]);
  return s_[i] + u * (s_[i + 1] - s_[i]);
}

Pose3 SpotMotion::T_world_base(double t) const {
  const double tc = std::clamp(t, 0.0, times_.back());
  std::size_t i = static_cast<std::size_t>(std::upper_bound(times_.begin(), times_.end(), tc) - times_.begin());
  i = i == 0 ? 0 : i - 1;
  if (i + 1 >= times_.size()) i = times_.size() - 2;
  const double u = std::clamp((tc - times_[i]) / (times_[i + 1] - times_[i]), 0.0, 1.0);
  auto lerp = [u](double a, double b) { return a + u * (b - a); };
  const Eigen::Vector2d xy = xy_[i] + u * (xy_[i + 1] - xy_[i]);
  const double w = 2 * kPi * settings_.gait_frequency_hz * t;
  const double z = lerp(z_[i], z_[i + 1]) + settings_.body_height_m + settings_.bob_amplitude_m * std::sin(2 * w + phase_bob_);
  const double yaw = lerp(yaw_[i], yaw_[i + 1]);
  const double pitch = lerp(pitch_[i], pitch_[i + 1]) + settings_.pitch_amplitude_deg * kDeg * std::sin(w + phase_pitch_);
  const double roll = settings_.roll_amplitude_deg * kDeg * std::sin(w + phase_roll_);
  return poseFromXYZRPY(xy.x(), xy.y(), z, roll, pitch, yaw);
}

Trajectory legOdometry(const SpotMotion& motion, const std::vector<double>& stamps, const OdometrySettings& o,
                       std::uint64_t seed) {
  Trajectory out;
  if (stamps.empty()) return out;
  if (!(o.scale_error_min >= 0 && o.scale_error_max >= o.scale_error_min && o.scale_error_max < 0.5))
    throw InvalidInput("legOdometry: need 0 <= scale_error_min <= scale_error_max < 0.5");
  detail::Rng rng(detail::hash3(seed, 0x0D0, 0));
  auto sign = [&] { return rng.chance(0.5) ? 1.0 : -1.0; };
  const double scale = 1.0 + sign() * rng.uniform(o.scale_error_min, o.scale_error_max);
  const double lateral = sign() * o.lateral_drift;
  const double yaw_bias = sign() * o.yaw_drift_deg_per_m * kDeg;
  const double vscale = 1.0 + sign() * o.vertical_scale_error;
  const Pose3& T_bl = motion.settings().T_base_lidar;

  Pose3 prev_true = motion.T_world_base(stamps[0]);
  out.push_back({stamps[0], prev_true * T_bl});
  Eigen::Matrix<double, 6, 1> prev_rpy = poseToXYZRPY(prev_true);
  Eigen::Vector3d p_odom = prev_true.translation();
  double yaw_odom = prev_rpy[5];
  for (std::size_t k = 1; k < stamps.size(); ++k) {
    if (!(stamps[k] > stamps[k - 1])) throw InvalidInput("legOdometry: stamps must increase");
    const Pose3 cur_true = motion.T_world_base(stamps[k]);
    const Eigen::Matrix<double, 6, 1> rpy = poseToXYZRPY(cur_true);
    const Eigen::Vector3d dpw = cur_true.translation() - prev_true.translation();
    const double cy = std::cos(prev_rpy[5]), sy = std::sin(prev_rpy[5]);
    Eigen::Vector3d dl(cy * dpw.x() + sy * dpw.y(), -sy * dpw.x() + cy * dpw.y(), dpw.z());
    const double d = std::hypot(dl.x(), dl.y());
    dl.x() *= scale;
    dl.y() += lateral * d;
    dl.z() *= vscale;
    for (int a = 0; a < 3; ++a) dl[a] += o.translation_noise_m * rng.gaussian();
    const double co = std::cos(yaw_odom), so = std::sin(yaw_odom);
    p_odom += Eigen::Vector3d(co * dl.x() - so * dl.y(), so * dl.x() + co * dl.y(), dl.z());
    yaw_odom += wrapPi(rpy[5] - prev_rpy[5]) + yaw_bias * d + o.yaw_noise_deg * kDeg * rng.gaussian();
    const double roll = rpy[3] + o.tilt_noise_deg * kDeg * rng.gaussian();
    const double pitch = rpy[4] + o.tilt_noise_deg * kDeg * rng.gaussian();
    const Pose3 T_odom_base = poseFromXYZRPY(p_odom.x(), p_odom.y(), p_odom.z(), roll, pitch, yaw_odom);
    out.push_back({stamps[k], T_odom_base * T_bl});
    prev_true = cur_true;
    prev_rpy = rpy;
  }
  return out;
}

}  // namespace vdbloc::sim
