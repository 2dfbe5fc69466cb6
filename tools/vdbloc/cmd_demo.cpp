// vdbloc demo --out DIR: the main demo. Generates the built-in Spot scenario (vdbloc sim), builds
// the level-set map (cached as DATA/map.nvdb), localizes the scans with the default configuration and a
// small comparison matrix, evaluates against the exact ground truth, prints the table and where
// the plots are. tools/demo.sh calls it. Flags: docs/localization.md.
#include <fmt/format.h>

#include <chrono>
#include <filesystem>
#include <iostream>

#include "command.hpp"
#include "compare_run.hpp"
#include "dataset.hpp"
#include "localize_run.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/map/level_set_map.hpp"
#include "vdbloc/sensor/sensor_model.hpp"

namespace fs = std::filesystem;

namespace {

struct DemoArgs {
  std::string out, config, sensor = "vlp16", matrix = "quick", dataset, backends = "cpu";
  int seed = 1, scans = 200, stride = 5;
  double level_set_voxel_m = 0.1;
  bool no_plots = false;
};

void setup(CLI::App& app) {
  auto a = std::make_shared<DemoArgs>();
  auto* cmd = app.add_subcommand("demo", "Simulate the Spot scenario, localize it, evaluate, print the table and plot paths");
  cmd->add_option("--out", a->out, "Output folder")->required();
  cmd->add_option("--seed", a->seed, "Scenario seed")->capture_default_str();
  cmd->add_option("--scans", a->scans, "Number of scans to simulate")->capture_default_str();
  cmd->add_option("--stride", a->stride, "Keep every K-th sensor frame (5: 2 Hz, about 0.5 m apart)")->capture_default_str();
  cmd->add_option("--sensor", a->sensor, "Sensor: vlp16 | os0-128")->capture_default_str();
  cmd->add_option("--config", a->config, "LocalizerConfig YAML for the default run");
  cmd->add_option("--matrix", a->matrix, "quick (default config + gicp/ndt x raycast/radius + direct) | full | none")
      ->capture_default_str();
  cmd->add_option("--backends", a->backends, "Backends of the matrix (comma-separated)")->capture_default_str();
  cmd->add_option("--dataset", a->dataset, "Use this existing dataset folder instead of simulating");
  cmd->add_option("--level-set-voxel", a->level_set_voxel_m, "Level-set voxel for the map [m]")->capture_default_str();
  cmd->add_flag("--no-plots", a->no_plots, "Skip the PNG plots");
  cmd->callback([a] {
    using namespace vdbloc;
    using namespace vdbloc::cli;
    // Checked before anything runs: a bad --matrix failed only after the simulation, the map build
    // and the default run (outputs left behind); a bad --stride printed the sim's error and a second one.
    if (a->matrix != "quick" && a->matrix != "full" && a->matrix != "none")
      throw InvalidInput("demo: --matrix must be quick, full or none");
    if (a->dataset.empty() && (a->stride < 1 || a->stride > 1000))
      throw InvalidInput("demo: --stride must be in [1, 1000], got " + std::to_string(a->stride));
    if (a->dataset.empty() && SensorModel::fromNameOrFile(a->sensor).kind != SensorKind::SpinningLidar)
      throw InvalidInput("demo: --sensor '" + a->sensor + "' is not a spinning LiDAR (vlp16, os0-128, os1-64 or a YAML)");
    const std::string exe = selfExe();
    fs::create_directories(a->out);
    std::string data = a->dataset;
    if (data.empty()) {
      data = a->out + "/data";
      if (!fs::exists(data + "/groundtruth.tum")) {
        std::cerr << "demo: simulating the Spot scenario into " << data << "\n";
        const auto cmdline = fmt::format("{} sim --out {} --seed {} --scans {} --stride {} --sensor {} --force", shq(exe), shq(data),
                                         a->seed, a->scans, a->stride, shq(a->sensor));
        if (runCommand(cmdline) != 0) throw InvalidInput("demo: `vdbloc sim` failed (see above)");
      }
    }
    const auto paths = datasetPaths(data);
    // The level-set map is built once and cached next to the dataset as map.nvdb.
    std::string map = paths.map_nvdb;
    std::shared_ptr<const LocalizationMap> lmap;
    if (map.empty()) {
      map = data + "/map.nvdb";
      std::cerr << "demo: building the level-set map " << map << " (voxel " << a->level_set_voxel_m << " m)\n";
      const auto t0 = std::chrono::steady_clock::now();
      auto built = std::make_shared<LocalizationMap>(LocalizationMap::load(paths.map, true, a->level_set_voxel_m));
      built->level_set->save(map);
      std::cerr << fmt::format("demo: map built in {:.1f} s\n",
                               std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      lmap = built;
    } else {
      lmap = std::make_shared<LocalizationMap>(LocalizationMap::load(map, true, a->level_set_voxel_m));
    }
    LocalizeRunOptions base;
    base.map = map;
    base.scans = paths.scans;
    base.odom = paths.odometry;
    base.rig = paths.rig;
    base.gt = paths.groundtruth;
    base.level_set_voxel_m = a->level_set_voxel_m;
    base.progress = true;
    if (!a->config.empty()) base.config = loadLocalizerConfig(a->config);
    base.preloaded_map = lmap;

    // 1. The default configuration.
    LocalizeRunOptions def = base;
    def.out = a->out + "/default";
    def.label = "default";
    std::cerr << "demo: localizing with the default configuration\n";
    const auto dj = runLocalization(def);
    nlohmann::json rows = nlohmann::json::array();
    auto row = dj;
    row.erase("config_yaml");
    rows.push_back(row);
    nlohmann::json plots = nlohmann::json::array();

    // 2. The comparison matrix.
    if (a->matrix != "none") {
      MatrixSpec spec;
      spec.backends = splitList(a->backends);
      spec.plots = !a->no_plots;
      if (a->matrix == "quick") {
        spec.methods = {"gicp", "ndt", "direct"};
        spec.submaps = {"raycast", "radius"};
      } else if (a->matrix != "full") {
        throw InvalidInput("demo: --matrix must be quick, full or none");
      }
      base.progress = false;
      const auto res = runMatrix(base, spec, a->out + "/compare");
      for (const auto& r : res["rows"]) rows.push_back(r);
      plots = res["plots"];
    }
    std::cout << "\nLocalization of the built-in Spot scenario (" << dj["scans"].get<std::size_t>() << " scans, sensor "
              << dj["sensor"].get<std::string>() << ", exact ground truth); first row = default config\n\n";
    std::cout << markdownTable(rows) << "\n";
    writeTextAtomic(a->out + "/results.md", markdownTable(rows));
    std::cout << "default run: " << a->out << "/default/{trajectory.tum, per_scan.csv, summary.json}\n";
    std::cout << "table: " << a->out << "/results.md\n";
    for (const auto& p : plots) std::cout << "plot: " << p.get<std::string>() << "\n";
  });
}
VDBLOC_REGISTER_COMMAND("demo", setup);

}  // namespace
