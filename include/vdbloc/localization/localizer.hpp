/// @file localizer.hpp
/// @brief Map-based LiDAR localization: predict -> extract submap -> register -> gate -> publish,
/// with failure detection and re-localization by batched virtual scans.
///
/// One call of Localizer::process() per scan, in time order:
/// 1. **predict**: the last published pose moved by the odometry delta (when odometry is given),
///    else by the constant-velocity model (the last accepted motion per second, times dt).
/// 2. **submap**: the registration target around the prediction: `raycast` (the de-duplicated map
///    points a virtual scan from the prediction hits: only what the sensor can see), `radius` (all
///    map points within submap_radius_m) or `whole` (the whole map, target built once).
/// 3. **register**: the scan (sensor frame, range-filtered and voxel-downsampled) against the
///    submap with the configured method, starting at the prediction.
/// 4. **gate** (in the spirit of Autoware's ndt_scan_matcher): the match is accepted only when it
///    converged or used enough iterations (optional), its inlier ratio and RMSE are good enough, the
///    position covariance is small enough, the correction from the prediction is no jump, the
///    corrections do not oscillate, its map fit is consistent with the recent accepted fits (no
///    fit_drop: a look-alike place fits, but clearly worse) and it stayed within the time budget
///    (optional rejection).
/// 5. **publish**: the accepted match (status Ok), or the prediction (status Rejected / Lost) with
///    an inflated covariance. After `max_consecutive_rejections` rejections, **re-localize**: score
///    many candidate poses around the last good one (and the prediction) with batched virtual
///    scans: the scan's own ray directions (search_rays subsampled points) are cast from every
///    candidate in one VirtualScanner::castRays launch and the candidate is scored by the share of
///    rays whose virtual range agrees with the measured one; coarse-to-fine (grid, then around the
///    best few, halving the step down to half of search_step_m), candidate heights also following
///    the map surface (stairs), then the best few are refined by registration and, together with
///    this scan's own match, the best fitting one that passes the gate and fits about as well as
///    the recent accepted scans did is accepted (status Recovered; it stays Recovered until
///    recovery_confirm_scans more scans have tracked, a rejection meanwhile searches again). A fit
///    drop triggers that search on the same scan. Each failed attempt widens the search
///    (search_growth), up to search_max_levels, so a kidnapped robot is found again.
///
/// Frames: scans are in the LiDAR frame; published poses are T_world_lidar (world = map frame).
/// Odometry is passed as T_odom_lidar (any fixed odom frame; only deltas are used).
/// Memory: the localizer keeps only bounded state (current submap, registration target, a fixed
/// window of corrections); nothing grows with the number of scans.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "vdbloc/core/point_cloud.hpp"
#include "vdbloc/core/pose.hpp"
#include "vdbloc/registration/registration.hpp"
#include "vdbloc/sensor/sensor_model.hpp"

namespace vdbloc {

class LevelSetMap;

/// Submap (registration target) extraction strategy.
enum class SubmapMode {
  Raycast,  ///< map points hit by a virtual scan from the predicted pose (needs a level-set map)
  Radius,   ///< map points within submap_radius_m of the predicted sensor position
  Whole,    ///< the whole map (target built once)
};
/// Parses "raycast", "radius", "whole" (case-insensitive). Throws InvalidInput.
SubmapMode parseSubmapMode(std::string_view name);
const char* toString(SubmapMode m) noexcept;

/// Outcome of one scan.
enum class LocalizationStatus {
  Ok,         ///< the match passed the gate; the published pose is the match
  Rejected,   ///< the match failed the gate; the published pose is the prediction
  Recovered,  ///< re-localization found a pose that passed the gate
  Lost,       ///< re-localization failed (or no initial pose could be found); prediction published
};
const char* toString(LocalizationStatus s) noexcept;

/// Reasons a match failed the gate (bit flags, several may be set).
enum GateFlag : std::uint32_t {
  kGateNone = 0,
  kGateNotConverged = 1u << 0,    ///< require_converged and the optimiser did not converge
  kGateInlierRatio = 1u << 1,     ///< inlier_ratio < min_inlier_ratio
  kGateRmse = 1u << 2,            ///< rmse > max_rmse_m
  kGateCovariance = 1u << 3,      ///< position standard deviation > max_position_std_m
  kGateJump = 1u << 4,            ///< correction from the prediction > max_jump_m / max_jump_deg
  kGateOscillation = 1u << 5,     ///< corrections reversed direction oscillation_count times in a row
  kGateTimeBudget = 1u << 6,      ///< took longer than time_budget_ms (rejects only if reject_over_budget)
  kGateTooFewPoints = 1u << 7,    ///< scan or submap had too few points to register
  kGateDegenerate = 1u << 8,      ///< registration reported a degenerate problem (rejects only if reject_degenerate)
  kGateFitDrop = 1u << 9,         ///< map fit far below the recent accepted fits (consistency check; see fit_drop_margin)
};
/// Comma-separated names of the set flags ("inlier_ratio,jump"), "none" when zero.
std::string gateFlagsToString(std::uint32_t flags);

/// Every tunable of the pipeline. YAML keys are the field names (registration settings under the
/// key `registration`, as in loadRegistrationSettings). Unknown keys -> ConfigError.
struct LocalizerConfig {
  // --- input conditioning ------------------------------------------------------------------
  double scan_voxel_m = 0.25;         ///< voxel downsampling of the scan before registration [m]
  double scan_min_range_m = 0.5;      ///< scan points closer than this are dropped (robot body) [m]
  double scan_max_range_m = 80.0;     ///< scan points farther than this are dropped [m]
  std::size_t min_scan_points = 50;   ///< fewer points after filtering -> too_few_points

  // --- prediction --------------------------------------------------------------------------
  bool use_odometry = true;           ///< use the odometry delta when given (else constant velocity)
  bool constant_velocity = true;      ///< without odometry: extrapolate the last accepted motion

  // --- submap ------------------------------------------------------------------------------
  SubmapMode submap = SubmapMode::Raycast;  ///< raycast | radius | whole
  double submap_radius_m = 40.0;      ///< radius crop (and raycast max range cap) [m]
  double submap_voxel_m = 0.0;        ///< downsampling of the extracted submap (0 = none) [m]
  double submap_refresh_m = 1.0;      ///< re-extract the submap when the prediction moved this far ... [m]
  double submap_refresh_deg = 15.0;   ///< ... or turned this much since the last extraction [deg] (not radius:
                                      ///< a radius crop does not depend on the heading)
  int raycast_beam_stride = 1;        ///< raycast submap: use every n-th beam of the sensor model
  /// raycast submap: use every n-th column. 3 (VLP-16: 600 of 1800 columns, 0.6 deg, still 3x finer
  /// than its 2 deg beam spacing): a third fewer rays per refresh than 2, with the same accuracy on
  /// the Spot scenarios (docs/benchmarks.md ## localization, "Step time on 2 CPU cores").
  int raycast_column_stride = 3;
  /// raycast submap: RaycastSettings::max_brushes (1..255). Lower ends grazing rays sooner (the
  /// one-scan GPU cast's latency) and drops a few grazing hits from the target.
  int raycast_max_brushes = 8;
  double map_voxel_m = 0.1;           ///< radius / whole submaps: the map points are downsampled once to this (0 = none) [m]

  // --- registration ------------------------------------------------------------------------
  RegistrationSettings registration = defaultRegistration();  ///< method and its settings

  // --- gate --------------------------------------------------------------------------------
  bool require_converged = false;     ///< reject matches that hit max_iterations
  /// With a level set, the match is judged by its fit to the map surface, independent of how
  /// sparse the submap is: scan points within fit_inlier_distance_m of the surface are inliers.
  /// Without one, the registration's own inlier ratio and RMSE are used.
  double fit_inlier_distance_m = 0.2;
  double min_inlier_ratio = 0.6;      ///< reject below this inlier ratio
  double max_rmse_m = 0.1;            ///< reject above this inlier RMSE (map fit; 0.3 m is sensible for registration RMSE) [m]
  double max_position_std_m = 0.3;    ///< reject when sqrt(largest position covariance eigenvalue) exceeds this [m]
  double max_jump_m = 1.0;            ///< reject a correction (match vs prediction) larger than this [m] ...
  double max_jump_deg = 10.0;         ///< ... or turning more than this [deg]
  int oscillation_count = 3;          ///< consecutive direction reversals of the correction that flag oscillation
  double oscillation_min_m = 0.05;    ///< corrections shorter than this never count as reversals [m]
  double time_budget_ms = 100.0;      ///< flag matches slower than this (whole step) [ms]
  bool reject_over_budget = false;    ///< also reject them
  bool reject_degenerate = false;     ///< reject matches the registration flags as degenerate
  double rejected_std_growth_m = 0.1; ///< published position std grows by this per rejected scan [m]
  /// Consistency check: a match whose map-fit inlier ratio lies more than max(fit_drop_margin,
  /// 4 x robust sigma) below the median of the last fit_history accepted fits is flagged
  /// (fit_drop) and rejected, and re-localization runs on the same scan with the match itself as
  /// one hypothesis (a jump to a look-alike place, e.g. after a kidnapping). 0 = off.
  double fit_drop_margin = 0.1;
  int fit_history = 30;               ///< accepted map fits kept for that median (and for recovery_fit_margin)
  int fit_history_min = 5;            ///< the relative checks apply once this many fits are kept

  // --- recovery (re-localization) ----------------------------------------------------------
  int max_consecutive_rejections = 2; ///< re-localize after this many rejected scans in a row
  double search_radius_m = 2.0;       ///< candidates within this horizontal radius of the last good pose [m]
  double search_step_m = 0.5;         ///< candidate grid step [m]
  double search_yaw_range_deg = 30.0; ///< candidate yaw within +/- this of the last good yaw [deg]
  double search_yaw_step_deg = 10.0;  ///< candidate yaw step [deg]
  double search_range_tolerance_m = 0.3;  ///< a ray agrees when |observed - virtual range| < this [m]
  int search_refine_top_k = 5;        ///< best candidates refined by registration
  int search_rays = 600;              ///< scan rays (subsampled scan points) cast per candidate
  int search_keep = 5;                ///< coarse candidates kept for the fine stage of the search
  double search_growth = 2.0;         ///< after each failed re-localization the search radius, step and yaw range grow by this
  int search_max_levels = 3;          ///< ... at most this many times (then the largest search repeats)
  double search_max_radius_m = 8.0;   ///< the growing search radius stops here [m]
  double search_max_step_m = 2.0;     ///< the growing coarse step stops here (a coarser grid scores too loosely to rank) [m]
  int search_keep_growth = 3;         ///< each search level keeps this many more coarse candidates for the fine stages
  double min_search_score = 0.3;      ///< a candidate whose ray agreement is below this is never refined
  double recovery_min_inlier_ratio = 0.8;  ///< a re-localized pose must fit the map at least this well (stricter than tracking)
  /// ... and no worse than this below the median of the recent accepted fits (an alias that fits
  /// 80 % when tracking fitted 99 % is refused; 0 = off). Dropped after recovery_relax_attempts
  /// failed re-localizations in a row (the place may have changed since those fits).
  double recovery_fit_margin = 0.1;
  int recovery_relax_attempts = 8;    ///< failed re-localizations in a row after which only recovery_min_inlier_ratio applies
  /// After a re-localization this many further scans must track (pass the gate, fit included)
  /// before status returns to ok; meanwhile status stays `recovered` (a flagged pose) and a
  /// rejection re-opens the search at once, at the level that found it, instead of from the start.
  int recovery_confirm_scans = 2;
  /// Candidate heights and pitch follow the map: at each grid position a ray is cast down and the
  /// candidate is also placed at the last good pose's clearance above the surface it hits (stairs,
  /// ramps: a shifted pose has another height), and where the surface's slope along the
  /// candidate's heading (plus the last good pose's pitch over its own surface) differs from the
  /// candidate's pitch by > 5 deg, also tilted like the surface (off a staircase onto a landing).
  bool search_terrain_z = true;
  double search_terrain_probe_m = 1.5;  ///< the down ray starts this far above the centre's height [m]

  // --- initialization ----------------------------------------------------------------------
  bool global_search = false;         ///< without an initial pose: search the whole map
  double global_search_step_m = 2.0;  ///< global grid step [m]
  double global_search_yaw_step_deg = 30.0;  ///< global yaw step [deg]
  double global_search_z_m = 0.0;     ///< sensor height for global candidates (world z) [m]

  // --- misc --------------------------------------------------------------------------------
  Backend backend = Backend::Cpu;     ///< backend of the virtual scanner (batched candidate scoring, raycast submap); cuda: scan preprocessing too

  /// Registration defaults tuned for localization in a prior map (GICP, 1 m correspondences).
  static RegistrationSettings defaultRegistration();
};

/// Reads a LocalizerConfig from YAML (keys = field names; enums as strings). Unknown keys or
/// wrong types -> ConfigError naming the file and the key. Missing file -> IoError.
LocalizerConfig loadLocalizerConfig(const std::string& yaml_path, const LocalizerConfig& defaults = {});
/// The config as YAML (every field), loadable by loadLocalizerConfig.
std::string toYaml(const LocalizerConfig& config);

/// What the localizer publishes for one scan.
struct LocalizationResult {
  double stamp = 0.0;                          ///< scan stamp [s]
  Pose3 T_world_lidar = Pose3::Identity();     ///< published pose
  Pose3 T_world_lidar_predicted = Pose3::Identity();  ///< the prediction the match started from
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Identity();  ///< twist (t, r), lidar frame
  LocalizationStatus status = LocalizationStatus::Lost;
  std::uint32_t gate_flags = kGateNone;        ///< why the (last) match failed the gate
  bool relocalized = false;                    ///< re-localization ran on this scan
  int candidates_scored = 0;                   ///< candidate poses scored by virtual scans
  double fitness = 0.0;                        ///< registration fitness
  double rmse_m = 0.0;                         ///< registration inlier RMSE [m]
  double inlier_ratio = 0.0;                   ///< registration inlier ratio
  double map_inlier_ratio = -1.0;              ///< share of scan points within fit_inlier_distance_m of the map surface (-1: no level set)
  double map_rmse_m = -1.0;                    ///< RMS surface distance of those points [m] (-1: no level set)
  double fit_reference = -1.0;                 ///< median map fit of the recent accepted scans (-1: too few yet)
  std::size_t inliers = 0;                     ///< registration inliers
  int iterations = 0;                          ///< registration iterations
  std::size_t scan_points = 0;                 ///< scan points after filtering
  std::size_t submap_points = 0;               ///< target points
  /// Milliseconds per stage: predict, preprocess, submap, register, gate, recover, total; and parts of
  /// them: submap_extract / submap_target (raycast or crop / registration target build, on scans
  /// that refreshed the submap), register_source / register_optimize / register_report (source
  /// covariances, iterations, covariance and degeneracy report).
  std::map<std::string, double> milliseconds;
};

/// Prior map used by the localizer: the point cloud (radius/whole submaps, map points of raycast
/// hits) and, optionally, its level set (raycast submaps, re-localization, direct registration).
struct LocalizationMap {
  PointCloud points;                          ///< map points, world frame
  std::shared_ptr<const LevelSetMap> level_set;  ///< optional (nullptr: no raycast, no virtual-scan recovery)

  /// Loads a map: a point cloud file (any readable format) or a .nvdb level-set map (which holds
  /// its points). With `build_level_set` a level set is built from a point cloud at `voxel_m`
  /// (from the points thinned to one per voxel; `points` keeps them all).
  static LocalizationMap load(const std::string& path, bool build_level_set = true, double voxel_m = 0.1);
  /// Builds from points (level set at voxel_m when build_level_set). source: the file the points
  /// came from (empty: none), named by the errors about them and recorded in the level set.
  static LocalizationMap fromPoints(PointCloud points, bool build_level_set = true, double voxel_m = 0.1,
                                    const std::string& source = {});
};

/// The localization pipeline (see file comment). Not thread-safe; one instance per sensor stream.
class Localizer {
public:
  /// @param sensor the scanning sensor's model (ray pattern for raycast submaps and recovery)
  /// Throws InvalidInput if the map is empty, or if raycast/recovery needs a level set the map lacks
  /// (submap raycast without a level set is an error; recovery then falls back to registration-only search).
  Localizer(std::shared_ptr<const LocalizationMap> map, const SensorModel& sensor, const LocalizerConfig& config = {});
  ~Localizer();
  Localizer(Localizer&&) noexcept;
  Localizer& operator=(Localizer&&) noexcept;

  const LocalizerConfig& config() const noexcept;

  /// Sets the pose of the next scan (T_world_lidar); resets velocity and failure state.
  void setInitialPose(const Pose3& T_world_lidar);
  /// True once an initial pose is set or found.
  bool initialized() const noexcept;

  /// Searches the whole map (grid of global_search_step_m x yaw steps at global_search_z_m) for the
  /// pose of `scan`, scores candidates with batched virtual scans and refines the best. On success
  /// sets the initial pose and returns it; returns std::nullopt when no candidate passes the gate.
  std::optional<Pose3> globalInitialize(const PointCloud& scan_lidar);

  /// Processes one scan (LiDAR frame). `T_odom_lidar` is the odometry pose at the scan (optional).
  /// Throws InvalidInput when not initialized (no initial pose and no global search success).
  /// Empty or too sparse scans are not errors: the prediction is published with too_few_points.
  LocalizationResult process(const PointCloud& scan_lidar, const std::optional<Pose3>& T_odom_lidar = std::nullopt);

  /// Scores candidate poses (T_world_lidar) against a scan with batched virtual scans: the share
  /// of the scan's rays (search_rays subsampled points) whose virtual range agrees within
  /// `tolerance_m` (<= 0: search_range_tolerance_m). One castRays launch for all candidates.
  /// Needs a level set. Exposed for tests and benchmarks.
  std::vector<double> scoreCandidates(const PointCloud& scan_lidar, const std::vector<Pose3>& candidates,
                                      double tolerance_m = 0.0) const;

private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace vdbloc
