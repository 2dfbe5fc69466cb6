#include "compare_run.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <sstream>

#include "command.hpp"
#include "vdbloc/core/errors.hpp"

namespace fs = std::filesystem;

namespace vdbloc::cli {

std::vector<std::string> splitList(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ','))
    if (!item.empty()) out.push_back(item);
  return out;
}

std::string findPlotScript() {
  std::vector<fs::path> cands;
  if (const char* e = std::getenv("VDBLOC_TOOLS_DIR")) cands.emplace_back(fs::path(e) / "plot_localization.py");
  const fs::path exe = fs::path(selfExe()).parent_path();
  cands.push_back(exe / "../../tools/plot_localization.py");  // build/tools/vdbloc -> tools/
  cands.push_back(exe / "../tools/plot_localization.py");
  cands.push_back(exe / "../share/vdbloc/tools/plot_localization.py");
  for (const auto& c : cands)
    if (fs::exists(c)) return fs::weakly_canonical(c).string();
  return {};
}

std::string markdownTable(const nlohmann::json& rows) {
  std::ostringstream os;
  os << "| method | submap | backend | ATE rmse [m] | ATE median [m] | ATE max [m] | RPE [m] | RPE [deg] | success | "
        "ok / rej / rec / lost | ms/scan mean | p95 | submap ms | register ms |\n";
  os << "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& r : rows) {
    if (r.contains("error")) {
      os << fmt::format("| {} | {} | {} | failed: {} |||||||||||\n", r["method"].get<std::string>(), r["submap"].get<std::string>(),
                        r["backend"].get<std::string>(), r["error"].get<std::string>());
      continue;
    }
    const auto& m = r["metrics"];
    const auto& sc = r["status_counts"];
    const auto& ms = r["ms"];
    os << fmt::format("| {} | {} | {} | {:.4f} | {:.4f} | {:.4f} | {:.4f} | {:.3f} | {:.1f} % | {} / {} / {} / {} | {:.2f} | {:.2f} | {:.2f} | {:.2f} |\n",
                      r["method"].get<std::string>(), r["submap"].get<std::string>(), r["backend"].get<std::string>(),
                      m["ate_rmse_m"].get<double>(), m["ate_median_m"].get<double>(), m["ate_max_m"].get<double>(),
                      m["rpe_trans_m"].get<double>(), m["rpe_rot_deg"].get<double>(), 100.0 * m["success_rate"].get<double>(),
                      sc["ok"].get<int>(), sc["rejected"].get<int>(), sc["recovered"].get<int>(), sc["lost"].get<int>(),
                      ms["total"]["mean"].get<double>(), ms["total"]["p95"].get<double>(), ms["submap"]["mean"].get<double>(),
                      ms["register"]["mean"].get<double>());
  }
  return os.str();
}

nlohmann::json runMatrix(const LocalizeRunOptions& base, const MatrixSpec& spec, const std::string& out) {
  if (base.gt.empty()) throw InvalidInput("compare: ground truth (--gt or a dataset with groundtruth.tum) is required");
  // every name is checked before the first run: a typo fails at once, not as a failed row after
  // the others have run
  if (spec.methods.empty() || spec.submaps.empty() || spec.backends.empty())
    throw InvalidInput("compare: --methods, --submaps and --backends each need at least one name");
  for (const auto& m : spec.methods) parseRegistrationMethod(m);
  for (const auto& sm : spec.submaps) parseSubmapMode(sm);
  for (const auto& b : spec.backends) parseBackend(b);
  fs::create_directories(out);
  LocalizeRunOptions o = base;
  if (!o.preloaded_map)
    o.preloaded_map = std::make_shared<LocalizationMap>(LocalizationMap::load(o.map, true, o.level_set_voxel_m));
  nlohmann::json rows = nlohmann::json::array();
  std::vector<std::string> dirs;
  for (const auto& b : spec.backends)
    for (const auto& m : spec.methods) {
      const auto method = parseRegistrationMethod(m);
      for (const auto& sm : spec.submaps) {
        if (method == RegistrationMethod::Direct && sm != spec.submaps.front()) continue;
        LocalizeRunOptions r = o;
        r.config.registration.method = method;
        r.config.submap = parseSubmapMode(sm);
        r.config.backend = parseBackend(b);
        r.config.registration.backend = r.config.backend;
        const std::string sub = method == RegistrationMethod::Direct ? "level_set" : sm;
        r.label = fmt::format("{}_{}_{}", m, sub, b);
        r.out = out + "/" + r.label;
        std::cerr << fmt::format("compare: {} ...\n", r.label);
        nlohmann::json row;
        try {
          row = runLocalization(r);
          dirs.push_back(r.out);
        } catch (const std::exception& e) {
          row = {{"method", m}, {"submap", sub}, {"backend", b}, {"error", e.what()}};
          spdlog::warn("compare: {} failed: {}", r.label, e.what());
        }
        row["method"] = m;
        row["submap"] = sub;
        row["backend"] = b;
        row.erase("config_yaml");
        rows.push_back(row);
      }
    }
  nlohmann::json res{{"rows", rows}, {"plots", nlohmann::json::array()}};
  const std::string table = markdownTable(rows);
  writeTextAtomic(out + "/compare.md", "# Localization comparison\n\nGround truth: " + base.gt + "\n\n" + table);
  if (spec.plots && !dirs.empty()) {
    const auto script = findPlotScript();
    if (script.empty()) {
      std::cerr << "compare: tools/plot_localization.py not found (set VDBLOC_TOOLS_DIR); no plots\n";
    } else {
      std::string cmd = pythonExe() + " " + shq(script) + " --gt " + shq(base.gt) + " --out " + shq(out + "/plots");
      for (const auto& d : dirs) cmd += " " + shq(d);
      if (runCommand(cmd) != 0) {
        std::cerr << "compare: plotting failed (needs numpy + matplotlib: pip install numpy matplotlib)\n";
      } else {
        for (const char* p : {"trajectories.png", "error_over_time.png", "time_per_stage.png"})
          if (fs::exists(out + "/plots/" + p)) res["plots"].push_back(out + "/plots/" + p);
      }
    }
  }
  writeTextAtomic(out + "/compare.json", res.dump(2) + "\n");
  // rows that failed are in the table; when none ran the command fails (exit 1), naming the first error
  if (dirs.empty() && !rows.empty()) {
    const auto& r0 = rows.front();
    throw Error(fmt::format("compare: all {} runs failed (first: {}_{}_{}: {}); the errors are in {}/compare.md", rows.size(),
                            r0["method"].get<std::string>(), r0["submap"].get<std::string>(), r0["backend"].get<std::string>(),
                            r0["error"].get<std::string>(), out));
  }
  return res;
}

}  // namespace vdbloc::cli
