// vdbloc gpspf [--seed N] [--particles N] [--json] [--csv F]: GPS particle filter on a simulated
// drive (GPS noise, outages, multipath jumps); trajectory error of the best surviving path, the
// filtered mean, raw GPS and odometry alone against the simulator's ground truth.
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <iostream>
#include <memory>
#include <sstream>

#include "command.hpp"
#include "vdbloc/fusion/gps_pf.hpp"

namespace {
struct Opts {
  std::uint64_t seed = 1;
  std::int64_t pf_seed = -1;
  int particles = 400;
  double gps_sigma = 5.0;
  double duration = 900.0;
  int outages = 3, jumps = 4;
  double outlier_prob = 0.15;
  bool json = false;
  std::string csv;
};

nlohmann::json toJson(const vdbloc::gps::TrajectoryError& e) {
  return {{"samples", e.samples}, {"rmse_m", e.rmse_m}, {"mean_m", e.mean_m}, {"max_m", e.max_m},
          {"outage_rmse_m", e.outage_rmse_m}, {"final_m", e.final_m}};
}

void setup(CLI::App& app) {
  auto o = std::make_shared<Opts>();
  auto* cmd = app.add_subcommand("gpspf", "GPS particle filter on a simulated drive: error vs ground truth, raw GPS, odometry");
  cmd->add_option("--seed", o->seed, "Route and noise seed")->capture_default_str();
  cmd->add_option("--pf-seed", o->pf_seed, "Filter seed (default: derived from --seed)");
  cmd->add_option("--particles", o->particles, "Number of particles")->capture_default_str()->check(CLI::PositiveNumber);
  cmd->add_option("--gps-sigma", o->gps_sigma, "GPS noise per axis [m]")->capture_default_str()->check(CLI::PositiveNumber);
  cmd->add_option("--duration", o->duration, "Drive length [s]")->capture_default_str()->check(CLI::PositiveNumber);
  cmd->add_option("--outages", o->outages, "GPS outages (45 s each)")->capture_default_str()->check(CLI::NonNegativeNumber);
  cmd->add_option("--jumps", o->jumps, "Multipath episodes (10 s, 35 m offset)")->capture_default_str()->check(CLI::NonNegativeNumber);
  cmd->add_option("--outlier-prob", o->outlier_prob, "Weight of the heavy-tailed GPS component (0 = plain Gaussian)")
      ->capture_default_str()->check(CLI::Range(0.0, 0.99));
  cmd->add_option("--csv", o->csv, "Write t, truth, best path, filtered, odometry per step to this CSV");
  cmd->add_flag("--json", o->json, "Print one JSON object");
  cmd->callback([o] {
    using namespace vdbloc::gps;
    GpsSimSettings sim;
    sim.seed = o->seed;
    sim.gps_sigma_m = o->gps_sigma;
    sim.duration_s = o->duration;
    sim.outages = o->outages;
    sim.jumps = o->jumps;
    GpsPfSettings pf;
    pf.seed = o->pf_seed >= 0 ? static_cast<std::uint64_t>(o->pf_seed) : o->seed * 7919 + 1;
    pf.num_particles = o->particles;
    pf.gps_sigma_m = o->gps_sigma;
    pf.gps_outlier_prob = o->outlier_prob;
    const GpsSimData data = simulateGpsDrive(sim);
    const GpsPfExperiment r = runGpsPfExperiment(data, pf);
    if (!o->csv.empty()) {
      std::ostringstream ss;
      ss << "t,true_x,true_y,best_x,best_y,filtered_x,filtered_y,odom_x,odom_y,gps_outage\n";
      const std::size_t off = data.stamps.size() - r.best_path.size();
      for (std::size_t k = off; k < data.stamps.size(); ++k) {
        const auto& b = r.best_path[k - off];
        const auto& f = r.filtered[k - off];
        ss << fmt::format("{:.2f},{:.3f},{:.3f},{:.3f},{:.3f},{:.3f},{:.3f},{:.3f},{:.3f},{}\n", data.stamps[k],
                          data.truth[k].x, data.truth[k].y, b.x, b.y, f.x, f.y, r.odometry_path[k].x,
                          r.odometry_path[k].y, data.in_outage[k] ? 1 : 0);
      }
      ss << "# gps fixes: t,x,y,is_jump\n";
      for (std::size_t i = 0; i < data.gps.size(); ++i)
        ss << fmt::format("# {:.2f},{:.3f},{:.3f},{}\n", data.gps[i].stamp, data.gps[i].x, data.gps[i].y,
                          data.gps_is_jump[i] ? 1 : 0);
      vdbloc::cli::writeTextAtomic(o->csv, ss.str());
    }
    if (o->json) {
      nlohmann::json j{{"seed", o->seed}, {"particles", o->particles}, {"distance_m", r.distance_m},
                       {"gps_fixes", data.gps.size()}, {"runtime_ms", r.runtime_ms},
                       {"pf_best_path", toJson(r.pf_best_path)}, {"pf_filtered", toJson(r.pf_filtered)},
                       {"raw_gps", toJson(r.raw_gps)}, {"odometry_only", toJson(r.odometry_only)},
                       {"resamples", r.stats.resamples}, {"path_nodes", r.stats.path_nodes},
                       {"path_nodes_peak", r.stats.path_nodes_peak}, {"naive_path_nodes", r.stats.naive_path_nodes}};
      std::cout << j.dump() << "\n";
      return;
    }
    std::cout << fmt::format("drive {:.0f} m, {} GPS fixes (sigma {} m, {} outages, {} jumps), {} particles, {:.0f} ms\n",
                             r.distance_m, data.gps.size(), o->gps_sigma, o->outages, o->jumps, o->particles, r.runtime_ms);
    std::cout << fmt::format("{:<16}{:>10}{:>10}{:>10}{:>14}{:>10}\n", "estimate", "rmse_m", "mean_m", "max_m", "outage_rmse_m", "final_m");
    auto row = [](const char* n, const TrajectoryError& e) {
      std::cout << fmt::format("{:<16}{:>10.2f}{:>10.2f}{:>10.2f}{:>14.2f}{:>10.2f}\n", n, e.rmse_m, e.mean_m, e.max_m,
                               e.outage_rmse_m, e.final_m);
    };
    row("pf best path", r.pf_best_path);
    row("pf filtered", r.pf_filtered);
    row("raw gps", r.raw_gps);
    row("odometry only", r.odometry_only);
    std::cout << fmt::format("resamples {}, path tree {} nodes (peak {}) vs {} for independent paths\n", r.stats.resamples,
                             r.stats.path_nodes, r.stats.path_nodes_peak, r.stats.naive_path_nodes);
  });
}
VDBLOC_REGISTER_COMMAND("gpspf", setup);
}  // namespace
