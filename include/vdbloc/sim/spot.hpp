/// @file spot.hpp
/// @brief A Boston Dynamics Spot-like legged robot walking a path: continuous body pose with gait
/// roll/pitch oscillation and body-height bob, stairs pitch, the LiDAR extrinsic, and leg odometry
/// with realistic drift.
///
/// Frames: `base` is Spot's body frame (x forward, y left, z up, at the body centre); the LiDAR frame
/// is `T_base_lidar` from it. World as in site.hpp.
#pragma once

#include <cstdint>
#include <vector>

#include "vdbloc/core/pose.hpp"
#include "vdbloc/sim/site.hpp"

namespace vdbloc::sim {

/// Motion parameters of the walking robot.
struct SpotSettings {
  double speed_mps = 1.0;              ///< walking speed on flat ground [m/s]
  double stairs_speed_mps = 0.5;       ///< speed on stairs [m/s]
  double max_yaw_rate_rps = 0.8;       ///< speed is reduced in turns so |yaw rate| stays below this [rad/s]
  double accel_mps2 = 0.5;             ///< acceleration / deceleration limit [m/s^2]
  double start_speed_mps = 0.3;        ///< speed at the first pose (walking off the fiducial) [m/s]
  double body_height_m = 0.52;         ///< body centre above the walkable surface [m]
  double gait_frequency_hz = 1.8;      ///< trot frequency (roll and pitch oscillate at it, height at twice it) [Hz]
  double roll_amplitude_deg = 1.5;     ///< gait roll amplitude [deg]
  double pitch_amplitude_deg = 1.0;    ///< gait pitch amplitude [deg]
  double bob_amplitude_m = 0.012;      ///< gait body-height amplitude [m]
  /// LiDAR mount: VLP-16 on the payload rail, 0.2 m above the body centre (about 0.1 m above the
  /// body's top), 0.05 m behind the centre, level.
  Pose3 T_base_lidar = Pose3(Eigen::Translation3d(-0.05, 0.0, 0.20));
};

/// Leg-odometry error model (per seed; the drift of one run is a fixed random draw in these ranges).
struct OdometrySettings {
  double scale_error_min = 0.01;       ///< |forward scale error| drawn in [min, max], random sign
  double scale_error_max = 0.02;
  double lateral_drift = 0.005;        ///< lateral slip per metre walked (random sign) [m/m]
  double yaw_drift_deg_per_m = 0.15;   ///< yaw bias per metre walked (random sign) [deg/m]
  double yaw_noise_deg = 0.03;         ///< white yaw noise per step [deg]
  double translation_noise_m = 0.002;  ///< white translation noise per step [m]
  double vertical_scale_error = 0.03;  ///< stairs: climbed height is under/over-estimated by this [1]
  double tilt_noise_deg = 0.05;        ///< roll/pitch (from the IMU) white noise, no drift [deg]
};

/// Continuous motion of Spot along Site::path.
class SpotMotion {
public:
  /// Builds the time parameterisation of `path` (x, y, surface z). Throws InvalidInput for a path
  /// with fewer than two points or bad settings.
  SpotMotion(const std::vector<Eigen::Vector3d>& path, const SpotSettings& settings, std::uint64_t seed);

  double duration() const noexcept { return times_.empty() ? 0.0 : times_.back(); }
  double length() const noexcept { return s_.empty() ? 0.0 : s_.back(); }
  const SpotSettings& settings() const noexcept { return settings_; }

  /// Body pose at time t (clamped to [0, duration()]): path position + body height, yaw along the
  /// path, pitch along the surface slope, plus gait oscillation.
  Pose3 T_world_base(double t) const;
  Pose3 T_world_lidar(double t) const { return T_world_base(t) * settings_.T_base_lidar; }
  /// Distance walked at time t [m].
  double distanceAt(double t) const;

private:
  SpotSettings settings_;
  std::vector<double> s_, times_, yaw_, z_, pitch_;
  std::vector<Eigen::Vector2d> xy_;
  double phase_roll_ = 0, phase_pitch_ = 0, phase_bob_ = 0;
};

/// Leg odometry at the given stamps: poses of the LiDAR frame in the world (T_world_lidar as
/// odometry believes it), starting exactly at the true pose of stamps[0] and drifting after it.
Trajectory legOdometry(const SpotMotion& motion, const std::vector<double>& stamps, const OdometrySettings& settings,
                       std::uint64_t seed);

}  // namespace vdbloc::sim
