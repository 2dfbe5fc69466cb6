/// @file gps_pf.hpp
/// @brief GPS particle filter for a planar vehicle: particles propagated by wheel odometry and IMU
/// heading with Gaussian noise, weighted by a heavy-tailed likelihood of the distance to the GPS fix
/// (robust to multipath jumps), low-variance resampling on an ESS threshold, and per-particle paths
/// kept in a shared ancestry tree so that the chosen trajectory is the best *surviving* path (the
/// smoothed history of the winning particle, not the sequence of filtered means).
///
/// Also a simulator of a planar route with noisy odometry, a drifting IMU heading and GPS with
/// noise, outages and multipath jumps, and an experiment that scores the filter against raw GPS
/// and odometry alone. Frames: a local east-north plane, metres, yaw in radians (counter-clockwise
/// from x). Namespace `vdbloc::gps` keeps these planar types apart from the 2D localization module.
#pragma once

#include <cstddef>
#include <cstdint>
#include <random>
#include <string>
#include <vector>

namespace vdbloc::gps {

/// Planar pose in the local east-north frame.
struct Pose2D {
  double x = 0.0;    ///< [m]
  double y = 0.0;    ///< [m]
  double yaw = 0.0;  ///< [rad]
};

/// One odometry step: distance driven since the previous step and the IMU heading at its end.
struct OdometryStep {
  double stamp = 0.0;       ///< [s]
  double distance_m = 0.0;  ///< forward distance travelled during the step (wheel odometry) [m]
  double yaw_imu_rad = 0.0; ///< absolute heading from the IMU / AHRS (biased, noisy) [rad]
};

/// A GPS position fix in the local frame.
struct GpsFix {
  double stamp = 0.0;  ///< [s]
  double x = 0.0;      ///< [m]
  double y = 0.0;      ///< [m]
};

/// Settings of the particle filter. Noise values are per odometry step unless stated.
struct GpsPfSettings {
  int num_particles = 400;                   ///< particles
  double distance_sigma_rel = 0.01;          ///< relative noise on each step's distance
  double distance_sigma_m = 0.02;            ///< absolute noise on each step's distance [m]
  double heading_sigma_rad = 0.003;          ///< white heading noise added to the IMU heading [rad]
  double heading_bias_walk_rad = 0.0005;     ///< random walk of each particle's IMU heading bias [rad/step]
  double initial_heading_bias_sigma_rad = 0.07;  ///< prior spread of the heading bias [rad] (4 deg)
  double scale_walk = 2e-5;                  ///< random walk of each particle's odometry scale [1/step]
  double initial_scale_sigma = 0.03;         ///< prior spread of the odometry scale around 1
  double initial_position_sigma_m = 5.0;     ///< prior spread around the first GPS fix [m]
  double gps_sigma_m = 5.0;                  ///< GPS noise, per axis [m]
  double gps_outlier_prob = 0.15;            ///< weight of the heavy-tailed (multipath) component
  double gps_outlier_scale_m = 30.0;         ///< scale of the 2D Cauchy outlier component [m]
  double resample_ess_ratio = 0.5;           ///< resample when ESS < ratio * num_particles
  int compaction_interval = 64;              ///< steps between garbage collections of the path tree
  std::uint64_t seed = 1;                    ///< random seed (deterministic runs)
};

/// Counters of a run.
struct GpsPfStats {
  std::size_t steps = 0;           ///< predict() calls
  std::size_t updates = 0;         ///< update() calls
  std::size_t resamples = 0;       ///< resampling events
  std::size_t path_nodes = 0;      ///< nodes held by the shared path tree now
  std::size_t path_nodes_peak = 0; ///< largest tree size seen (memory bound)
  std::size_t naive_path_nodes = 0;///< what N independent full paths would hold: N * (steps + 1)
  double min_ess = 0.0;            ///< smallest effective sample size seen before a resampling
};

/// Robust GPS likelihood: (1 - e) N2(r; sigma) + e Cauchy2(r; s), r = distance to the fix.
/// Returns the log density [1/m^2]. Exposed for tests.
double gpsLogLikelihood(double distance_m, const GpsPfSettings& s);

/// Indices chosen by low-variance (systematic) resampling of normalised weights, with one uniform
/// draw u in [0, 1/N). Exposed for tests.
std::vector<std::size_t> lowVarianceResample(const std::vector<double>& weights, double u);

/// The particle filter. Call initialize() once, then predict() per odometry step and update()
/// when a GPS fix arrives (nothing during outages).
class GpsParticleFilter {
public:
  explicit GpsParticleFilter(const GpsPfSettings& settings = {});

  /// Spreads the particles around `pose` (position sigma from the settings, heading bias prior).
  void initialize(const Pose2D& pose, double stamp = 0.0);
  bool initialized() const noexcept { return !particles_.empty(); }
  /// Propagates every particle by the odometry step (throws InvalidInput on non-finite input or
  /// a negative distance, or before initialize()).
  void predict(const OdometryStep& step);
  /// Weights by the fix and resamples if the ESS falls below the threshold. Returns the ESS
  /// before resampling. Throws InvalidInput on a non-finite fix or before initialize().
  double update(const GpsFix& fix);

  /// Weighted mean pose of the particles now (the filtered estimate).
  Pose2D mean() const;
  /// Effective sample size of the current weights.
  double ess() const;
  /// Path of the surviving particle with the largest accumulated GPS log-likelihood: one pose per
  /// step since initialize() (initial pose first).
  std::vector<Pose2D> bestPath() const;
  /// Time stamps matching bestPath().
  const std::vector<double>& stamps() const noexcept { return stamps_; }
  const GpsPfStats& stats() const noexcept { return stats_; }
  const GpsPfSettings& settings() const noexcept { return s_; }

private:
  struct Particle {
    double x, y, yaw, bias, scale;
    double logw;     // normalised log weight
    double loglik;   // accumulated GPS log-likelihood along the particle's path
    std::int32_t node;
  };
  struct Node {
    float x, y, yaw;
    std::int32_t parent;
  };
  std::int32_t addNode(const Particle& p, std::int32_t parent);
  void compact();
  void resample();

  GpsPfSettings s_;
  std::mt19937_64 rng_;
  std::vector<Particle> particles_;
  std::vector<Node> nodes_;
  std::vector<double> stamps_;
  GpsPfStats stats_;
};

// ---------------------------------------------------------------------------------------------
// Simulator and experiment

/// Settings of the planar route simulator.
struct GpsSimSettings {
  double duration_s = 900.0;            ///< length of the drive [s]
  double dt_s = 0.1;                    ///< odometry period [s]
  double speed_mps = 10.0;              ///< nominal speed [m/s]
  double gps_period_s = 1.0;            ///< GPS period [s]
  double gps_sigma_m = 5.0;             ///< GPS white noise per axis [m]
  double odom_scale_error = 0.02;       ///< true wheel-odometry scale error (2 %)
  double odom_sigma_m = 0.02;           ///< odometry noise per step [m]
  double imu_bias_rad = 0.035;          ///< initial IMU heading bias [rad] (2 deg)
  double imu_bias_walk_rad = 0.0003;    ///< heading-bias random walk per step [rad]
  double imu_sigma_rad = 0.003;         ///< IMU heading white noise [rad]
  int outages = 3;                      ///< GPS outages
  double outage_s = 45.0;               ///< length of each outage [s]
  int jumps = 4;                        ///< multipath episodes
  double jump_s = 10.0;                 ///< length of each episode [s]
  double jump_offset_m = 35.0;          ///< offset of the fixes during an episode [m]
  std::uint64_t seed = 1;               ///< route and noise seed
};

/// One simulated drive: truth and sensor streams.
struct GpsSimData {
  std::vector<double> stamps;          ///< per odometry step (stamps[0] = start)
  std::vector<Pose2D> truth;           ///< true pose per stamp
  std::vector<OdometryStep> odometry;  ///< odometry[k] leads from stamps[k] to stamps[k+1]
  std::vector<GpsFix> gps;             ///< fixes that were received (not during outages)
  std::vector<std::size_t> gps_step;   ///< index into stamps of each fix
  std::vector<bool> gps_is_jump;       ///< fix belongs to a multipath episode
  std::vector<bool> in_outage;         ///< per stamp: GPS unavailable
};

/// Simulates a drive through a street grid (straight legs, rounded 90 deg turns).
GpsSimData simulateGpsDrive(const GpsSimSettings& settings);

/// Position error statistics of one estimate against the truth [m].
struct TrajectoryError {
  std::size_t samples = 0;
  double rmse_m = 0.0;
  double mean_m = 0.0;
  double max_m = 0.0;
  double outage_rmse_m = 0.0;  ///< over the stamps inside GPS outages (0 if none)
  double final_m = 0.0;        ///< error at the last sample
};

/// Result of runGpsPfExperiment().
struct GpsPfExperiment {
  TrajectoryError pf_best_path;   ///< best surviving path (smoothed), at every step
  TrajectoryError pf_filtered;    ///< online weighted mean, at every step
  TrajectoryError raw_gps;        ///< at each received fix (outages have none; jumps included)
  TrajectoryError odometry_only;  ///< dead reckoning from the true start pose, at every step
  GpsPfStats stats;
  double distance_m = 0.0;        ///< length of the drive
  double runtime_ms = 0.0;        ///< wall time of the filter over the drive
  std::vector<Pose2D> best_path;  ///< for plots
  std::vector<Pose2D> filtered;
  std::vector<Pose2D> odometry_path;
};

/// Simulates a drive and runs the filter over it.
GpsPfExperiment runGpsPfExperiment(const GpsSimSettings& sim, const GpsPfSettings& pf);
/// Runs the filter over given data (truth used only for scoring).
GpsPfExperiment runGpsPfExperiment(const GpsSimData& data, const GpsPfSettings& pf);

}  // namespace vdbloc::gps
