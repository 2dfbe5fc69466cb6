// vdbloc amcl: AMCL on a CARMEN log in a map_server map; TUM trajectory, relation / reference errors.
#include <nlohmann/json.hpp>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <sstream>

#include "command.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/twod/amcl.hpp"

namespace {
using namespace vdbloc;
using namespace vdbloc::twod;

struct Opts {
  std::string map, log, relations, reference, config, out;
  std::vector<std::string> set;
  bool json = false, progress = false;
  std::size_t max_scans = 0;
};

void progressBar(std::size_t k, std::size_t n, void*) {
  if (n == 0) return;
  const std::size_t step = std::max<std::size_t>(1, n / 100);
  if (k % step != 0 && k != n) return;
  const int w = 40, f = static_cast<int>(w * k / n);
  std::fprintf(stderr, "\ramcl [%s%s] %3d%% %zu/%zu", std::string(static_cast<std::size_t>(f), '#').c_str(),
               std::string(static_cast<std::size_t>(w - f), '.').c_str(), static_cast<int>(100 * k / n), k, n);
  if (k == n) std::fprintf(stderr, "\n");
}

nlohmann::json errJson(const RelationErrors& e, const std::string& prefix) {
  return {{prefix + "trans_err_mean_m", e.trans_mean_m}, {prefix + "trans_err_std_m", e.trans_std_m},
          {prefix + "rot_err_mean_deg", e.rot_mean_deg}, {prefix + "rot_err_std_deg", e.rot_std_deg},
          {prefix + "trans_err_max_m", e.trans_max_m},   {prefix + "rot_err_max_deg", e.rot_max_deg},
          {prefix + "n_relations", e.n}};
}

void runIn(const Opts& o);

void run(const Opts& o) {
  // A failed run (a map without free cells, a bad log) must not leave the output folder it created.
  cli::removeNewEmptyFolderOnFailure(o.out, [&] { runIn(o); });
}

void runIn(const Opts& o) {
  AmclSettings s;
  if (!o.config.empty()) s = AmclSettings::fromYaml(o.config);
  for (const auto& kv : o.set) {
    const auto eq = kv.find('=');
    if (eq == std::string::npos) throw ConfigError("--set expects key=value, got '" + kv + "'");
    s = AmclSettings::fromYamlText(kv.substr(0, eq) + ": " + kv.substr(eq + 1), "--set " + kv, s);
  }
  s.validate();
  auto map = std::make_shared<const OccupancyGrid>(OccupancyGrid::load(o.map));
  const CarmenLog log = readCarmenLog(o.log);
  if (log.scans.empty()) throw IoError(o.log, "no laser scans");
  std::vector<Relation> rel;
  if (!o.relations.empty()) rel = readRelations(o.relations);
  CarmenLog ref;
  if (!o.reference.empty()) ref = readCarmenLog(o.reference);
  std::filesystem::create_directories(o.out);

  const bool show = o.progress || ::isatty(2);
  const auto res = runAmcl(map, log, s, show ? progressBar : nullptr, nullptr, o.max_scans);

  std::ostringstream tum;
  tum << std::fixed << std::setprecision(6);
  for (const auto& p : res.trajectory)
    tum << p.stamp << " " << p.pose.x << " " << p.pose.y << " 0 0 0 " << std::sin(p.pose.theta / 2) << " "
        << std::cos(p.pose.theta / 2) << "\n";
  cli::writeTextAtomic((std::filesystem::path(o.out) / "trajectory.tum").string(), tum.str());
  // covariance of the published cluster (x, y, theta) per scan: t cxx cxy cxt cyy cyt ctt
  std::ostringstream cov;
  cov << std::setprecision(8);
  for (std::size_t k = 0; k < res.trajectory.size(); ++k) {
    const auto& C = res.covariances[k];
    cov << std::fixed << std::setprecision(6) << res.trajectory[k].stamp << std::scientific << std::setprecision(6) << " "
        << C(0, 0) << " " << C(0, 1) << " " << C(0, 2) << " " << C(1, 1) << " " << C(1, 2) << " " << C(2, 2) << "\n";
  }
  cli::writeTextAtomic((std::filesystem::path(o.out) / "covariance.txt").string(), cov.str());
  cli::writeTextAtomic((std::filesystem::path(o.out) / "config.yaml").string(), s.toYaml());

  nlohmann::json j{{"map", o.map}, {"log", o.log}, {"scans", res.trajectory.size()},
                   {"filter_updates", res.filter_updates}, {"mean_update_ms", res.mean_update_ms},
                   {"converged", res.converged_scan >= 0}, {"converged_scan", res.converged_scan}, {"converged_share", res.converged_share},
                   {"converged_stamp", res.converged_stamp},
                   {"converged_after_s", res.converged_scan >= 0 ? res.converged_stamp - res.trajectory.front().stamp : -1.0},
                   {"laser_model", s.laser_model}, {"refine_estimate", s.refine_estimate}};
  if (!rel.empty()) {
    const auto e = scoreRelations(res.trajectory, rel);
    j.update(errJson(e, ""));
    j["relations_skipped"] = e.skipped;
    if (res.converged_scan >= 0) {
      std::vector<Relation> post;
      for (const auto& r : rel)
        if (r.t_i >= res.converged_stamp) post.push_back(r);
      j["after_convergence"] = errJson(scoreRelations(res.trajectory, post), "");
    }
  }
  if (!o.reference.empty()) {
    const auto match = matchScansByRanges(log, ref);
    std::size_t matched = 0;
    for (int m : match) matched += m >= 0;
    j["reference"] = o.reference;
    j["reference_scans_matched"] = matched;
    j["reference_scans"] = ref.scans.size();
    const auto e = referenceRelationErrors(res.trajectory, ref, match, 0);
    nlohmann::json rj = errJson(e, "rpe_");
    const int from = std::max(0, res.converged_scan);
    const auto a = absoluteErrors(res.trajectory, ref, match, from);
    rj.update({{"ate_trans_mean_m", a.trans_mean_m}, {"ate_trans_std_m", a.trans_std_m},
               {"ate_rot_mean_deg", a.rot_mean_deg}, {"ate_rot_std_deg", a.rot_std_deg},
               {"ate_n", a.n}, {"ate_from_scan", from}});
    if (res.converged_scan >= 0)
      rj["after_convergence"] = errJson(referenceRelationErrors(res.trajectory, ref, match, from), "rpe_");
    if (o.relations.empty()) {  // the reference relations are the headline numbers
      j.update(errJson(e, ""));
    }
    j["reference_errors"] = rj;
  }
  cli::writeTextAtomic((std::filesystem::path(o.out) / "metrics.json").string(), j.dump(2) + "\n");
  if (o.json) {
    std::cout << j.dump() << "\n";
  } else {
    std::cout << "scans " << res.trajectory.size() << ", filter updates " << res.filter_updates << ", mean update "
              << res.mean_update_ms << " ms, converged at scan " << res.converged_scan << "\n";
    if (j.contains("trans_err_mean_m"))
      std::cout << "relations " << j["n_relations"] << ": trans " << j["trans_err_mean_m"] << " +- " << j["trans_err_std_m"]
                << " m, rot " << j["rot_err_mean_deg"] << " +- " << j["rot_err_std_deg"] << " deg\n";
  }
}

void setup(CLI::App& app) {
  auto o = std::make_shared<Opts>();
  auto* c = app.add_subcommand("amcl", "2D AMCL on a CARMEN log in a map_server map (TUM trajectory + errors)");
  c->add_option("--map", o->map, "map_server YAML")->required();
  c->add_option("--log", o->log, "CARMEN log (.clf/.log, .bz2, .gz)")->required();
  c->add_option("--relations", o->relations, "Radish .relations ground truth (t_i t_j x y z roll pitch yaw)");
  c->add_option("--reference", o->reference, "corrected CARMEN log of the same run (scans matched by ranges)");
  c->add_option("--config", o->config, "AmclSettings YAML (keys = field names)");
  c->add_option("--set", o->set, "override a setting: key=value (repeatable)");
  c->add_option("--out", o->out, "output folder (trajectory.tum, covariance.txt, metrics.json, config.yaml)")->required();
  c->add_option("--max-scans", o->max_scans, "process only the first N scans");
  c->add_flag("--json", o->json, "print the metrics as one JSON object");
  c->add_flag("--progress", o->progress, "progress bar on stderr even when it is not a terminal");
  c->callback([o] { run(*o); });
}
VDBLOC_REGISTER_COMMAND("amcl", setup);
}  // namespace
