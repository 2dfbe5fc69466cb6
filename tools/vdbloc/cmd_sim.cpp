// vdbloc sim --out DIR [--seed N] [--scans N] [--sensor vlp16|os0-128|FILE] [--changes] [--json]:
// writes the built-in Spot scenario dataset folder (format: docs/sim.md).
#include <nlohmann/json.hpp>

#include <cstdio>
#include <iostream>
#include <memory>

#include "command.hpp"
#include "progress.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/sim/scenario.hpp"

namespace {
struct SimArgs {
  std::string out;
  std::uint64_t seed = 1;
  int scans = 200;
  int stride = 1;
  std::string sensor = "vlp16";
  bool changes = false;
  bool distortion = false;
  bool force = false;
  bool json = false;
  bool no_progress = false;
  double map_voxel = -1.0;
  double survey_step = -1.0;
  std::string config;
};

void setup(CLI::App& app) {
  auto a = std::make_shared<SimArgs>();
  auto* cmd = app.add_subcommand("sim",
                                 "Generate the built-in Spot scenario: procedural industrial site, TLS prior map, "
                                 "LiDAR scans along a Spot walk, leg odometry and ground truth (docs/sim.md)");
  cmd->add_option("--config", a->config,
                  "Scenario YAML (keys = ScenarioSettings fields, e.g. a dataset's scenario.yaml); flags override it")
      ->check(CLI::ExistingFile);
  cmd->add_option("--out", a->out, "Output folder (created; must not exist unless --force)")->required();
  cmd->add_option("--seed", a->seed, "Seed of the site, noise, gait and odometry drift")->capture_default_str();
  cmd->add_option("--scans", a->scans, "Number of scans (0 = the whole route)")->capture_default_str();
  cmd->add_option("--stride", a->stride, "Keep every K-th sensor frame (1 = the sensor rate)")->capture_default_str();
  cmd->add_option("--sensor", a->sensor, "LiDAR: vlp16, os0-128, os1-64 or a sensor YAML file")->capture_default_str();
  cmd->add_flag("--changes", a->changes, "Moved/removed/new boxes and walking people at scan time (not in the map)");
  cmd->add_flag("--distortion", a->distortion, "Simulate motion distortion within each sweep (off by default)");
  cmd->add_option("--map-voxel", a->map_voxel, "Voxel edge used to thin the survey map [m] (default 0.05)");
  cmd->add_option("--survey-step", a->survey_step, "Angular step of the scanner stations [deg] (default 0.3)");
  cmd->add_flag("--force", a->force, "Replace an existing output folder");
  cmd->add_flag("--json", a->json, "Print one JSON object with the summary on stdout");
  cmd->add_flag("--no-progress", a->no_progress, "No progress bar on stderr");
  cmd->callback([a, cmd] {
    using namespace vdbloc;
    sim::ScenarioSettings s = a->config.empty() ? sim::ScenarioSettings{} : sim::loadScenarioSettings(a->config);
    auto given = [&](const char* opt) { return a->config.empty() || cmd->count(opt) > 0; };
    if (given("--seed")) s.seed = a->seed;
    if (given("--scans")) s.scans = a->scans;
    if (given("--stride")) s.stride = a->stride;
    if (given("--sensor")) s.sensor = a->sensor;
    if (a->changes) s.changes = true;
    if (a->distortion) s.scan.motion_distortion = true;
    if (a->force) s.overwrite = true;
    // Given values always reach the survey's checks: a negative or NaN one was silently replaced
    // by the default before.
    if (cmd->count("--map-voxel") > 0) s.survey.voxel_m = a->map_voxel;
    if (cmd->count("--survey-step") > 0) s.survey.azimuth_step_deg = s.survey.elevation_step_deg = a->survey_step;
    cli::ProgressBar bar("survey", a->no_progress ? 0 : -1);
    const sim::ScenarioSummary r =
        sim::generateScenario(a->out, s, [&](const std::string& stage, double f) { bar.update(f, stage); });
    bar.finish();
    if (a->json) {
      nlohmann::json j{{"out", r.out_dir},
                       {"seed", s.seed},
                       {"sensor", s.sensor},
                       {"changes", s.changes},
                       {"motion_distortion", s.scan.motion_distortion},
                       {"map_points", r.map_points},
                       {"stations", r.stations},
                       {"primitives", r.primitives},
                       {"scans", r.scans},
                       {"stride", s.stride},
                       {"scan_points_total", r.scan_points_total},
                       {"scan_points_min", r.scan_points_min},
                       {"scan_points_max", r.scan_points_max},
                       {"route_length_m", r.route_length_m},
                       {"route_duration_s", r.route_duration_s},
                       {"trajectory_length_m", r.trajectory_length_m},
                       {"odometry_final_error_m", r.odometry_final_error_m},
                       {"survey_s", r.survey_s},
                       {"scans_s", r.scans_s},
                       {"total_s", r.total_s}};
      std::cout << j.dump() << "\n";
      return;
    }
    std::printf("wrote %s\n", r.out_dir.c_str());
    std::printf("  map.pcd        %zu points from %zu scanner stations (%.1f s)\n", r.map_points, r.stations, r.survey_s);
    std::printf("  scans/         %zu scans (%s), %zu points (%zu .. %zu per scan) (%.1f s)\n", r.scans, s.sensor.c_str(),
                r.scan_points_total, r.scan_points_min, r.scan_points_max, r.scans_s);
    std::printf("  trajectory     %.1f m of %.1f m route; odometry drift at the end %.3f m\n", r.trajectory_length_m,
                r.route_length_m, r.odometry_final_error_m);
    std::printf("  total          %.1f s\n", r.total_s);
  });
}
VDBLOC_REGISTER_COMMAND("sim", setup);
}  // namespace
