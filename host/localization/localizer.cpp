// The localization pipeline: predict -> submap -> register -> gate -> publish (+ recovery).
#include "vdbloc/localization/localizer.hpp"

#include <Eigen/Eigenvalues>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>

#include <tbb/parallel_invoke.h>

#include "localization/search.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/filters.hpp"
#include "vdbloc/core/preprocess.hpp"
#include "vdbloc/map/level_set_map.hpp"
#include "vdbloc/raycast/virtual_scanner.hpp"
#include "vdbloc/registration/level_set_field.hpp"

namespace vdbloc {

namespace {

using Clock = std::chrono::steady_clock;
double msSince(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }
constexpr double kDeg = M_PI / 180.0;

/// The motion `d` scaled by s (translation linear, rotation angle scaled about the same axis).
Pose3 scaleMotion(const Pose3& d, double s) {
  Eigen::AngleAxisd aa(d.rotation());
  Pose3 out = Pose3::Identity();
  out.linear() = Eigen::AngleAxisd(aa.angle() * s, aa.axis()).toRotationMatrix();
  out.translation() = d.translation() * s;
  return out;
}

/// The sensor model with every n-th beam and column (same field of view).
SensorModel strided(const SensorModel& s, int beam_stride, int column_stride) {
  SensorModel r = s;
  if (s.kind == SensorKind::DepthCamera) return r;
  r.elevations_rad.clear();
  for (std::size_t b = 0; b < s.elevations_rad.size(); b += std::size_t(beam_stride)) r.elevations_rad.push_back(s.elevations_rad[b]);
  r.columns = std::max(1, s.columns / column_stride);
  return r;
}

}  // namespace

// -----------------------------------------------------------------------------------------------
struct Localizer::Impl {
  std::shared_ptr<const LocalizationMap> map;
  SensorModel sensor;
  LocalizerConfig cfg;
  Registration reg;
  std::unique_ptr<VirtualScanner> scanner;  // strided sensor; castRays for the search
  PointCloud map_ds;                        // map points downsampled (radius / whole submaps)
  std::unique_ptr<ScanPreprocessor> cuda_pre;  // backend cuda: step 2 on the device (else the CPU calls below)

  // --- bounded state
  bool initialized = false;
  bool check_jump_next = false;
  Pose3 T_last = Pose3::Identity();         // last published pose
  Pose3 T_last_good = Pose3::Identity();    // last accepted pose
  Eigen::Matrix<double, 6, 6> cov_last_good = Eigen::Matrix<double, 6, 6>::Identity() * 1e-4;
  bool has_stamp = false;
  double last_stamp = 0.0;
  std::optional<Pose3> last_odom;
  bool prev_accepted = false;
  Pose3 vel_delta = Pose3::Identity();      // motion between the last two accepted scans
  double vel_dt = 0.0;
  bool has_velocity = false;
  bool has_submap = false;
  Pose3 T_submap = Pose3::Identity();
  std::size_t submap_points = 0;
  int consecutive_rejections = 0;
  int search_level = 0;
  Eigen::Vector3d last_correction = Eigen::Vector3d::Zero();
  int reversal_run = 0;
  std::vector<double> fit_hist;             // ring of the last fit_history accepted map fits (bounded)
  std::size_t fit_pos = 0;
  int probation_left = 0;                   // scans still to confirm the last re-localization
  int failed_attempts = 0;                  // failed re-localizations in a row

  Impl(std::shared_ptr<const LocalizationMap> m, const SensorModel& s, const LocalizerConfig& c)
      : map(std::move(m)), sensor(s), cfg(c), reg(c.registration) {
    if (!map || map->points.empty()) throw InvalidInput("Localizer: the map is empty");
    sensor.validate();
    if (cfg.submap == SubmapMode::Raycast && !map->level_set)
      throw InvalidInput("Localizer: submap 'raycast' needs a level-set map (load a .nvdb or build one)");
    if (cfg.registration.method == RegistrationMethod::Direct && !map->level_set)
      throw InvalidInput("Localizer: method 'direct' needs a level-set map");
    if (map->level_set) {
      scanner = std::make_unique<VirtualScanner>(*map->level_set, strided(sensor, cfg.raycast_beam_stride, cfg.raycast_column_stride),
                                                 cfg.backend);
    }
    if (cfg.backend == Backend::Cuda || (cfg.backend == Backend::Auto && resolveBackend(Backend::Auto) == Backend::Cuda))
      cuda_pre = std::make_unique<ScanPreprocessor>(Backend::Cuda);  // BackendUnavailable for an explicit cuda without a device
    map_ds = cfg.map_voxel_m > 0 ? voxelDownsample(map->points, cfg.map_voxel_m) : map->points;
    if (cfg.registration.method == RegistrationMethod::Direct) {
      reg.setTarget(std::make_shared<LevelSetDistanceField>(*map->level_set));
      has_submap = true;
    } else if (cfg.submap == SubmapMode::Whole) {
      PointCloud t = cfg.submap_voxel_m > 0 ? voxelDownsample(map_ds, cfg.submap_voxel_m) : map_ds;
      submap_points = t.size();
      reg.setTarget(t);
      has_submap = true;
    }
  }

  // ---------------------------------------------------------------------------------------------
  Pose3 predict(double stamp, const std::optional<Pose3>& odom) const {
    if (odom && cfg.use_odometry && last_odom) return T_last * (last_odom->inverse() * *odom);
    if (cfg.constant_velocity && has_velocity && has_stamp && vel_dt > 0) {
      const double dt = stamp - last_stamp;
      if (dt > 0 && dt < 10.0 * vel_dt) return T_last * scaleMotion(vel_delta, dt / vel_dt);
    }
    return T_last;
  }

  /// The submap around T (raycast or radius crop, optionally downsampled); const: it may run
  /// alongside the scan's preprocessing.
  PointCloud extractSubmap(const Pose3& T) const {
    PointCloud target;
    if (cfg.submap == SubmapMode::Raycast) {
      RaycastSettings rs;
      rs.want_normals = false;
      rs.max_brushes = cfg.raycast_max_brushes;
      scanner->setSettings(rs);
      target = scanner->extractSubmap(T).cloud;
    } else {
      target = radiusCrop(map_ds, T.translation().cast<float>(), cfg.submap_radius_m);
    }
    if (cfg.submap_voxel_m > 0 && !target.empty()) target = voxelDownsample(target, cfg.submap_voxel_m);
    return target;
  }

  /// Makes `target` (extracted at T) the submap and the registration target; returns its size.
  std::size_t commitSubmap(const Pose3& T, const PointCloud& target, std::map<std::string, double>* ms = nullptr) {
    submap_points = target.size();
    T_submap = T;
    has_submap = false;
    if (target.size() < std::max<std::size_t>(cfg.registration.num_neighbors + 1, 20)) return target.size();
    const auto t_target = Clock::now();
    reg.setTarget(target);
    if (ms) (*ms)["submap_target"] = msSince(t_target);
    has_submap = true;
    return target.size();
  }

  /// Extracts the submap around T and makes it the registration target; returns its size.
  std::size_t setSubmapAt(const Pose3& T) { return commitSubmap(T, extractSubmap(T)); }

  bool needsRefresh(const Pose3& T) const {
    if (cfg.submap == SubmapMode::Whole || cfg.registration.method == RegistrationMethod::Direct) return false;
    if (!has_submap) return true;
    const Pose3 d = T_submap.inverse() * T;
    // a radius crop depends only on the position: turning in place does not change it
    if (cfg.submap == SubmapMode::Radius) return d.translation().norm() > cfg.submap_refresh_m;
    return d.translation().norm() > cfg.submap_refresh_m || rotationAngle(d) > cfg.submap_refresh_deg * kDeg;
  }

  struct Fit {
    double ratio = -1.0, rmse_m = -1.0;
  };
  /// Fit of the scan at T to the map surface (level-set distance): inlier share and RMS distance.
  Fit mapFit(const PointCloud& src, const Pose3& T) const {
    Fit f;
    if (!map->level_set || src.empty()) return f;
    std::vector<Eigen::Vector4f> p(src.size());
    const Eigen::Matrix3f R = T.rotation().cast<float>();
    const Eigen::Vector3f t = T.translation().cast<float>();
    for (std::size_t i = 0; i < src.size(); ++i) {
      const Eigen::Vector3f q = R * src.points[i].head<3>() + t;
      p[i] = Eigen::Vector4f(q.x(), q.y(), q.z(), 1.f);
    }
    std::vector<float> d(src.size());
    map->level_set->sampleDistances(p.data(), p.size(), d.data(), nullptr);
    std::size_t in = 0;
    double sq = 0;
    for (float v : d)
      if (std::abs(v) <= cfg.fit_inlier_distance_m) ++in, sq += double(v) * v;
    f.ratio = double(in) / double(src.size());
    f.rmse_m = in ? std::sqrt(sq / double(in)) : cfg.fit_inlier_distance_m;
    return f;
  }

  // --- consistency: the distribution of recent accepted fits ------------------------------------
  void pushFit(double ratio) {
    if (ratio < 0) return;
    const std::size_t cap = std::size_t(std::max(1, cfg.fit_history));
    if (fit_hist.size() < cap) {
      fit_hist.push_back(ratio);
    } else {
      fit_hist[fit_pos] = ratio;
      fit_pos = (fit_pos + 1) % cap;
    }
  }
  struct FitRef {
    double median = -1.0, sigma = 0.0;  // sigma: 1.4826 x median absolute deviation
    bool valid() const { return median >= 0; }
  };
  FitRef fitReference() const {
    FitRef r;
    if (fit_hist.size() < std::size_t(std::max(1, cfg.fit_history_min))) return r;
    auto median = [](std::vector<double> v) {
      const std::size_t h = v.size() / 2;
      std::nth_element(v.begin(), v.begin() + std::ptrdiff_t(h), v.end());
      double m = v[h];
      if (v.size() % 2 == 0) m = 0.5 * (m + *std::max_element(v.begin(), v.begin() + std::ptrdiff_t(h)));
      return m;
    };
    r.median = median(fit_hist);
    std::vector<double> dev(fit_hist.size());
    for (std::size_t i = 0; i < dev.size(); ++i) dev[i] = std::abs(fit_hist[i] - r.median);
    r.sigma = 1.4826 * median(dev);
    return r;
  }
  /// True when a map fit lies far below the recent accepted ones.
  bool fitDropped(double ratio, const FitRef& ref) const {
    if (!(cfg.fit_drop_margin > 0) || !ref.valid() || ratio < 0) return false;
    return ratio < ref.median - std::max(cfg.fit_drop_margin, 4.0 * ref.sigma);
  }
  /// The map fit a re-localized pose needs (absolute floor, and relative to the recent fits).
  double requiredRecoveryFit() const {
    double req = cfg.recovery_min_inlier_ratio;
    const auto ref = fitReference();
    if (cfg.recovery_fit_margin > 0 && ref.valid() && failed_attempts < cfg.recovery_relax_attempts)
      req = std::max(req, ref.median - cfg.recovery_fit_margin);
    return req;
  }

  /// Gate flags of a registration result started at T_pred (fit: its map fit, when available).
  std::uint32_t gate(const RegistrationResult& r, const Fit& fit, const Pose3& T_pred, bool check_jump) const {
    std::uint32_t f = kGateNone;
    if (cfg.require_converged && !r.converged) f |= kGateNotConverged;
    const double ratio = fit.ratio >= 0 ? fit.ratio : r.inlier_ratio;
    const double rmse = fit.ratio >= 0 ? fit.rmse_m : r.rmse;
    if (ratio < cfg.min_inlier_ratio) f |= kGateInlierRatio;
    if (!(rmse <= cfg.max_rmse_m)) f |= kGateRmse;
    const Eigen::Matrix3d P = r.covariance.topLeftCorner<3, 3>();
    if (P.allFinite() && P.norm() > 0) {
      const double lmax = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(P, Eigen::EigenvaluesOnly).eigenvalues().maxCoeff();
      if (!(std::sqrt(std::max(0.0, lmax)) <= cfg.max_position_std_m)) f |= kGateCovariance;
    } else if (!P.allFinite()) {
      f |= kGateCovariance;
    }
    if (!r.T_target_source.matrix().allFinite()) f |= kGateRmse;
    if (check_jump) {
      const Pose3 c = T_pred.inverse() * r.T_target_source;
      if (c.translation().norm() > cfg.max_jump_m || rotationAngle(c) > cfg.max_jump_deg * kDeg) f |= kGateJump;
    }
    if (r.degeneracy.degenerate) f |= kGateDegenerate;
    return f;
  }

  std::uint32_t rejectMask() const {
    std::uint32_t m = ~std::uint32_t(0);
    if (!cfg.reject_over_budget) m &= ~std::uint32_t(kGateTimeBudget);
    if (!cfg.reject_degenerate) m &= ~std::uint32_t(kGateDegenerate);
    return m;
  }

  Eigen::Matrix<double, 6, 6> inflated(int rejections) const {
    Eigen::Matrix<double, 6, 6> c = cov_last_good;
    const double g = cfg.rejected_std_growth_m * rejections;
    c.topLeftCorner<3, 3>() += Eigen::Matrix3d::Identity() * g * g;
    const double gr = 1.0 * kDeg * rejections;
    c.bottomRightCorner<3, 3>() += Eigen::Matrix3d::Identity() * gr * gr;
    return c;
  }

  // --- candidate scoring ------------------------------------------------------------------------
  std::vector<double> score(const search::ScanRays& rays, const std::vector<Pose3>& cands, double tol) const {
    quietScanner();
    return search::scoreCandidates(*scanner, rays, cands, tol, float(cfg.scan_min_range_m), float(cfg.scan_max_range_m));
  }

  std::optional<double> groundClearance(const Pose3& T) const {
    if (!scanner) return std::nullopt;
    quietScanner();
    return search::groundClearance(*scanner, T);
  }
  std::vector<Pose3> terrainCandidates(const std::vector<Pose3>& cands, double clearance) const {
    if (!scanner) return {};
    quietScanner();
    return search::terrainCandidates(*scanner, cands, clearance, cfg.search_terrain_probe_m);
  }

  void quietScanner() const {
    RaycastSettings rs;
    rs.want_points = false;
    rs.want_normals = false;
    rs.want_map_points = false;
    scanner->setSettings(rs);
  }

  /// a fits the map better than b: higher inlier share, or as high (within 0.5 %) and tighter.
  static bool fitsBetter(const Fit& a, const Fit& b) {
    if (a.ratio > b.ratio + 0.005) return true;
    if (a.ratio < b.ratio - 0.005) return false;
    return a.rmse_m < b.rmse_m;
  }

  /// Registers the scan from each of the best candidates and weighs those matches together with
  /// `extra` (matches already made, e.g. this scan's tracking match); returns the best fitting one
  /// that passes the gate (jump excepted) and fits the map at least `required`.
  std::optional<RegistrationResult> refine(const PointCloud& src, const std::vector<search::Scored>& best,
                                           const std::vector<RegistrationResult>& extra, double required, Fit* fit_out) {
    std::optional<RegistrationResult> found;
    Fit found_fit;
    auto consider = [&](const RegistrationResult& r, const Pose3& T0, int k, double score) {
      const auto fit = mapFit(src, r.T_target_source);
      const auto f = gate(r, fit, T0, false) & rejectMask();
      spdlog::debug("recovery candidate {} score {:.3f} -> map inliers {:.3f} rmse {:.3f} flags {} (need {:.3f})", k, score, fit.ratio,
                    fit.rmse_m, gateFlagsToString(f), required);
      if (f) return;
      if (fit.ratio >= 0 && fit.ratio < required) return;
      if (!found || fitsBetter(fit, found_fit)) found = r, found_fit = fit;
    };
    for (const auto& e : extra) consider(e, e.T_target_source, -1, 0.0);
    for (std::size_t k = 0; k < best.size() && int(k) < cfg.search_refine_top_k; ++k) {
      if (best[k].score < cfg.min_search_score) break;
      if (cfg.submap != SubmapMode::Whole && cfg.registration.method != RegistrationMethod::Direct) setSubmapAt(best[k].T);
      if (!has_submap) continue;
      consider(reg.align(src, best[k].T), best[k].T, int(k), best[k].score);
    }
    // The next scan registers against the submap of the pose found, not of the last candidate tried.
    if (found && cfg.submap != SubmapMode::Whole && cfg.registration.method != RegistrationMethod::Direct)
      setSubmapAt(found->T_target_source);
    if (found && fit_out) *fit_out = found_fit;
    return found;
  }

  /// Coarse-to-fine search around `centers` at `level`, then refinement (with `extra` matches).
  std::optional<RegistrationResult> relocalize(const PointCloud& filtered, const PointCloud& src, const std::vector<Pose3>& centers,
                                               int level, const std::vector<RegistrationResult>& extra, int* scored,
                                               Fit* fit_out) {
    const double g = std::pow(cfg.search_growth, level);
    search::GridSpec coarse;
    coarse.radius_m = std::min(cfg.search_radius_m * g, cfg.search_max_radius_m);
    coarse.step_m = std::min(cfg.search_step_m * g, cfg.search_max_step_m);
    coarse.yaw_range_rad = std::min(M_PI, cfg.search_yaw_range_deg * g * kDeg);
    coarse.yaw_step_rad = cfg.search_yaw_step_deg * kDeg;
    const std::size_t keep = std::size_t(cfg.search_keep + cfg.search_keep_growth * level);
    auto cands = search::gridCandidates(centers, coarse);
    if (cfg.search_terrain_z && scanner) {
      if (const auto h = groundClearance(T_last_good)) {
        const auto more = terrainCandidates(cands, *h);
        // Tilted like the surface (the sensor's pitch over the surface taken from the last good pose).
        std::vector<Pose3> tilted;
        // Probing from just above the last good pose (free space there; from higher up, a stairwell's
        // upper floor can be in the way).
        const auto p0 = search::surfacePitch(*scanner, T_last_good, 0.3);
        if (p0) tilted = search::slopeCandidates(*scanner, cands, *h, cfg.search_terrain_probe_m, poseToXYZRPY(T_last_good)[4] - *p0);
        spdlog::debug("search level {}: {} grid candidates, clearance {:.2f} m, {} at the surface height, {} tilted like it "
                      "(last good pitch {:.1f} deg, surface {:.1f} deg)", level, cands.size(), *h, more.size(), tilted.size(),
                      poseToXYZRPY(T_last_good)[4] / kDeg, p0 ? *p0 / kDeg : std::nan(""));
        cands.insert(cands.end(), more.begin(), more.end());
        cands.insert(cands.end(), tilted.begin(), tilted.end());
      }
    }
    return searchAndRefine(filtered, src, cands, coarse, extra, requiredRecoveryFit(), scored, fit_out, keep);
  }

  /// Scores `cands` (coarse grid `coarse`), then finer grids around the best kept, halving the step
  /// until it reaches half of search_step_m (a wide, coarse search still ends at the fine step the
  /// registration converges from), then refines the best.
  std::optional<RegistrationResult> searchAndRefine(const PointCloud& filtered, const PointCloud& src, const std::vector<Pose3>& cands,
                                                    const search::GridSpec& coarse, const std::vector<RegistrationResult>& extra,
                                                    double required, int* scored, Fit* fit_out = nullptr, std::size_t keep = 0) {
    if (keep == 0) keep = std::size_t(cfg.search_keep);
    const auto rays = search::sampleRays(filtered, std::size_t(cfg.search_rays));
    if (rays.size() < 10 || !scanner) return refine(src, {}, extra, required, fit_out);
    // Stage 1: the coarse grid, with a tolerance that forgives half a grid step.
    const double tol1 = std::max(cfg.search_range_tolerance_m, 0.5 * coarse.step_m);
    const auto s1 = score(rays, cands, tol1);
    *scored += int(cands.size());
    auto kept = search::topK(cands, s1, keep, 0.5 * coarse.step_m);
    // Finer stages around each kept candidate.
    const double min_step = 0.5 * cfg.search_step_m, min_yaw_step = 0.5 * cfg.search_yaw_step_deg * kDeg;
    double step = coarse.step_m, yaw_step = coarse.yaw_step_rad;
    bool last = false;
    while (!last) {
      search::GridSpec fine;
      fine.radius_m = step;
      fine.step_m = std::max(0.5 * step, min_step);
      fine.yaw_range_rad = yaw_step;
      fine.yaw_step_rad = std::max(0.5 * yaw_step, min_yaw_step);
      last = fine.step_m <= min_step + 1e-9;
      std::vector<Pose3> c2;
      for (const auto& b : kept) c2.push_back(b.T);
      const auto cands2 = search::gridCandidates(c2, fine);
      const double tol2 = std::max(cfg.search_range_tolerance_m, 0.5 * fine.step_m);
      const auto s2 = score(rays, cands2, tol2);
      *scored += int(cands2.size());
      kept = search::topK(cands2, s2, last ? std::size_t(cfg.search_refine_top_k) : keep, 0.5 * fine.step_m);
      step = fine.step_m;
      yaw_step = fine.yaw_step_rad;
    }
    return refine(src, kept, extra, required, fit_out);
  }

  void accept(const Pose3& T, const Eigen::Matrix<double, 6, 6>& cov, double stamp) {
    if (prev_accepted && has_stamp && stamp > last_stamp) {
      vel_delta = T_last.inverse() * T;
      vel_dt = stamp - last_stamp;
      has_velocity = true;
    }
    T_last = T;
    T_last_good = T;
    Eigen::Matrix<double, 6, 6> c = cov;
    if (!c.allFinite() || c.norm() == 0) c = Eigen::Matrix<double, 6, 6>::Identity() * 1e-4;
    cov_last_good = c;
    consecutive_rejections = 0;
    prev_accepted = true;
  }
};

// -----------------------------------------------------------------------------------------------
Localizer::Localizer(std::shared_ptr<const LocalizationMap> map, const SensorModel& sensor, const LocalizerConfig& config)
    : impl_(std::make_unique<Impl>(std::move(map), sensor, config)) {}
Localizer::~Localizer() = default;
Localizer::Localizer(Localizer&&) noexcept = default;
Localizer& Localizer::operator=(Localizer&&) noexcept = default;

const LocalizerConfig& Localizer::config() const noexcept { return impl_->cfg; }
bool Localizer::initialized() const noexcept { return impl_->initialized; }

void Localizer::setInitialPose(const Pose3& T) {
  if (!T.matrix().allFinite()) throw InvalidInput("Localizer::setInitialPose: non-finite pose");
  auto& s = *impl_;
  s.initialized = true;
  s.T_last = s.T_last_good = T;
  s.check_jump_next = false;  // the first match may correct an uncertain initial pose freely
  s.has_stamp = false;
  s.last_odom.reset();
  s.prev_accepted = false;
  s.has_velocity = false;
  s.consecutive_rejections = 0;
  s.search_level = 0;
  s.reversal_run = 0;
  s.last_correction.setZero();
  s.fit_hist.clear();
  s.fit_pos = 0;
  s.probation_left = 0;
  s.failed_attempts = 0;
  if (s.cfg.submap != SubmapMode::Whole && s.cfg.registration.method != RegistrationMethod::Direct) s.has_submap = false;
}

std::vector<double> Localizer::scoreCandidates(const PointCloud& scan, const std::vector<Pose3>& cands, double tol) const {
  if (!impl_->scanner) throw InvalidInput("Localizer::scoreCandidates: the map has no level set");
  const auto filtered = rangeFilter(scan, impl_->cfg.scan_min_range_m, impl_->cfg.scan_max_range_m);
  const auto rays = search::sampleRays(filtered, std::size_t(impl_->cfg.search_rays));
  return impl_->score(rays, cands, tol > 0 ? tol : impl_->cfg.search_range_tolerance_m);
}

std::optional<Pose3> Localizer::globalInitialize(const PointCloud& scan) {
  auto& s = *impl_;
  if (!s.scanner) throw InvalidInput("Localizer::globalInitialize: needs a level-set map");
  const auto filtered = rangeFilter(scan, s.cfg.scan_min_range_m, s.cfg.scan_max_range_m);
  if (filtered.size() < s.cfg.min_scan_points) return std::nullopt;
  const auto src = s.cfg.scan_voxel_m > 0 ? voxelDownsample(filtered, s.cfg.scan_voxel_m) : filtered;
  Eigen::Vector3f lo, hi;
  s.map->points.bounds(lo, hi);
  search::GridSpec spec;
  spec.step_m = s.cfg.global_search_step_m;
  spec.yaw_range_rad = M_PI;
  spec.yaw_step_rad = s.cfg.global_search_yaw_step_deg * kDeg;
  const auto cands = search::boxCandidates(lo.cast<double>(), hi.cast<double>(), s.cfg.global_search_z_m, spec);
  int scored = 0;
  // Only candidates in free space near the map are worth scoring: the scorer handles the rest.
  auto r = s.searchAndRefine(filtered, src, cands, spec, {}, s.cfg.recovery_min_inlier_ratio, &scored);
  spdlog::info("global search: {} candidates scored, {}", scored, r ? "found" : "not found");
  if (!r) return std::nullopt;
  setInitialPose(r->T_target_source);
  return r->T_target_source;
}

LocalizationResult Localizer::process(const PointCloud& scan, const std::optional<Pose3>& odom) {
  auto& s = *impl_;
  if (!s.initialized) throw InvalidInput("Localizer::process: no initial pose (setInitialPose or globalInitialize first)");
  const auto t0 = Clock::now();
  LocalizationResult out;
  out.stamp = scan.stamp;
  auto& ms = out.milliseconds;
  for (const char* k : {"predict", "preprocess", "submap", "register", "gate", "recover"}) ms[k] = 0.0;

  // 1. predict
  auto t = Clock::now();
  const Pose3 T_pred = s.predict(scan.stamp, odom);
  out.T_world_lidar_predicted = T_pred;
  ms["predict"] = msSince(t);

  // 2. preprocess: range filter (drops NaN too), voxel downsampling (backend cuda: both on the
  //    device, same result; `filtered` is then made only if a recovery needs it). When the
  //    prediction left the last submap's neighbourhood, the new one is extracted (3.) alongside:
  //    it needs only the prediction (on the CPU: the preprocessing's serial parts overlap the cast
  //    instead of running in turn with it). It is committed below only when the scan has enough
  //    points, as when run in turn.
  const bool refresh = s.needsRefresh(T_pred);
  PointCloud filtered, src, submap;
  double extract_ms = 0.0;
  auto preprocess = [&] {
    const auto tp = Clock::now();
    if (s.cuda_pre) {
      src = s.cuda_pre->process(scan, {s.cfg.scan_min_range_m, s.cfg.scan_max_range_m, s.cfg.scan_voxel_m});
    } else {
      filtered = scan.empty() ? PointCloud{} : rangeFilter(scan, s.cfg.scan_min_range_m, s.cfg.scan_max_range_m);
      src = (s.cfg.scan_voxel_m > 0 && !filtered.empty()) ? voxelDownsample(filtered, s.cfg.scan_voxel_m) : filtered;
    }
    ms["preprocess"] = msSince(tp);
  };
  auto extract = [&] {
    const auto te = Clock::now();
    submap = s.extractSubmap(T_pred);
    extract_ms = msSince(te);
  };
  // (a device preprocessing and a device cast would only contend for the GPU: in turn then)
  if (refresh && !s.cuda_pre) tbb::parallel_invoke(preprocess, extract);
  else {
    preprocess();
    if (refresh && src.size() >= s.cfg.min_scan_points) extract();
  }
  out.scan_points = src.size();

  std::uint32_t flags = kGateNone;
  bool accepted = false, registered = false;
  RegistrationResult r;
  if (src.size() < s.cfg.min_scan_points) {
    flags |= kGateTooFewPoints;
  } else {
    // 3. submap (re-extracted only when the prediction left the last one's neighbourhood)
    t = Clock::now();
    if (refresh) {
      ms["submap_extract"] = extract_ms;
      s.commitSubmap(T_pred, submap, &ms);
    }
    out.submap_points = s.submap_points;
    ms["submap"] = extract_ms + msSince(t);
    if (!s.has_submap) {
      flags |= kGateTooFewPoints;
    } else {
      // 4. register
      t = Clock::now();
      r = s.reg.align(src, T_pred);
      ms["register"] = msSince(t);
      for (const char* k : {"source", "optimize", "report"})
        if (const auto it = r.milliseconds.find(k); it != r.milliseconds.end()) ms[std::string("register_") + k] = it->second;
      // 5. gate
      t = Clock::now();
      const auto fit = s.mapFit(src, r.T_target_source);
      out.map_inlier_ratio = fit.ratio;
      out.map_rmse_m = fit.rmse_m;
      flags = s.gate(r, fit, T_pred, s.check_jump_next);
      const Eigen::Vector3d corr = r.T_target_source.translation() - T_pred.translation();
      if (corr.norm() > s.cfg.oscillation_min_m && s.last_correction.norm() > s.cfg.oscillation_min_m &&
          corr.dot(s.last_correction) < -0.5 * corr.norm() * s.last_correction.norm())
        ++s.reversal_run;
      else
        s.reversal_run = 0;
      s.last_correction = corr;
      if (s.reversal_run >= s.cfg.oscillation_count) flags |= kGateOscillation;
      // Consistency with the recent accepted fits (a look-alike place fits, but worse).
      const auto ref = s.fitReference();
      out.fit_reference = ref.median;
      if (s.fitDropped(fit.ratio, ref)) flags |= kGateFitDrop;
      if (msSince(t0) > s.cfg.time_budget_ms) flags |= kGateTimeBudget;
      accepted = (flags & s.rejectMask()) == 0;
      registered = true;
      ms["gate"] = msSince(t);
    }
  }
  out.fitness = r.fitness;
  out.rmse_m = r.rmse;
  out.inlier_ratio = r.inlier_ratio;
  out.inliers = r.num_inliers;
  out.iterations = r.iterations;
  out.gate_flags = flags;

  // 6. publish (and recover)
  if (accepted) {
    s.accept(r.T_target_source, r.covariance, scan.stamp);
    s.check_jump_next = true;
    out.status = LocalizationStatus::Ok;
    if (s.probation_left > 0) {
      // A scan confirming the last re-localization: still flagged until all have confirmed.
      out.status = LocalizationStatus::Recovered;
      if (--s.probation_left == 0) s.search_level = 0, s.failed_attempts = 0;
    } else {
      s.search_level = 0;
      s.failed_attempts = 0;
      s.pushFit(out.map_inlier_ratio);
    }
    out.T_world_lidar = s.T_last;
    out.covariance = s.cov_last_good;
  } else {
    ++s.consecutive_rejections;
    s.T_last = T_pred;
    s.prev_accepted = false;
    out.status = LocalizationStatus::Rejected;
    out.T_world_lidar = T_pred;
    out.covariance = s.inflated(s.consecutive_rejections);
    // A re-localization that does not track is taken back: search again at once (at the level
    // that found it: a wider search would still contain that hypothesis).
    const bool probation_failed = s.probation_left > 0;
    if (probation_failed) s.probation_left = 0;
    // A fit drop is checked at once against alternative hypotheses (the match itself among them).
    const bool now = s.consecutive_rejections >= s.cfg.max_consecutive_rejections || (flags & kGateFitDrop) || probation_failed;
    if (now && src.size() >= s.cfg.min_scan_points && s.scanner) {
      t = Clock::now();
      out.relocalized = true;
      std::vector<Pose3> centers{T_pred};
      auto distinct = [&](const Pose3& T) {
        for (const auto& c : centers)
          if ((T.translation() - c.translation()).norm() <= 0.5 * s.cfg.search_step_m &&
              rotationAngle(T.inverse() * c) <= s.cfg.search_yaw_step_deg * kDeg)
            return false;
        return true;
      };
      if (distinct(s.T_last_good)) centers.push_back(s.T_last_good);
      std::vector<RegistrationResult> extra;
      if (registered && r.T_target_source.matrix().allFinite()) {
        extra.push_back(r);
        if (distinct(r.T_target_source)) centers.push_back(r.T_target_source);
      }
      Impl::Fit fit;
      const bool relaxed = s.cfg.recovery_fit_margin > 0 && s.failed_attempts >= s.cfg.recovery_relax_attempts;
      if (s.cuda_pre) filtered = rangeFilter(scan, s.cfg.scan_min_range_m, s.cfg.scan_max_range_m);
      auto found = s.relocalize(filtered, src, centers, s.search_level, extra, &out.candidates_scored, &fit);
      if (found) {
        s.accept(found->T_target_source, found->covariance, scan.stamp);
        s.prev_accepted = false;  // no velocity across a recovery
        s.has_velocity = false;
        s.reversal_run = 0;
        s.last_correction.setZero();
        s.probation_left = s.cfg.recovery_confirm_scans;
        if (s.probation_left == 0) s.search_level = 0, s.failed_attempts = 0;
        // Accepted with the relative requirement dropped: the recent fits describe another place (or time).
        if (relaxed) s.fit_hist.clear(), s.fit_pos = 0;
        out.status = LocalizationStatus::Recovered;
        out.T_world_lidar = s.T_last;
        out.covariance = s.cov_last_good;
        out.fitness = found->fitness;
        out.rmse_m = found->rmse;
        out.inlier_ratio = found->inlier_ratio;
        out.map_inlier_ratio = fit.ratio;
        out.map_rmse_m = fit.rmse_m;
        out.inliers = found->num_inliers;
        out.iterations = found->iterations;
      } else {
        out.status = LocalizationStatus::Lost;
        ++s.failed_attempts;
        s.search_level = std::min(s.search_level + 1, s.cfg.search_max_levels);
      }
      ms["recover"] = msSince(t);
    }
  }
  s.has_stamp = true;
  s.last_stamp = scan.stamp;
  if (odom) s.last_odom = *odom;
  ms["total"] = msSince(t0);
  return out;
}

}  // namespace vdbloc
