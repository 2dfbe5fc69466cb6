/// @file trajectory_metrics.hpp
/// @brief Trajectory accuracy metrics: time association, ATE, RPE, heading error, success rate.
///
/// Conventions follow the `evo` package (Grupp 2017) so numbers can be cross-checked:
/// - association: each estimate stamp is matched to the nearest ground-truth stamp within
///   `max_dt_s`; every ground-truth pose is used at most once (evo's `associate_trajectories`).
/// - ATE (absolute trajectory error, evo's APE "translation part"): per matched pair
///   e_i = || t(T_gt_i^-1 * T_align * T_est_i) ||. For map-based localization the estimate is
///   already in the map frame, so by default no alignment is applied (T_align = I); with
///   `align = true` T_align is the least-squares SE(3) (Umeyama, no scale) fit of estimate to truth.
/// - RPE (relative pose error, evo's RPE over `rpe_delta` frames): for pairs (i, i+delta) of the
///   matched sequence, E = (G_i^-1 G_j)^-1 (P_i^-1 P_j); translation = ||t(E)||, rotation = angle(E).
/// - heading error: wrapped difference of yaw (atan2 of the rotated x axis in the map xy plane).
/// - success: a pair whose position error <= success_trans_m and rotation error <= success_rot_deg.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include "vdbloc/core/pose.hpp"

namespace vdbloc {

/// Settings of evaluateTrajectory().
struct TrajectoryMetricsSettings {
  double max_dt_s = 0.01;         ///< association tolerance between stamps [s] (evo's default)
  bool align = false;             ///< apply SE(3) Umeyama alignment of the estimate before ATE
  int rpe_delta = 1;              ///< RPE step in matched frames (>= 1)
  double success_trans_m = 0.2;   ///< success threshold on position error [m]
  double success_rot_deg = 2.0;   ///< success threshold on rotation error [deg]
};

/// One matched (estimate, ground truth) pair.
struct PosePair {
  double stamp = 0.0;  ///< estimate stamp [s]
  Pose3 T_est = Pose3::Identity();
  Pose3 T_gt = Pose3::Identity();
};

/// Summary statistics of one error series.
struct ErrorStats {
  double rmse = 0.0, mean = 0.0, median = 0.0, max = 0.0, min = 0.0, std = 0.0;
  std::size_t count = 0;
};

/// Everything evaluateTrajectory() computes. Errors per pair are kept (in pair order) for plots.
struct TrajectoryMetrics {
  std::size_t est_count = 0;        ///< poses in the estimate
  std::size_t gt_count = 0;         ///< poses in the ground truth
  std::size_t matched = 0;          ///< associated pairs
  bool aligned = false;             ///< alignment was applied
  Pose3 T_gt_est = Pose3::Identity();  ///< alignment applied to the estimate (identity if none)

  ErrorStats ate_m;                 ///< position error [m]
  ErrorStats rotation_deg;          ///< full rotation error [deg]
  ErrorStats heading_deg;           ///< yaw error [deg]
  ErrorStats rpe_trans_m;           ///< relative translation error over rpe_delta frames [m]
  ErrorStats rpe_rot_deg;           ///< relative rotation error over rpe_delta frames [deg]
  double success_rate = 0.0;        ///< share of matched pairs within both success thresholds
  double success_trans_m = 0.0;     ///< thresholds used
  double success_rot_deg = 0.0;

  std::vector<double> stamps;           ///< per pair [s]
  std::vector<double> position_errors;  ///< per pair [m]
  std::vector<double> rotation_errors;  ///< per pair [deg]
};

/// Pairs estimate and ground truth by stamp (see file comment). Both inputs may be unsorted.
/// Throws InvalidInput for max_dt_s < 0 or non-finite stamps.
std::vector<PosePair> associateByStamp(const Trajectory& est, const Trajectory& gt, double max_dt_s);

/// Least-squares rigid transform T (no scale) minimising sum || T * src_i - dst_i ||^2 (Umeyama 1991).
/// Throws InvalidInput for fewer than 3 points or mismatched sizes.
Pose3 umeyamaAlignment(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst);

/// Statistics (evo's definitions: std is the population standard deviation). Empty -> all zero.
ErrorStats computeStats(std::vector<double> values);

/// Yaw of a pose: heading of its x axis in the xy plane [rad].
double headingOf(const Pose3& T);
/// Wraps an angle to (-pi, pi].
double wrapAngle(double a);

/// Full evaluation. Throws InvalidInput when no pair can be associated (message says why).
TrajectoryMetrics evaluateTrajectory(const Trajectory& est, const Trajectory& gt,
                                     const TrajectoryMetricsSettings& settings = {});

/// One JSON object (keys: ate_rmse_m, ate_mean_m, ate_median_m, ate_max_m, ate_std_m, rpe_trans_m,
/// rpe_trans_mean_m, rpe_rot_deg, rpe_rot_mean_deg, heading_rmse_deg, rotation_rmse_deg,
/// success_rate, success_trans_m, success_rot_deg, matched, est_count, gt_count, aligned).
/// rpe_trans_m / rpe_rot_deg are RMSE values.
std::string toJson(const TrajectoryMetrics& m);

}  // namespace vdbloc
