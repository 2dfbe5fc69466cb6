// vdbloc knn: KNN scan-matching localization. `room`: the simulated seed experiment (reference
// building + testing); `log`: the real-data variant on a corrected CARMEN log.
#include <nlohmann/json.hpp>

#include <cstdio>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <sstream>

#include "command.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/twod/knn.hpp"

namespace {
using namespace vdbloc;
using namespace vdbloc::twod;

nlohmann::json rowsJson(const std::vector<KnnTableRow>& rows) {
  nlohmann::json a = nlohmann::json::array();
  for (const auto& r : rows) {
    nlohmann::json wo, wr;
    for (std::size_t b = 0; b < knnErrorBins().size(); ++b) {
      const std::string k = std::to_string(static_cast<int>(std::lround(knnErrorBins()[b] * 100))) + "cm";
      wo[k] = r.within_original[b];
      wr[k] = r.within_refined[b];
    }
    a.push_back({{"metric", r.metric}, {"set", r.set}, {"samples", r.samples}, {"classification_accuracy", r.classification},
                 {"within_original", wo}, {"within_refined", wr}, {"mean_err_original_m", r.mean_err_original_m},
                 {"mean_err_refined_m", r.mean_err_refined_m}, {"mean_yaw_err_refined_deg", r.mean_yaw_err_refined_deg},
                 {"mean_time_ms", r.mean_time_ms}});
  }
  return a;
}

std::string rowsTable(const std::vector<KnnTableRow>& rows) {
  std::ostringstream o;
  o << std::fixed << std::setprecision(1);
  o << "| set | metric | n | class. acc. % | stage 4 | <=1cm | <=2cm | <=3cm | <=4cm | <=5cm | <=10cm | mean err m |\n";
  o << "|---|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& r : rows)
    for (int v = 0; v < 2; ++v) {
      const auto& w = v == 0 ? r.within_original : r.within_refined;
      o << "| " << r.set << " | " << r.metric << " | " << r.samples << " | " << 100 * r.classification << " | "
        << (v == 0 ? "original" : "refined (ICP)");
      for (double x : w) o << " | " << 100 * x;
      o << " | " << std::setprecision(4) << (v == 0 ? r.mean_err_original_m : r.mean_err_refined_m) << std::setprecision(1)
        << " |\n";
    }
  return o.str();
}

void output(const KnnExperiment& ex, const std::string& out, bool json, nlohmann::json j) {
  j["nodes"] = ex.localizer.nodes().size();
  j["tables"] = rowsJson(ex.rows);
  if (!out.empty()) {
    std::filesystem::create_directories(out);
    ex.localizer.save((std::filesystem::path(out) / "reference.json").string());
    cli::writeTextAtomic((std::filesystem::path(out) / "summary.json").string(), j.dump(2) + "\n");
    cli::writeTextAtomic((std::filesystem::path(out) / "tables.md").string(), rowsTable(ex.rows));
  }
  if (json) std::cout << j.dump() << "\n";
  else std::cout << rowsTable(ex.rows);
}

void setup(CLI::App& app) {
  auto* c = app.add_subcommand("knn", "KNN scan-matching localization (simulated room experiment or a corrected log)");
  c->require_subcommand(1);
  {
    auto* r = c->add_subcommand("room", "Seed experiment: 4 m x 12 m room, 10 nodes, simulated RPLidar; build references and test");
    auto su = std::make_shared<KnnRoomSetup>();
    auto out = std::make_shared<std::string>();
    auto cfg = std::make_shared<std::string>();
    auto sensor = std::make_shared<std::string>("rplidar");
    auto json = std::make_shared<bool>(false);
    auto noise = std::make_shared<ScanNoise>();
    r->add_option("--nodes", su->nodes, "reference nodes (1 m apart on the centre line)");
    r->add_option("--ref-scans", su->reference_scans, "reference scans per node");
    r->add_option("--tests", su->nonref_tests, "test samples per node and set");
    r->add_option("--seed", su->seed, "random seed");
    r->add_option("--sensor", *sensor, "sensor preset or YAML (planar)");
    r->add_option("--sigma-rel", noise->sigma_rel, "range noise, share of the range");
    r->add_option("--config", *cfg, "KnnSettings YAML");
    r->add_option("--out", *out, "folder for reference.json, summary.json, tables.md");
    r->add_flag("--json", *json, "print one JSON object");
    r->callback([=] {
      const KnnSettings st = cfg->empty() ? KnnSettings{} : KnnSettings::fromYaml(*cfg);
      const auto ex = runKnnRoomExperiment(*su, st, SensorModel::fromNameOrFile(*sensor), *noise);
      output(ex, *out, *json, {{"experiment", "room"}, {"sensor", *sensor}, {"reference_scans", su->reference_scans}, {"seed", su->seed}});
    });
  }
  {
    auto* l = c->add_subcommand("log", "Real-data variant: nodes along the trajectory of a corrected CARMEN log");
    auto su = std::make_shared<KnnLogSetup>();
    auto log = std::make_shared<std::string>();
    auto out = std::make_shared<std::string>();
    auto cfg = std::make_shared<std::string>();
    auto json = std::make_shared<bool>(false);
    auto max_range = std::make_shared<double>(20.0);
    l->add_option("--log", *log, "corrected CARMEN log (poses are the ground truth)")->required();
    l->add_option("--spacing", su->spacing_m, "node spacing [m]");
    l->add_option("--max-samples", su->max_samples, "samples per set");
    l->add_option("--max-range", *max_range, "stage 1 range filter upper bound [m]");
    l->add_option("--config", *cfg, "KnnSettings YAML");
    l->add_option("--out", *out, "folder for reference.json, summary.json, tables.md");
    l->add_flag("--json", *json, "print one JSON object");
    l->callback([=] {
      KnnSettings st = cfg->empty() ? KnnSettings{} : KnnSettings::fromYaml(*cfg);
      st.max_range_m = *max_range;
      if (cfg->empty()) st.rotation_search_deg = 46.0;  // samples are within heading_tol_deg of their node
      const auto ex = runKnnLogExperiment(readCarmenLog(*log), *su, st);
      output(ex, *out, *json, {{"experiment", "log"}, {"log", *log}, {"spacing_m", su->spacing_m}});
    });
  }
}
VDBLOC_REGISTER_COMMAND("knn", setup);
}  // namespace
