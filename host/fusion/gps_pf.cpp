#include "vdbloc/fusion/gps_pf.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>

#include "vdbloc/core/errors.hpp"

namespace vdbloc::gps {
namespace {

constexpr double kPi = 3.14159265358979323846;

double wrapAngle(double a) {
  a = std::fmod(a + kPi, 2.0 * kPi);
  if (a < 0) a += 2.0 * kPi;
  return a - kPi;
}

void checkSettings(const GpsPfSettings& s) {
  auto bad = [](const char* what) { throw InvalidInput(std::string("GpsPfSettings: ") + what); };
  if (s.num_particles < 1) bad("num_particles must be >= 1");
  // gpspf --particles 100000000 ended in std::bad_alloc (particles and their path tree).
  if (s.num_particles > 1000000) bad("num_particles must be <= 1000000");
  if (!(s.gps_sigma_m > 0)) bad("gps_sigma_m must be > 0");
  if (!(s.gps_outlier_prob >= 0 && s.gps_outlier_prob < 1)) bad("gps_outlier_prob must be in [0, 1)");
  if (!(s.gps_outlier_scale_m > 0)) bad("gps_outlier_scale_m must be > 0");
  if (!(s.resample_ess_ratio >= 0 && s.resample_ess_ratio <= 1)) bad("resample_ess_ratio must be in [0, 1]");
  for (double v : {s.distance_sigma_rel, s.distance_sigma_m, s.heading_sigma_rad, s.heading_bias_walk_rad,
                   s.initial_heading_bias_sigma_rad, s.scale_walk, s.initial_scale_sigma, s.initial_position_sigma_m})
    if (!(v >= 0) || !std::isfinite(v)) bad("noise values must be finite and >= 0");
  if (s.compaction_interval < 1) bad("compaction_interval must be >= 1");
}

}  // namespace

double gpsLogLikelihood(double r, const GpsPfSettings& s) {
  const double sg2 = s.gps_sigma_m * s.gps_sigma_m;
  const double sc2 = s.gps_outlier_scale_m * s.gps_outlier_scale_m;
  const double r2 = r * r;
  // 2D isotropic Gaussian and 2D Cauchy (bivariate t with 1 dof) densities of the offset vector.
  const double lg = std::log1p(-s.gps_outlier_prob) - std::log(2.0 * kPi * sg2) - 0.5 * r2 / sg2;
  if (s.gps_outlier_prob <= 0.0) return lg;
  const double lc = std::log(s.gps_outlier_prob) - std::log(2.0 * kPi * sc2) - 1.5 * std::log1p(r2 / sc2);
  const double m = std::max(lg, lc);
  return m + std::log(std::exp(lg - m) + std::exp(lc - m));
}

std::vector<std::size_t> lowVarianceResample(const std::vector<double>& w, double u) {
  const std::size_t n = w.size();
  if (n == 0) throw InvalidInput("lowVarianceResample: no weights");
  const double total = std::accumulate(w.begin(), w.end(), 0.0);
  if (!(total > 0) || !std::isfinite(total)) throw InvalidInput("lowVarianceResample: weights must sum to a positive finite value");
  std::vector<std::size_t> out(n);
  const double step = 1.0 / static_cast<double>(n);
  double c = w[0] / total;
  std::size_t i = 0;
  for (std::size_t m = 0; m < n; ++m) {
    const double target = u + static_cast<double>(m) * step;
    while (target > c && i + 1 < n) c += w[++i] / total;
    out[m] = i;
  }
  return out;
}

GpsParticleFilter::GpsParticleFilter(const GpsPfSettings& settings) : s_(settings), rng_(settings.seed) {
  checkSettings(s_);
}

std::int32_t GpsParticleFilter::addNode(const Particle& p, std::int32_t parent) {
  nodes_.push_back(Node{static_cast<float>(p.x), static_cast<float>(p.y), static_cast<float>(p.yaw), parent});
  return static_cast<std::int32_t>(nodes_.size() - 1);
}

void GpsParticleFilter::initialize(const Pose2D& pose, double stamp) {
  if (!std::isfinite(pose.x) || !std::isfinite(pose.y) || !std::isfinite(pose.yaw))
    throw InvalidInput("GpsParticleFilter::initialize: non-finite pose");
  std::normal_distribution<double> n01(0.0, 1.0);
  const std::size_t n = static_cast<std::size_t>(s_.num_particles);
  particles_.assign(n, Particle{});
  nodes_.clear();
  nodes_.reserve(n * static_cast<std::size_t>(s_.compaction_interval + 2));
  stamps_.assign(1, stamp);
  stats_ = GpsPfStats{};
  stats_.min_ess = static_cast<double>(n);
  for (auto& p : particles_) {
    p.x = pose.x + s_.initial_position_sigma_m * n01(rng_);
    p.y = pose.y + s_.initial_position_sigma_m * n01(rng_);
    p.bias = s_.initial_heading_bias_sigma_rad * n01(rng_);
    p.yaw = wrapAngle(pose.yaw - p.bias);  // pose.yaw is the IMU heading: true = imu - bias
    p.scale = 1.0 + s_.initial_scale_sigma * n01(rng_);
    p.logw = -std::log(static_cast<double>(n));
    p.loglik = 0.0;
    p.node = addNode(p, -1);
  }
  stats_.path_nodes = stats_.path_nodes_peak = nodes_.size();
  stats_.naive_path_nodes = n;
}

void GpsParticleFilter::predict(const OdometryStep& step) {
  if (!initialized()) throw InvalidInput("GpsParticleFilter::predict before initialize()");
  if (!std::isfinite(step.distance_m) || !std::isfinite(step.yaw_imu_rad) || !std::isfinite(step.stamp))
    throw InvalidInput("GpsParticleFilter::predict: non-finite odometry step");
  if (step.distance_m < 0) throw InvalidInput("GpsParticleFilter::predict: negative distance (reverse driving is not modelled)");
  std::normal_distribution<double> n01(0.0, 1.0);
  for (auto& p : particles_) {
    p.bias += s_.heading_bias_walk_rad * n01(rng_);
    p.scale += s_.scale_walk * n01(rng_);
    const double yaw_new = wrapAngle(step.yaw_imu_rad - p.bias + s_.heading_sigma_rad * n01(rng_));
    const double yaw_mid = wrapAngle(p.yaw + 0.5 * wrapAngle(yaw_new - p.yaw));
    const double d = step.distance_m * p.scale +
                     (s_.distance_sigma_rel * step.distance_m + s_.distance_sigma_m) * n01(rng_);
    p.x += d * std::cos(yaw_mid);
    p.y += d * std::sin(yaw_mid);
    p.yaw = yaw_new;
    p.node = addNode(p, p.node);
  }
  stamps_.push_back(step.stamp);
  ++stats_.steps;
  stats_.naive_path_nodes = particles_.size() * (stats_.steps + 1);
  stats_.path_nodes_peak = std::max(stats_.path_nodes_peak, nodes_.size());
  if (stats_.steps % static_cast<std::size_t>(s_.compaction_interval) == 0) compact();
  stats_.path_nodes = nodes_.size();
}

void GpsParticleFilter::compact() {
  // Mark the ancestors of the living particles; parents always precede children in nodes_, so an
  // order-preserving compaction keeps that invariant.
  std::vector<char> alive(nodes_.size(), 0);
  for (const auto& p : particles_) {
    for (std::int32_t i = p.node; i >= 0 && !alive[static_cast<std::size_t>(i)]; i = nodes_[static_cast<std::size_t>(i)].parent)
      alive[static_cast<std::size_t>(i)] = 1;
  }
  std::vector<std::int32_t> remap(nodes_.size(), -1);
  std::size_t k = 0;
  for (std::size_t i = 0; i < nodes_.size(); ++i) {
    if (!alive[i]) continue;
    Node nd = nodes_[i];
    nd.parent = nd.parent >= 0 ? remap[static_cast<std::size_t>(nd.parent)] : -1;
    nodes_[k] = nd;
    remap[i] = static_cast<std::int32_t>(k++);
  }
  nodes_.resize(k);
  for (auto& p : particles_) p.node = remap[static_cast<std::size_t>(p.node)];
}

double GpsParticleFilter::ess() const {
  double s2 = 0.0;
  for (const auto& p : particles_) s2 += std::exp(2.0 * p.logw);
  return s2 > 0 ? 1.0 / s2 : 0.0;
}

double GpsParticleFilter::update(const GpsFix& fix) {
  if (!initialized()) throw InvalidInput("GpsParticleFilter::update before initialize()");
  if (!std::isfinite(fix.x) || !std::isfinite(fix.y)) throw InvalidInput("GpsParticleFilter::update: non-finite GPS fix");
  double mx = -1e300;
  for (auto& p : particles_) {
    const double ll = gpsLogLikelihood(std::hypot(p.x - fix.x, p.y - fix.y), s_);
    p.logw += ll;
    p.loglik += ll;
    mx = std::max(mx, p.logw);
  }
  double sum = 0.0;
  for (const auto& p : particles_) sum += std::exp(p.logw - mx);
  const double lse = mx + std::log(sum);
  for (auto& p : particles_) p.logw -= lse;
  ++stats_.updates;
  const double e = ess();
  if (e < s_.resample_ess_ratio * static_cast<double>(particles_.size())) {
    stats_.min_ess = std::min(stats_.min_ess, e);
    resample();
  }
  return e;
}

void GpsParticleFilter::resample() {
  std::vector<double> w(particles_.size());
  for (std::size_t i = 0; i < w.size(); ++i) w[i] = std::exp(particles_[i].logw);
  std::uniform_real_distribution<double> u(0.0, 1.0 / static_cast<double>(w.size()));
  const auto idx = lowVarianceResample(w, u(rng_));
  std::vector<Particle> next(particles_.size());
  const double lw = -std::log(static_cast<double>(particles_.size()));
  for (std::size_t i = 0; i < idx.size(); ++i) {
    next[i] = particles_[idx[i]];
    next[i].logw = lw;
  }
  particles_.swap(next);
  ++stats_.resamples;
}

Pose2D GpsParticleFilter::mean() const {
  if (!initialized()) throw InvalidInput("GpsParticleFilter::mean before initialize()");
  Pose2D m;
  double c = 0, s = 0;
  for (const auto& p : particles_) {
    const double w = std::exp(p.logw);
    m.x += w * p.x;
    m.y += w * p.y;
    c += w * std::cos(p.yaw);
    s += w * std::sin(p.yaw);
  }
  m.yaw = std::atan2(s, c);
  return m;
}

std::vector<Pose2D> GpsParticleFilter::bestPath() const {
  if (!initialized()) throw InvalidInput("GpsParticleFilter::bestPath before initialize()");
  const auto best = std::max_element(particles_.begin(), particles_.end(), [](const Particle& a, const Particle& b) {
    return a.loglik + a.logw < b.loglik + b.logw;
  });
  std::vector<Pose2D> path;
  path.reserve(stamps_.size());
  for (std::int32_t i = best->node; i >= 0; i = nodes_[static_cast<std::size_t>(i)].parent) {
    const Node& nd = nodes_[static_cast<std::size_t>(i)];
    path.push_back(Pose2D{nd.x, nd.y, nd.yaw});
  }
  std::reverse(path.begin(), path.end());
  return path;
}

// ---------------------------------------------------------------------------------------------

GpsSimData simulateGpsDrive(const GpsSimSettings& s) {
  if (!(s.duration_s > 0) || !(s.dt_s > 0) || !(s.speed_mps > 0) || !(s.gps_period_s >= s.dt_s) || s.outages < 0 ||
      s.jumps < 0 || !(s.gps_sigma_m >= 0))
    throw InvalidInput("GpsSimSettings: duration, dt, speed must be > 0, gps_period >= dt, counts >= 0");
  std::mt19937_64 rng(s.seed);
  std::normal_distribution<double> n01(0.0, 1.0);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  // Bounded before the per-step arrays are allocated (--duration 1e9 ended in std::bad_alloc).
  constexpr double kMaxSteps = 1e7;
  if (!(s.duration_s / s.dt_s <= kMaxSteps))
    throw InvalidInput("GpsSimSettings: duration_s / dt_s = " + std::to_string(s.duration_s / s.dt_s) +
                       " steps exceeds the limit of 1e7");
  const std::size_t steps = static_cast<std::size_t>(std::llround(s.duration_s / s.dt_s));
  GpsSimData d;
  d.stamps.resize(steps + 1);
  d.truth.resize(steps + 1);
  d.in_outage.assign(steps + 1, false);
  // GPS outages centred at k/(outages+1) of the drive; multipath episodes in between.
  std::vector<std::pair<double, double>> outage, jump;
  for (int k = 0; k < s.outages; ++k) {
    const double c = s.duration_s * (k + 1) / (s.outages + 1);
    outage.emplace_back(c - 0.5 * s.outage_s, c + 0.5 * s.outage_s);
  }
  std::vector<double> jump_dir;
  for (int k = 0; k < s.jumps; ++k) {
    const double c = s.duration_s * (2 * k + 1) / (2.0 * s.jumps);
    jump.emplace_back(c - 0.5 * s.jump_s, c + 0.5 * s.jump_s);
    jump_dir.push_back(2.0 * kPi * u01(rng));
  }
  auto inside = [](const std::vector<std::pair<double, double>>& iv, double t, int* which = nullptr) {
    for (std::size_t i = 0; i < iv.size(); ++i)
      if (t >= iv[i].first && t < iv[i].second) {
        if (which) *which = static_cast<int>(i);
        return true;
      }
    return false;
  };
  // Street grid: straight legs of 150-400 m, then a 90 deg turn of 20 m radius, left or right.
  const double turn_radius = 20.0;
  double leg_left = 150.0 + 250.0 * u01(rng), turn_left = 0.0, turn_sign = 1.0;
  double bias = s.imu_bias_rad;
  Pose2D x;
  d.truth[0] = x;
  d.odometry.reserve(steps);
  const std::size_t gps_every = static_cast<std::size_t>(std::llround(s.gps_period_s / s.dt_s));
  auto emitGps = [&](std::size_t k) {
    const double t = d.stamps[k];
    if (inside(outage, t)) {
      d.in_outage[k] = true;
      return;
    }
    GpsFix f{t, d.truth[k].x + s.gps_sigma_m * n01(rng), d.truth[k].y + s.gps_sigma_m * n01(rng)};
    int j = -1;
    const bool is_jump = inside(jump, t, &j);
    if (is_jump) {
      f.x += s.jump_offset_m * std::cos(jump_dir[static_cast<std::size_t>(j)]);
      f.y += s.jump_offset_m * std::sin(jump_dir[static_cast<std::size_t>(j)]);
    }
    d.gps.push_back(f);
    d.gps_step.push_back(k);
    d.gps_is_jump.push_back(is_jump);
  };
  d.stamps[0] = 0.0;
  emitGps(0);
  for (std::size_t k = 0; k < steps; ++k) {
    const double t = static_cast<double>(k) * s.dt_s;
    const double v = s.speed_mps * (1.0 + 0.2 * std::sin(2.0 * kPi * t / 60.0));
    const double dist = v * s.dt_s;
    double dyaw = 0.0;
    if (turn_left > 0.0) {
      dyaw = turn_sign * std::min(dist / turn_radius, turn_left);
      turn_left -= std::abs(dyaw);
      if (turn_left <= 1e-12) leg_left = 150.0 + 250.0 * u01(rng);
    } else {
      leg_left -= dist;
      if (leg_left <= 0.0) {
        turn_left = 0.5 * kPi;
        turn_sign = u01(rng) < 0.5 ? 1.0 : -1.0;
      }
    }
    const double yaw_mid = x.yaw + 0.5 * dyaw;
    x.x += dist * std::cos(yaw_mid);
    x.y += dist * std::sin(yaw_mid);
    x.yaw = wrapAngle(x.yaw + dyaw);
    d.stamps[k + 1] = t + s.dt_s;
    d.truth[k + 1] = x;
    bias += s.imu_bias_walk_rad * n01(rng);
    OdometryStep o;
    o.stamp = d.stamps[k + 1];
    o.distance_m = std::max(0.0, dist * (1.0 + s.odom_scale_error) + s.odom_sigma_m * n01(rng));
    o.yaw_imu_rad = wrapAngle(x.yaw + bias + s.imu_sigma_rad * n01(rng));
    d.odometry.push_back(o);
    if ((k + 1) % gps_every == 0) emitGps(k + 1);
    else d.in_outage[k + 1] = inside(outage, d.stamps[k + 1]);
  }
  return d;
}

namespace {

TrajectoryError score(const std::vector<Pose2D>& est, const std::vector<std::size_t>& at, const GpsSimData& d) {
  TrajectoryError e;
  double sq = 0, sum = 0, osq = 0;
  std::size_t on = 0;
  for (std::size_t i = 0; i < est.size(); ++i) {
    const std::size_t k = at[i];
    const double err = std::hypot(est[i].x - d.truth[k].x, est[i].y - d.truth[k].y);
    sq += err * err;
    sum += err;
    e.max_m = std::max(e.max_m, err);
    if (d.in_outage[k]) {
      osq += err * err;
      ++on;
    }
    e.final_m = err;
  }
  e.samples = est.size();
  if (e.samples) {
    e.rmse_m = std::sqrt(sq / static_cast<double>(e.samples));
    e.mean_m = sum / static_cast<double>(e.samples);
  }
  e.outage_rmse_m = on ? std::sqrt(osq / static_cast<double>(on)) : 0.0;
  return e;
}

}  // namespace

GpsPfExperiment runGpsPfExperiment(const GpsSimData& d, const GpsPfSettings& pf) {
  if (d.truth.size() != d.stamps.size() || d.odometry.size() + 1 != d.stamps.size() || d.gps.size() != d.gps_step.size())
    throw InvalidInput("runGpsPfExperiment: inconsistent simulated data");
  if (d.gps.empty()) throw InvalidInput("runGpsPfExperiment: no GPS fix to initialise from");
  GpsPfExperiment r;
  std::vector<std::size_t> all(d.stamps.size());
  std::iota(all.begin(), all.end(), 0u);
  // odometry alone, from the true start pose
  {
    Pose2D x = d.truth[0];
    r.odometry_path.push_back(x);
    for (const auto& o : d.odometry) {
      const double mid = wrapAngle(x.yaw + 0.5 * wrapAngle(o.yaw_imu_rad - x.yaw));
      x.x += o.distance_m * std::cos(mid);
      x.y += o.distance_m * std::sin(mid);
      x.yaw = o.yaw_imu_rad;
      r.odometry_path.push_back(x);
    }
  }
  // raw GPS
  {
    std::vector<Pose2D> g;
    for (const auto& f : d.gps) g.push_back(Pose2D{f.x, f.y, 0.0});
    r.raw_gps = score(g, d.gps_step, d);
  }
  const auto t0 = std::chrono::steady_clock::now();
  GpsParticleFilter filter(pf);
  // Start at the first fix with the IMU heading of the first step (the filter's heading-bias prior
  // covers the IMU's unknown bias). The first fix may come after the start: dead-reckon until then.
  const std::size_t k0 = d.gps_step.front();
  const double yaw0 = d.odometry.empty() ? 0.0 : d.odometry[std::min(k0, d.odometry.size() - 1)].yaw_imu_rad;
  filter.initialize(Pose2D{d.gps.front().x, d.gps.front().y, yaw0}, d.stamps[k0]);
  filter.update(d.gps.front());
  std::size_t next_fix = 1;
  r.filtered.push_back(filter.mean());
  for (std::size_t k = k0; k < d.odometry.size(); ++k) {
    filter.predict(d.odometry[k]);
    while (next_fix < d.gps.size() && d.gps_step[next_fix] <= k + 1) filter.update(d.gps[next_fix++]);
    r.filtered.push_back(filter.mean());
  }
  r.best_path = filter.bestPath();
  r.runtime_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  std::vector<std::size_t> from_k0(all.begin() + static_cast<std::ptrdiff_t>(k0), all.end());
  r.pf_best_path = score(r.best_path, from_k0, d);
  r.pf_filtered = score(r.filtered, from_k0, d);
  r.odometry_only = score(r.odometry_path, all, d);
  r.stats = filter.stats();
  for (std::size_t k = 1; k < d.truth.size(); ++k)
    r.distance_m += std::hypot(d.truth[k].x - d.truth[k - 1].x, d.truth[k].y - d.truth[k - 1].y);
  return r;
}

GpsPfExperiment runGpsPfExperiment(const GpsSimSettings& sim, const GpsPfSettings& pf) {
  return runGpsPfExperiment(simulateGpsDrive(sim), pf);
}

}  // namespace vdbloc::gps
