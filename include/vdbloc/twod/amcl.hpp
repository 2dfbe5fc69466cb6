/// @file amcl.hpp
/// @brief Adaptive Monte Carlo localization in a tri-state occupancy grid (Thrun, Burgard & Fox,
/// Probabilistic Robotics ch. 5, 6, 8; behaviour follows ROS amcl where it defines one).
///
/// - Motion: odometry model `sample_motion_model_odometry` (Table 5.6) with alpha1..alpha4.
/// - Measurement: likelihood field (Table 6.3, on a precomputed exact EDT) or beam model (Table 6.1,
///   rays cast in the grid; all particles x beams in one multi-threaded batch).
/// - Semi-occupied cells: particles never stand in them (init, recovery and motion samples are
///   rejected there); beam endpoints near semi-occupied cells are explained by their own mixture
///   component (`z_semi`, `sigma_semi`), and in the beam model semi-occupied cells may or may not
///   stop a ray (first-semi range scored with z_semi, first-occupied range with z_hit).
/// - KLD-sampling (Fox 2003) over 3D histogram bins, low-variance resampling (Table 4.4),
///   recovery with random particles driven by w_slow / w_fast (Table 8.3):
///   w_slow += a_slow (w_avg - w_slow), w_fast += a_fast (w_avg - w_fast),
///   p_random = max(0, 1 - w_fast / w_slow).
/// - Update thresholds like ROS amcl: the filter runs only after the odometry moved update_min_d
///   or turned update_min_a since the last filter update; in between the published pose is the last
///   estimate composed with the odometry increment.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "vdbloc/core/backend.hpp"
#include "vdbloc/twod/carmen.hpp"
#include "vdbloc/twod/occupancy_grid.hpp"

namespace vdbloc::twod {

enum class LaserModel { LikelihoodField, Beam };

/// AmclSettings::validate() refuses more particles than this (max_particles, global_particles).
constexpr int kMaxAmclParticles = 10000000;

struct AmclSettings {
  // --- filter
  int min_particles = 500;               ///< KLD lower bound
  int max_particles = 5000;              ///< KLD upper bound (tracking)
  int global_particles = 60000;          ///< particles of the uniform start (global localization)
  double kld_err = 0.01;                 ///< KLD epsilon
  double kld_z = 0.99;                   ///< upper standard normal quantile (z_{1-delta})
  double kld_bin_xy_m = 0.5;             ///< KLD histogram bin size [m]
  double kld_bin_theta_deg = 10.0;       ///< KLD histogram bin size [deg]
  double update_min_d = 0.2;             ///< translation that triggers a filter update [m]
  double update_min_a_deg = 30.0;        ///< rotation that triggers a filter update [deg]
  int resample_interval = 1;             ///< resample every n-th filter update
  double recovery_alpha_slow = 0.0;      ///< a_slow (0 disables recovery, as ROS amcl's default)
  double recovery_alpha_fast = 0.1;      ///< a_fast
  // --- odometry motion model (Probabilistic Robotics Table 5.6)
  double alpha1 = 0.2;                   ///< rotation noise from rotation
  double alpha2 = 0.2;                   ///< rotation noise from translation
  double alpha3 = 0.2;                   ///< translation noise from translation
  double alpha4 = 0.2;                   ///< translation noise from rotation
  // --- laser
  std::string laser_model = "likelihood_field";  ///< "likelihood_field" or "beam"
  int max_beams = 60;                    ///< beams used per scan (evenly spaced); <= 0: all
  double laser_min_range = 0.1;          ///< shorter returns are dropped [m]
  double laser_max_range = 20.0;         ///< returns at/over this are "max range" [m] (LF: dropped)
  double z_hit = 0.95;
  double z_short = 0.1;                  ///< beam model only
  double z_max = 0.05;                   ///< beam model only
  double z_rand = 0.05;
  double sigma_hit = 0.2;                ///< [m]
  double lambda_short = 0.1;             ///< beam model only [1/m]
  double laser_likelihood_max_dist = 2.0;///< likelihood field cap [m]
  double z_semi = 0.3;                   ///< mixture weight of semi-occupied endpoints
  double sigma_semi = 0.3;               ///< [m]
  double beam_weight_exponent = 0.1;     ///< log-likelihood multiplier (< 1 tempers overconfident beams)
  // --- laser mounting (base frame), CARMEN FLASER poses are already laser poses: keep 0
  double laser_x = 0.0, laser_y = 0.0, laser_yaw = 0.0;
  // --- initial state
  bool global_localization = true;       ///< uniform start over free space
  double init_x = 0.0, init_y = 0.0, init_theta = 0.0;  ///< used when global_localization is false
  double init_cov_xx = 0.25, init_cov_yy = 0.25, init_cov_aa = 0.0685;  ///< ROS defaults
  // --- output
  bool refine_estimate = true;           ///< polish the published pose by Gauss-Newton on the distance field
  double converged_std_m = 0.3;          ///< "converged": cluster std below this [m] and > 90 % of the weight in it
  // --- execution
  int threads = 0;                       ///< 0: all cores (TBB)
  std::string backend = "cpu";           ///< measurement batch: "cpu" (TBB), "cuda" or "auto" (CUDA if a device answers)
  std::uint64_t seed = 42;

  /// Reads keys equal to the field names; unknown keys throw ConfigError naming file and key.
  static AmclSettings fromYaml(const std::string& path);
  /// Applies the keys of YAML `text` on top of `base` (`name` is used in errors).
  static AmclSettings fromYamlText(const std::string& text, const std::string& name, AmclSettings base);
  std::string toYaml() const;
  /// Throws ConfigError for inconsistent values.
  void validate() const;
};

struct Particle {
  Pose2 pose;
  double weight = 0.0;
};

/// Per-update diagnostics.
struct AmclUpdateInfo {
  bool filter_ran = false;  ///< thresholds passed and the measurement was integrated
  bool resampled = false;
  int particles = 0;
  double w_avg = 0.0, w_slow = 0.0, w_fast = 0.0;
  int random_injected = 0;
  double std_xy_m = 0.0;    ///< sqrt(cov_xx + cov_yy) of the published cluster
  double cluster_weight = 0.0;  ///< share of the particle weight in the published cluster
  double time_ms = 0.0;     ///< filter update time
};

class Amcl {
public:
  Amcl(std::shared_ptr<const OccupancyGrid> map, AmclSettings settings);
  ~Amcl();
  Amcl(const Amcl&) = delete;
  Amcl& operator=(const Amcl&) = delete;

  /// Uniform over free cells, uniform heading (global localization), `n` particles (default
  /// settings.global_particles).
  void initGlobal(int n = 0);
  /// Gaussian around a pose with diagonal covariance (x, y, theta).
  void initGaussian(const Pose2& mean, const Eigen::Vector3d& cov_diag);

  /// Processes one scan with the robot odometry at its stamp. Returns diagnostics.
  AmclUpdateInfo update(const Pose2& odom, const LaserScan2D& scan);

  /// Current estimate of T_map_base (weighted mean of the particles, optionally refined) composed
  /// with the odometry since the last filter update.
  Pose2 estimate() const;
  /// Particle covariance (x, y, theta) at the last filter update.
  Eigen::Matrix3d covariance() const;
  bool converged() const;
  const std::vector<Particle>& particles() const;
  const AmclSettings& settings() const;
  const LikelihoodField& field() const;

  /// Measurement log-likelihood of `scan` for each pose (the batch used by update()): CPU (TBB) or
  /// CUDA, same per-particle math (kernels/amcl_math.hpp). Poses are laser poses (T_map_laser).
  /// `used` receives the backend that ran. Throws BackendUnavailable for an unavailable backend.
  std::vector<double> logLikelihoods(const std::vector<Pose2>& laser_poses, const LaserScan2D& scan, LaserModel model,
                                     Backend backend = Backend::Cpu, Backend* used = nullptr) const;

private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// KLD-sampling bound: number of particles needed for k occupied bins (Fox 2003, eq. 9).
int kldBound(int k, double err, double z, int min_n, int max_n);
/// Low-variance resampling indices (Table 4.4): n draws from normalized weights, one random offset.
std::vector<int> lowVarianceResample(const std::vector<double>& weights, int n, double u01);
/// Samples the odometry motion model: pose moved by odometry from odom_prev to odom_now.
Pose2 sampleMotionOdometry(const Pose2& pose, const Pose2& odom_prev, const Pose2& odom_now, double a1,
                           double a2, double a3, double a4, double g1, double g2, double g3);

/// Runs AMCL over a whole log (scans with odometry from their FLASER/ROBOTLASER odom fields, or the
/// nearest preceding ODOM message for RAWLASER). `progress` (may be null) is called with the scan
/// index. Returns one estimate per scan (T_map_laser, stamped with the scan's ipc_timestamp).
struct AmclRunResult {
  std::vector<StampedPose2> trajectory;
  std::vector<Eigen::Matrix3d> covariances;
  std::vector<AmclUpdateInfo> updates;   ///< per scan
  int converged_scan = -1;               ///< first scan at which the filter reported convergence
  double converged_share = 0.0;          ///< share of the scans from converged_scan on that report convergence
  double converged_stamp = 0.0;
  double mean_update_ms = 0.0;           ///< mean time of the updates that ran the filter
  int filter_updates = 0;
};
AmclRunResult runAmcl(std::shared_ptr<const OccupancyGrid> map, const CarmenLog& log,
                      const AmclSettings& settings, void (*progress)(std::size_t, std::size_t, void*) = nullptr,
                      void* progress_ctx = nullptr, std::size_t max_scans = 0);

}  // namespace vdbloc::twod
