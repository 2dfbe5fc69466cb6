// Adaptive Monte Carlo localization (see amcl.hpp for the models and references).
#include "vdbloc/twod/amcl.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>
#include <yaml-cpp/yaml.h>

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <mutex>
#include <numeric>
#include <sstream>
#include <unordered_map>

#include "vdbloc/core/backend.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/twod/kernels/amcl_math.hpp"
#if VDBLOC_WITH_CUDA
#include "twod/amcl_cuda.hpp"
#endif

namespace vdbloc::twod {

// ------------------------------------------------------------------------------------ settings
namespace {
template <typename F>
void forEachField(AmclSettings& s, F&& f) {
  f("min_particles", s.min_particles);
  f("max_particles", s.max_particles);
  f("global_particles", s.global_particles);
  f("kld_err", s.kld_err);
  f("kld_z", s.kld_z);
  f("kld_bin_xy_m", s.kld_bin_xy_m);
  f("kld_bin_theta_deg", s.kld_bin_theta_deg);
  f("update_min_d", s.update_min_d);
  f("update_min_a_deg", s.update_min_a_deg);
  f("resample_interval", s.resample_interval);
  f("recovery_alpha_slow", s.recovery_alpha_slow);
  f("recovery_alpha_fast", s.recovery_alpha_fast);
  f("alpha1", s.alpha1);
  f("alpha2", s.alpha2);
  f("alpha3", s.alpha3);
  f("alpha4", s.alpha4);
  f("laser_model", s.laser_model);
  f("max_beams", s.max_beams);
  f("laser_min_range", s.laser_min_range);
  f("laser_max_range", s.laser_max_range);
  f("z_hit", s.z_hit);
  f("z_short", s.z_short);
  f("z_max", s.z_max);
  f("z_rand", s.z_rand);
  f("sigma_hit", s.sigma_hit);
  f("lambda_short", s.lambda_short);
  f("laser_likelihood_max_dist", s.laser_likelihood_max_dist);
  f("z_semi", s.z_semi);
  f("sigma_semi", s.sigma_semi);
  f("beam_weight_exponent", s.beam_weight_exponent);
  f("laser_x", s.laser_x);
  f("laser_y", s.laser_y);
  f("laser_yaw", s.laser_yaw);
  f("global_localization", s.global_localization);
  f("init_x", s.init_x);
  f("init_y", s.init_y);
  f("init_theta", s.init_theta);
  f("init_cov_xx", s.init_cov_xx);
  f("init_cov_yy", s.init_cov_yy);
  f("init_cov_aa", s.init_cov_aa);
  f("refine_estimate", s.refine_estimate);
  f("converged_std_m", s.converged_std_m);
  f("threads", s.threads);
  f("backend", s.backend);
  f("seed", s.seed);
}

// splitmix64 -> xoshiro256+ : cheap, seedable per particle for reproducible parallel sampling.
inline std::uint64_t splitmix(std::uint64_t& x) {
  std::uint64_t z = (x += 0x9E3779B97F4A7C15ULL);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}
struct Rng {
  std::uint64_t s[4];
  explicit Rng(std::uint64_t seed) {
    for (auto& v : s) v = splitmix(seed);
  }
  static std::uint64_t rotl(std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  std::uint64_t next() {
    const std::uint64_t r = s[0] + s[3], t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rotl(s[3], 45);
    return r;
  }
  double uniform() { return static_cast<double>(next() >> 11) * (1.0 / 9007199254740992.0); }
  double gauss() {  // Box-Muller
    double u1 = uniform();
    if (u1 < 1e-300) u1 = 1e-300;
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * uniform());
  }
};
}  // namespace

AmclSettings AmclSettings::fromYaml(const std::string& path) {
  YAML::Node y;
  try {
    y = YAML::LoadFile(path);
  } catch (const std::exception& e) {
    throw ConfigError(path + ": cannot parse AMCL YAML: " + e.what());
  }
  return fromYamlText(YAML::Dump(y), path, AmclSettings{});
}

AmclSettings AmclSettings::fromYamlText(const std::string& text, const std::string& path, AmclSettings s) {
  YAML::Node y;
  try {
    y = YAML::Load(text);
  } catch (const std::exception& e) {
    throw ConfigError(path + ": cannot parse AMCL YAML: " + e.what());
  }
  if (!y || y.IsNull()) return s;
  if (!y.IsMap()) throw ConfigError(path + ": AMCL config must be a mapping");
  for (const auto& kv : y) {
    const auto key = kv.first.as<std::string>();
    bool found = false;
    forEachField(s, [&](const char* name, auto& field) {
      if (key != name) return;
      found = true;
      try {
        field = kv.second.as<std::decay_t<decltype(field)>>();
      } catch (const YAML::Exception&) {
        throw ConfigError(path + ": key '" + key + "' has a bad value");
      }
    });
    if (!found) throw ConfigError(path + ": unknown key '" + key + "'");
  }
  try {
    s.validate();
  } catch (const ConfigError& e) {
    throw ConfigError(path + ": " + e.what());
  }
  return s;
}

std::string AmclSettings::toYaml() const {
  std::ostringstream o;
  AmclSettings c = *this;
  forEachField(c, [&](const char* name, auto& v) {
    if constexpr (std::is_same_v<std::decay_t<decltype(v)>, bool>) o << name << ": " << (v ? "true" : "false") << "\n";
    else o << name << ": " << v << "\n";
  });
  return o.str();
}

void AmclSettings::validate() const {
  auto req = [](bool ok, const char* what) {
    if (!ok) throw ConfigError(what);
  };
  req(min_particles >= 1 && max_particles >= min_particles, "need 1 <= min_particles <= max_particles");
  req(global_particles >= 1, "global_particles must be >= 1");
  // --set global_particles=1000000000 ended in std::bad_alloc when the particles were allocated.
  req(max_particles <= kMaxAmclParticles && global_particles <= kMaxAmclParticles,
      "max_particles and global_particles must be <= 10000000");
  req(kld_err > 0 && kld_z > 0, "kld_err and kld_z must be > 0");
  req(kld_bin_xy_m > 0 && kld_bin_theta_deg > 0, "KLD bins must be > 0");
  req(update_min_d >= 0 && update_min_a_deg >= 0, "update thresholds must be >= 0");
  req(resample_interval >= 1, "resample_interval must be >= 1");
  req(recovery_alpha_slow >= 0 && recovery_alpha_fast >= recovery_alpha_slow && recovery_alpha_fast <= 1,
      "need 0 <= recovery_alpha_slow <= recovery_alpha_fast <= 1");
  req(alpha1 >= 0 && alpha2 >= 0 && alpha3 >= 0 && alpha4 >= 0, "alpha1..4 must be >= 0");
  req(laser_model == "likelihood_field" || laser_model == "beam", "laser_model must be likelihood_field or beam");
  req(laser_max_range > laser_min_range && laser_min_range >= 0, "need 0 <= laser_min_range < laser_max_range");
  req(z_hit >= 0 && z_short >= 0 && z_max >= 0 && z_rand > 0 && z_semi >= 0, "mixture weights must be >= 0 (z_rand > 0)");
  req(sigma_hit > 0 && sigma_semi > 0 && lambda_short > 0, "sigma_hit, sigma_semi, lambda_short must be > 0");
  req(laser_likelihood_max_dist > 0, "laser_likelihood_max_dist must be > 0");
  req(beam_weight_exponent > 0, "beam_weight_exponent must be > 0");
  req(init_cov_xx >= 0 && init_cov_yy >= 0 && init_cov_aa >= 0, "initial covariances must be >= 0");
  req(threads >= 0, "threads must be >= 0");
  req(backend == "cpu" || backend == "cuda" || backend == "auto", "backend must be cpu, cuda or auto");
}

// ---------------------------------------------------------------------------------- free functions
int kldBound(int k, double err, double z, int min_n, int max_n) {
  if (k <= 1) return min_n;
  const double a = 2.0 / (9.0 * (k - 1));
  const double b = 1.0 - a + std::sqrt(a) * z;
  const double n = std::ceil((k - 1) / (2.0 * err) * b * b * b);
  return static_cast<int>(std::clamp(n, static_cast<double>(min_n), static_cast<double>(max_n)));
}

std::vector<int> lowVarianceResample(const std::vector<double>& w, int n, double u01) {
  if (w.empty() || n <= 0) return {};
  const double total = std::accumulate(w.begin(), w.end(), 0.0);
  if (!(total > 0)) throw InvalidInput("lowVarianceResample: weights sum to zero");
  std::vector<int> out(static_cast<std::size_t>(n));
  const double step = total / n;
  double u = u01 * step, c = w[0];
  std::size_t i = 0;
  for (int m = 0; m < n; ++m) {
    const double target = u + m * step;
    while (target > c && i + 1 < w.size()) c += w[++i];
    out[static_cast<std::size_t>(m)] = static_cast<int>(i);
  }
  return out;
}

Pose2 sampleMotionOdometry(const Pose2& p, const Pose2& o0, const Pose2& o1, double a1, double a2, double a3,
                           double a4, double g1, double g2, double g3) {
  const double dx = o1.x - o0.x, dy = o1.y - o0.y;
  const double trans = std::hypot(dx, dy);
  const double rot1 = trans < 0.01 ? 0.0 : normalizeAngle(std::atan2(dy, dx) - o0.theta);
  const double rot2 = normalizeAngle(o1.theta - o0.theta - rot1);
  // ROS amcl: noise of a backward move measured against the reversed heading
  const double r1n = std::min(std::abs(rot1), std::abs(normalizeAngle(rot1 - M_PI)));
  const double r2n = std::min(std::abs(rot2), std::abs(normalizeAngle(rot2 - M_PI)));
  const double h1 = rot1 - g1 * std::sqrt(a1 * r1n * r1n + a2 * trans * trans);
  const double ht = trans - g2 * std::sqrt(a3 * trans * trans + a4 * r1n * r1n + a4 * r2n * r2n);
  const double h2 = rot2 - g3 * std::sqrt(a1 * r2n * r2n + a2 * trans * trans);
  return {p.x + ht * std::cos(p.theta + h1), p.y + ht * std::sin(p.theta + h1), normalizeAngle(p.theta + h1 + h2)};
}

// ------------------------------------------------------------------------------------------ Impl
struct Amcl::Impl {
  std::shared_ptr<const OccupancyGrid> map;
  AmclSettings s;
  LaserModel model = LaserModel::LikelihoodField;
  LikelihoodField field;
  kern::GridView gv;
  kern::BeamParams bp{};
  Backend backend = Backend::Cpu;
  std::vector<float> lf_logp;   // per cell: log(z_hit g(d_occ) + z_semi g(d_semi) + z_rand / max_range)
  float lf_logp_outside = 0.f;
  std::vector<std::uint32_t> free_cells;  // candidates for uniform sampling (free, not semi)
  std::vector<Particle> particles;
  Rng rng;
  std::uint64_t update_counter = 0;
  tbb::task_arena arena;
  // state
  bool initialized = false;
  bool have_odom = false;
  Pose2 odom_last;        // odometry at the last filter update
  Pose2 odom_now;
  Pose2 est_at_update;    // cluster mean at the last filter update (T_map_base)
  Pose2 published;        // last published estimate
  Eigen::Matrix3d cov = Eigen::Matrix3d::Identity();
  double w_slow = 0.0, w_fast = 0.0;
  double best_cluster_weight = 0.0;  // share of the weight in the published cluster
  int updates_since_resample = 0;
  Pose2 T_base_laser;
#if VDBLOC_WITH_CUDA
  std::mutex cuda_mutex;                      // logLikelihoods() is const and may be called concurrently
  std::unique_ptr<cuda::AmclDevice> cuda_dev;  // the map on the device, uploaded at the first CUDA batch
#endif

  Impl(std::shared_ptr<const OccupancyGrid> m, AmclSettings st)
      : map(std::move(m)), s(std::move(st)), rng(s.seed), arena(s.threads > 0 ? s.threads : tbb::task_arena::automatic) {
    if (!map || map->cells().empty()) throw InvalidInput("Amcl: empty map");
    s.validate();
    model = s.laser_model == "beam" ? LaserModel::Beam : LaserModel::LikelihoodField;
    T_base_laser = {s.laser_x, s.laser_y, s.laser_yaw};
    field = LikelihoodField(*map, s.laser_likelihood_max_dist);
    const double zr = s.z_rand / s.laser_max_range;
    const double k_hit = 1.0 / (2 * s.sigma_hit * s.sigma_hit), k_semi = 1.0 / (2 * s.sigma_semi * s.sigma_semi);
    const auto& od = field.occupiedDistances();
    const auto& sd = field.semiDistances();
    lf_logp.resize(od.size());
    const bool any_semi = map->count(CellClass::SemiOccupied) > 0;
    for (std::size_t i = 0; i < od.size(); ++i) {
      double p = s.z_hit * std::exp(-od[i] * od[i] * k_hit) + zr;
      if (any_semi) p += s.z_semi * std::exp(-sd[i] * sd[i] * k_semi);
      lf_logp[i] = static_cast<float>(std::log(p));
    }
    const double dmax = s.laser_likelihood_max_dist;
    lf_logp_outside = static_cast<float>(std::log(s.z_hit * std::exp(-dmax * dmax * k_hit) + zr));
    gv.cells = map->cells().data();
    gv.lf_logp = lf_logp.data();
    gv.width = map->width();
    gv.height = map->height();
    gv.res = static_cast<float>(map->resolution());
    gv.origin_x = static_cast<float>(map->originX());
    gv.origin_y = static_cast<float>(map->originY());
    gv.lf_outside = lf_logp_outside;
    bp = {static_cast<float>(s.z_hit), static_cast<float>(s.z_short), static_cast<float>(s.z_max), static_cast<float>(s.z_rand),
          static_cast<float>(s.sigma_hit), static_cast<float>(s.lambda_short), static_cast<float>(s.z_semi),
          static_cast<float>(s.sigma_semi), static_cast<float>(s.laser_max_range), any_semi && s.z_semi > 0 ? 1 : 0};
    backend = parseBackend(s.backend);
    for (int iy = 0; iy < map->height(); ++iy)
      for (int ix = 0; ix < map->width(); ++ix)
        if (map->at(ix, iy) == CellClass::Free) free_cells.push_back(static_cast<std::uint32_t>(map->index(ix, iy)));
    if (free_cells.empty()) throw InvalidInput((map->source().empty() ? std::string("Amcl") : map->source()) +
                                              ": the map has no free cells (nowhere to place particles)");
  }

  bool standable(const Pose2& p) const { return map->classAt(p.x, p.y) != CellClass::SemiOccupied; }

  Pose2 randomFreePose(Rng& r) const {
    const auto c = free_cells[static_cast<std::size_t>(r.uniform() * static_cast<double>(free_cells.size())) % free_cells.size()];
    const int ix = static_cast<int>(c % static_cast<std::uint32_t>(map->width()));
    const int iy = static_cast<int>(c / static_cast<std::uint32_t>(map->width()));
    const double res = map->resolution();
    return {map->originX() + (ix + r.uniform()) * res, map->originY() + (iy + r.uniform()) * res,
            normalizeAngle((r.uniform() * 2.0 - 1.0) * M_PI)};
  }

  // beams used: indices, angle cos/sin
  struct Beams {
    std::vector<float> r, c, sn, ang;  // range, direction and angle (laser frame) of the kept beams
    std::vector<float> ex, ey;    // endpoints in the laser frame (LF: valid returns only)
    std::vector<std::uint8_t> is_max;
  };
  Beams selectBeams(const LaserScan2D& scan, int max_beams, bool keep_max) const {
    Beams b;
    const std::size_t n = scan.ranges.size();
    const std::size_t want = max_beams <= 0 ? n : std::min<std::size_t>(n, static_cast<std::size_t>(max_beams));
    const double step = want > 1 ? static_cast<double>(n - 1) / static_cast<double>(want - 1) : 1.0;
    for (std::size_t k = 0; k < want; ++k) {
      const std::size_t i = static_cast<std::size_t>(std::lround(k * step));
      const float r = scan.ranges[std::min(i, n - 1)];
      if (!std::isfinite(r) || r < s.laser_min_range) continue;
      const bool mx = r >= s.laser_max_range;
      if (mx && !keep_max) continue;
      const double a = scan.angle(std::min(i, n - 1));
      b.r.push_back(mx ? static_cast<float>(s.laser_max_range) : r);
      b.c.push_back(static_cast<float>(std::cos(a)));
      b.sn.push_back(static_cast<float>(std::sin(a)));
      b.ang.push_back(static_cast<float>(a));
      b.ex.push_back(b.r.back() * b.c.back());
      b.ey.push_back(b.r.back() * b.sn.back());
      b.is_max.push_back(mx);
    }
    return b;
  }

  double lfLogLik(const Pose2& T, const Beams& b) const {
    return kern::lfLogLik(gv, static_cast<float>(T.x), static_cast<float>(T.y), static_cast<float>(T.theta), b.ex.data(),
                          b.ey.data(), static_cast<int>(b.ex.size()));
  }

  double beamLogLik(const Pose2& T, const Beams& b) const {
    return kern::beamLogLik(gv, bp, static_cast<float>(T.x), static_cast<float>(T.y), static_cast<float>(T.theta), b.r.data(),
                            b.ang.data(), b.is_max.data(), static_cast<int>(b.r.size()));
  }

  std::vector<double> batch(const std::vector<Pose2>& poses, const Beams& b, LaserModel m, Backend want = Backend::Cpu,
                            Backend* used = nullptr) {
    std::vector<double> out(poses.size());
    const Backend be = poses.empty() ? Backend::Cpu : resolveBackend(want);
    if (used) *used = be;
    if (be == Backend::Cuda) {
#if VDBLOC_WITH_CUDA
      std::vector<float> p3(3 * poses.size()), res(poses.size());
      for (std::size_t i = 0; i < poses.size(); ++i) {
        p3[3 * i] = static_cast<float>(poses[i].x);
        p3[3 * i + 1] = static_cast<float>(poses[i].y);
        p3[3 * i + 2] = static_cast<float>(poses[i].theta);
      }
      const bool beam = m == LaserModel::Beam;
      std::lock_guard<std::mutex> lock(cuda_mutex);
      if (!cuda_dev) cuda_dev = std::make_unique<cuda::AmclDevice>(gv, map->cells().size());
      cuda_dev->logLikelihoods(bp, beam ? 1 : 0, p3.data(), poses.size(), beam ? b.r.data() : b.ex.data(),
                               beam ? b.ang.data() : b.ey.data(), b.is_max.data(), static_cast<int>(b.r.size()),
                               res.data());
      for (std::size_t i = 0; i < poses.size(); ++i) out[i] = res[i];
      return out;
#endif
    }
    if (be == Backend::Vulkan) throw BackendUnavailable("Amcl: no Vulkan path for the measurement batch (cpu or cuda)");
    arena.execute([&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, poses.size(), 64), [&](const auto& r) {
        for (std::size_t i = r.begin(); i != r.end(); ++i)
          out[i] = m == LaserModel::Beam ? beamLogLik(poses[i], b) : lfLogLik(poses[i], b);
      });
    });
    return out;
  }

  std::uint64_t binKey(const Pose2& p) const {
    const auto bx = static_cast<std::int64_t>(std::floor(p.x / s.kld_bin_xy_m));
    const auto by = static_cast<std::int64_t>(std::floor(p.y / s.kld_bin_xy_m));
    const auto bt = static_cast<std::int64_t>(std::floor((p.theta + M_PI) / (s.kld_bin_theta_deg * M_PI / 180.0)));
    return (static_cast<std::uint64_t>(bx & 0x1FFFFF) << 42) | (static_cast<std::uint64_t>(by & 0x1FFFFF) << 21) |
           static_cast<std::uint64_t>(bt & 0x1FFFFF);
  }

  // Cluster estimate like ROS amcl: connected KLD bins, the heaviest cluster's mean and covariance.
  void computeEstimate() {
    struct Bin {
      double w = 0;
      int cluster = -1;
      std::int64_t bx, by, bt;
    };
    std::unordered_map<std::uint64_t, Bin> bins;
    bins.reserve(particles.size() * 2);
    const double bt_size = s.kld_bin_theta_deg * M_PI / 180.0;
    const auto nbt = static_cast<std::int64_t>(std::ceil(2 * M_PI / bt_size));
    std::vector<std::uint64_t> keys(particles.size());
    for (std::size_t i = 0; i < particles.size(); ++i) {
      const auto& p = particles[i].pose;
      keys[i] = binKey(p);
      auto& b = bins[keys[i]];
      b.w += particles[i].weight;
      b.bx = static_cast<std::int64_t>(std::floor(p.x / s.kld_bin_xy_m));
      b.by = static_cast<std::int64_t>(std::floor(p.y / s.kld_bin_xy_m));
      b.bt = static_cast<std::int64_t>(std::floor((p.theta + M_PI) / bt_size));
    }
    auto key = [&](std::int64_t bx, std::int64_t by, std::int64_t bt) {
      bt = ((bt % nbt) + nbt) % nbt;
      return (static_cast<std::uint64_t>(bx & 0x1FFFFF) << 42) | (static_cast<std::uint64_t>(by & 0x1FFFFF) << 21) |
             static_cast<std::uint64_t>(bt & 0x1FFFFF);
    };
    int nclusters = 0;
    std::vector<double> cw;
    for (auto& kv : bins) {
      if (kv.second.cluster >= 0) continue;
      const int c = nclusters++;
      cw.push_back(0);
      std::vector<std::uint64_t> stack{kv.first};
      kv.second.cluster = c;
      while (!stack.empty()) {
        const auto k = stack.back();
        stack.pop_back();
        auto& b = bins[k];
        cw[static_cast<std::size_t>(c)] += b.w;
        for (int dx = -1; dx <= 1; ++dx)
          for (int dy = -1; dy <= 1; ++dy)
            for (int dt = -1; dt <= 1; ++dt) {
              auto it = bins.find(key(b.bx + dx, b.by + dy, b.bt + dt));
              if (it != bins.end() && it->second.cluster < 0) {
                it->second.cluster = c;
                stack.push_back(it->first);
              }
            }
      }
    }
    const int best = static_cast<int>(std::max_element(cw.begin(), cw.end()) - cw.begin());
    double sw = 0, mx = 0, my = 0, sc = 0, ss = 0;
    for (std::size_t i = 0; i < particles.size(); ++i) {
      if (bins[keys[i]].cluster != best) continue;
      const auto& p = particles[i];
      sw += p.weight;
      mx += p.weight * p.pose.x;
      my += p.weight * p.pose.y;
      sc += p.weight * std::cos(p.pose.theta);
      ss += p.weight * std::sin(p.pose.theta);
    }
    if (!(sw > 0)) return;
    mx /= sw;
    my /= sw;
    const double mt = std::atan2(ss, sc);
    Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
    for (std::size_t i = 0; i < particles.size(); ++i) {
      if (bins[keys[i]].cluster != best) continue;
      const auto& p = particles[i];
      const Eigen::Vector3d d(p.pose.x - mx, p.pose.y - my, normalizeAngle(p.pose.theta - mt));
      C += p.weight * d * d.transpose();
    }
    cov = C / sw;
    est_at_update = {mx, my, mt};
    double wt = 0;
    for (double v : cw) wt += v;
    best_cluster_weight = wt > 0 ? sw / wt : 0.0;
  }

  // Gauss-Newton on the (bilinear) distance field: min sum rho(d(T p_k)^2). Output only.
  bool refine(Pose2& T_map_laser, const Beams& b) const {
    const auto& D = field.occupiedDistances();
    const int W = field.width(), H = field.height();
    const double res = field.resolution();
    auto sample = [&](double x, double y, double& d, double& gx, double& gy) {
      const double fx = (x - field.originX()) / res - 0.5, fy = (y - field.originY()) / res - 0.5;
      const int ix = static_cast<int>(std::floor(fx)), iy = static_cast<int>(std::floor(fy));
      if (ix < 0 || iy < 0 || ix + 1 >= W || iy + 1 >= H) return false;
      const double ax = fx - ix, ay = fy - iy;
      const float* r0 = D.data() + static_cast<std::size_t>(iy) * W + ix;
      const float* r1 = r0 + W;
      const double d00 = r0[0], d10 = r0[1], d01 = r1[0], d11 = r1[1];
      d = (1 - ay) * ((1 - ax) * d00 + ax * d10) + ay * ((1 - ax) * d01 + ax * d11);
      gx = ((1 - ay) * (d10 - d00) + ay * (d11 - d01)) / res;
      gy = ((1 - ax) * (d01 - d00) + ax * (d11 - d10)) / res;
      return true;
    };
    Pose2 T = T_map_laser;
    const double huber = 0.1, dmax = std::min(0.5, 0.9 * field.maxDistance());
    int used = 0;
    for (int it = 0; it < 15; ++it) {
      Eigen::Matrix3d Hm = Eigen::Matrix3d::Zero();
      Eigen::Vector3d g = Eigen::Vector3d::Zero();
      const double c = std::cos(T.theta), sn = std::sin(T.theta);
      used = 0;
      for (std::size_t k = 0; k < b.ex.size(); ++k) {
        if (b.is_max[k]) continue;
        const double px = c * b.ex[k] - sn * b.ey[k], py = sn * b.ex[k] + c * b.ey[k];
        double d, gx, gy;
        if (!sample(T.x + px, T.y + py, d, gx, gy) || d > dmax) continue;
        const Eigen::Vector3d J(gx, gy, gx * -py + gy * px);
        const double w = d < huber ? 1.0 : huber / d;
        Hm += w * J * J.transpose();
        g += w * J * d;
        ++used;
      }
      if (used < 10) return false;
      Hm.diagonal() += Eigen::Vector3d(1e-6, 1e-6, 1e-6);
      const Eigen::Vector3d dx = -Hm.ldlt().solve(g);
      T = {T.x + dx[0], T.y + dx[1], normalizeAngle(T.theta + dx[2])};
      if (dx.head<2>().norm() < 1e-5 && std::abs(dx[2]) < 1e-5) break;
    }
    if (std::hypot(T.x - T_map_laser.x, T.y - T_map_laser.y) > 0.3 ||
        std::abs(normalizeAngle(T.theta - T_map_laser.theta)) > 0.15)
      return false;
    T_map_laser = T;
    return true;
  }
};

// ------------------------------------------------------------------------------------------- Amcl
Amcl::Amcl(std::shared_ptr<const OccupancyGrid> map, AmclSettings settings)
    : impl_(std::make_unique<Impl>(std::move(map), std::move(settings))) {}
Amcl::~Amcl() = default;

void Amcl::initGlobal(int n) {
  auto& I = *impl_;
  if (n <= 0) n = I.s.global_particles;
  I.particles.resize(static_cast<std::size_t>(n));
  for (auto& p : I.particles) {
    p.pose = I.randomFreePose(I.rng);
    p.weight = 1.0 / n;
  }
  I.initialized = true;
  I.w_slow = I.w_fast = 0;
  I.computeEstimate();
}

void Amcl::initGaussian(const Pose2& mean, const Eigen::Vector3d& cov_diag) {
  auto& I = *impl_;
  const int n = I.s.max_particles;
  I.particles.resize(static_cast<std::size_t>(n));
  for (auto& p : I.particles) {
    for (int tries = 0; tries < 100; ++tries) {
      p.pose = {mean.x + std::sqrt(cov_diag[0]) * I.rng.gauss(), mean.y + std::sqrt(cov_diag[1]) * I.rng.gauss(),
                normalizeAngle(mean.theta + std::sqrt(cov_diag[2]) * I.rng.gauss())};
      if (I.standable(p.pose)) break;
      if (tries == 99) p.pose = I.randomFreePose(I.rng);
    }
    p.weight = 1.0 / n;
  }
  I.initialized = true;
  I.w_slow = I.w_fast = 0;
  I.computeEstimate();
}

AmclUpdateInfo Amcl::update(const Pose2& odom_base, const LaserScan2D& scan) {
  auto& I = *impl_;
  AmclUpdateInfo info;
  if (scan.ranges.empty()) throw InvalidInput("Amcl::update: empty scan");
  const Pose2 odom = odom_base * I.T_base_laser;  // the filter tracks the laser pose T_map_laser
  if (!I.initialized) {
    if (I.s.global_localization) initGlobal();
    else initGaussian({I.s.init_x, I.s.init_y, I.s.init_theta}, {I.s.init_cov_xx, I.s.init_cov_yy, I.s.init_cov_aa});
  }
  bool run = false;
  if (!I.have_odom) {
    I.have_odom = true;
    I.odom_last = odom;
    run = true;  // integrate the first scan
  } else {
    const Pose2 d = between(I.odom_last, odom);
    run = std::hypot(d.x, d.y) >= I.s.update_min_d || std::abs(d.theta) >= I.s.update_min_a_deg * M_PI / 180.0;
  }
  I.odom_now = odom;
  const auto t0 = std::chrono::steady_clock::now();
  if (run) {
    info.filter_ran = true;
    ++I.update_counter;
    const Pose2 o0 = I.odom_last, o1 = odom;
    const bool moved = !(o0.x == o1.x && o0.y == o1.y && o0.theta == o1.theta);
    auto& P = I.particles;
    const std::size_t n = P.size();
    // motion
    if (moved) {
      I.arena.execute([&] {
        tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 256), [&](const auto& r) {
          for (std::size_t i = r.begin(); i != r.end(); ++i) {
            Rng rg(I.s.seed ^ (I.update_counter * 0x9E3779B97F4A7C15ULL) ^ (i * 0xD1B54A32D192ED03ULL));
            for (int tries = 0; tries < 10; ++tries) {
              const Pose2 q = sampleMotionOdometry(P[i].pose, o0, o1, I.s.alpha1, I.s.alpha2, I.s.alpha3, I.s.alpha4,
                                                   rg.gauss(), rg.gauss(), rg.gauss());
              if (I.standable(q)) {
                P[i].pose = q;
                break;
              }
            }  // all 10 samples in semi-occupied cells: the particle keeps its (valid) pose
          }
        });
      });
    }
    // measurement
    const auto beams = I.selectBeams(scan, I.s.max_beams, I.model == LaserModel::Beam);
    std::vector<Pose2> poses(n);
    for (std::size_t i = 0; i < n; ++i) poses[i] = P[i].pose;
    std::vector<double> ll;
    if (!beams.r.empty()) ll = I.batch(poses, beams, I.model, I.backend);
    else ll.assign(n, 0.0);
    const double nb = std::max<double>(1.0, static_cast<double>(beams.r.size()));
    double lmax = -std::numeric_limits<double>::infinity();
    for (std::size_t i = 0; i < n; ++i) {
      ll[i] *= I.s.beam_weight_exponent;
      lmax = std::max(lmax, ll[i] + std::log(std::max(P[i].weight, 1e-300)));
    }
    // w_avg: weighted mean of the per-beam geometric-mean likelihood exp(ll / nb) (independent of the
    // beam count, no underflow)
    double wsum = 0, wavg = 0, wprior = 0;
    for (std::size_t i = 0; i < n; ++i) {
      wprior += P[i].weight;
      wavg += P[i].weight * std::exp(ll[i] / (nb * I.s.beam_weight_exponent));
      P[i].weight = std::exp(ll[i] + std::log(std::max(P[i].weight, 1e-300)) - lmax);
      wsum += P[i].weight;
    }
    wavg /= std::max(wprior, 1e-300);
    for (auto& p : P) p.weight /= wsum;
    if (I.s.recovery_alpha_slow > 0) {
      I.w_slow = I.w_slow == 0 ? wavg : I.w_slow + I.s.recovery_alpha_slow * (wavg - I.w_slow);
      I.w_fast = I.w_fast == 0 ? wavg : I.w_fast + I.s.recovery_alpha_fast * (wavg - I.w_fast);
    }
    info.w_avg = wavg;
    info.w_slow = I.w_slow;
    info.w_fast = I.w_fast;
    I.computeEstimate();
    // resampling with KLD
    if (++I.updates_since_resample >= I.s.resample_interval) {
      I.updates_since_resample = 0;
      info.resampled = true;
      const double p_rand = I.s.recovery_alpha_slow > 0 && I.w_slow > 0 ? std::max(0.0, 1.0 - I.w_fast / I.w_slow) : 0.0;
      std::vector<double> w(n);
      for (std::size_t i = 0; i < n; ++i) w[i] = P[i].weight;
      const int cap = I.s.max_particles;
      auto idx = lowVarianceResample(w, cap, I.rng.uniform());
      for (std::size_t i = idx.size(); i > 1; --i) std::swap(idx[i - 1], idx[static_cast<std::size_t>(I.rng.uniform() * i) % i]);
      std::vector<Particle> out;
      out.reserve(static_cast<std::size_t>(cap));
      std::unordered_map<std::uint64_t, char> bins;
      bins.reserve(static_cast<std::size_t>(cap) * 2);
      int bound = I.s.min_particles;
      for (std::size_t m = 0; m < idx.size(); ++m) {
        Particle q;
        if (p_rand > 0 && I.rng.uniform() < p_rand) {
          q.pose = I.randomFreePose(I.rng);
          ++info.random_injected;
        } else {
          q.pose = P[static_cast<std::size_t>(idx[m])].pose;
        }
        if (bins.emplace(I.binKey(q.pose), 1).second)
          bound = kldBound(static_cast<int>(bins.size()), I.s.kld_err, I.s.kld_z, I.s.min_particles, I.s.max_particles);
        out.push_back(q);
        if (static_cast<int>(out.size()) >= bound) break;
      }
      for (auto& q : out) q.weight = 1.0 / static_cast<double>(out.size());
      P.swap(out);
      if (info.random_injected > 0) {
        I.w_slow = I.w_fast = 0;  // ROS amcl: reset the averages after injecting
      }
    }
    I.odom_last = odom;
  }
  const auto t1 = std::chrono::steady_clock::now();
  info.time_ms = std::chrono::duration<double, std::milli>(t1 - t0).count();
  info.particles = static_cast<int>(I.particles.size());
  info.std_xy_m = std::sqrt(std::max(0.0, I.cov(0, 0) + I.cov(1, 1)));
  info.cluster_weight = I.best_cluster_weight;
  // publish: estimate at the last update composed with the odometry since, optionally refined
  Pose2 pub = I.est_at_update * between(I.odom_last, I.odom_now);
  if (I.s.refine_estimate && converged()) {
    const auto beams = I.selectBeams(scan, 0, false);
    I.refine(pub, beams);
  }
  I.published = pub * I.T_base_laser.inverse();
  return info;
}

Pose2 Amcl::estimate() const { return impl_->published; }
Eigen::Matrix3d Amcl::covariance() const { return impl_->cov; }
bool Amcl::converged() const {
  return impl_->best_cluster_weight > 0.9 &&
         std::sqrt(std::max(0.0, impl_->cov(0, 0) + impl_->cov(1, 1))) < impl_->s.converged_std_m;
}
const std::vector<Particle>& Amcl::particles() const { return impl_->particles; }
const AmclSettings& Amcl::settings() const { return impl_->s; }
const LikelihoodField& Amcl::field() const { return impl_->field; }

std::vector<double> Amcl::logLikelihoods(const std::vector<Pose2>& laser_poses, const LaserScan2D& scan, LaserModel model,
                                         Backend backend, Backend* used) const {
  auto beams = impl_->selectBeams(scan, impl_->s.max_beams, model == LaserModel::Beam);
  if (beams.r.empty()) {
    if (used) *used = Backend::Cpu;
    return std::vector<double>(laser_poses.size(), 0.0);
  }
  return impl_->batch(laser_poses, beams, model, backend, used);
}

// -------------------------------------------------------------------------------------- runAmcl
AmclRunResult runAmcl(std::shared_ptr<const OccupancyGrid> map, const CarmenLog& log, const AmclSettings& settings,
                      void (*progress)(std::size_t, std::size_t, void*), void* ctx, std::size_t max_scans) {
  if (log.scans.empty()) throw InvalidInput(log.path + ": log has no laser scans");
  Amcl amcl(std::move(map), settings);
  AmclRunResult res;
  const std::size_t n = max_scans > 0 ? std::min(max_scans, log.scans.size()) : log.scans.size();
  // odometry for scans without a pose: latest ODOM at or before the stamp
  std::size_t oi = 0;
  double tsum = 0;
  std::size_t conv_count = 0, conv_count_at = 0, conv_count_before = 0;
  constexpr int kConvergedRun = 10;
  int run_len = 0, run_start = -1;
  for (std::size_t k = 0; k < n; ++k) {
    const auto& sc = log.scans[k];
    Pose2 odom;
    if (sc.has_pose) {
      // the laser pose of the raw log is odometry composed with the laser mounting offset
      // (e.g. robot_frontlaser_offset -0.04 in fr079): the filter tracks the laser pose directly
      odom = sc.laser_pose;
    } else {
      if (log.odometry.empty()) throw InvalidInput(log.path + ": scans without pose and no ODOM messages");
      while (oi + 1 < log.odometry.size() && log.odometry[oi + 1].stamp <= sc.stamp) ++oi;
      odom = log.odometry[oi].pose;
    }
    const auto info = amcl.update(odom, sc);
    if (info.filter_ran) {
      ++res.filter_updates;
      tsum += info.time_ms;
    }
    res.trajectory.push_back({sc.stamp, amcl.estimate()});
    res.covariances.push_back(amcl.covariance());
    res.updates.push_back(info);
    // converged_scan: start of the first run of kConvergedRun consecutive converged filter updates
    // (a wrong mode can look converged for an update or two during global localization)
    const bool conv = amcl.converged();
    if (conv) ++conv_count;
    if (info.filter_ran) {
      if (conv) {
        if (run_len++ == 0) run_start = static_cast<int>(k);
        if (run_len >= kConvergedRun && res.converged_scan < 0) {
          res.converged_scan = run_start;
          res.converged_stamp = log.scans[static_cast<std::size_t>(run_start)].stamp;
          conv_count_at = conv_count;
          conv_count_before = 0;
          for (int q = 0; q < run_start; ++q) conv_count_before += res.updates[static_cast<std::size_t>(q)].cluster_weight > 0.9 && res.updates[static_cast<std::size_t>(q)].std_xy_m < settings.converged_std_m;
        }
      } else {
        run_len = 0;
      }
    }
    if (progress) progress(k + 1, n, ctx);
  }
  res.mean_update_ms = res.filter_updates > 0 ? tsum / res.filter_updates : 0.0;
  (void)conv_count_at;
  res.converged_share = res.converged_scan >= 0 ? static_cast<double>(conv_count - conv_count_before) / static_cast<double>(n - static_cast<std::size_t>(res.converged_scan)) : 0.0;
  return res;
}

}  // namespace vdbloc::twod
