// vdbloc eval EST GT [--align] [--json] [--map MAP --scans DIR]: trajectory accuracy (ATE, RPE,
// heading, success rate) and, with a map and the scans, overlap ratio and mean deviation.
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <iostream>

#include "command.hpp"
#include "eval_run.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/eval/trajectory_metrics.hpp"
#include "vdbloc/io/trajectory_io.hpp"

namespace {

struct Args {
  std::string est, gt, map, scans;
  bool align = false, json = false;
  double max_dt_s = 0.01, success_m = 0.2, success_deg = 2.0, overlap_radius_m = 0.2;
  int delta = 1, max_scans = 50;
};

void setup(CLI::App& app) {
  auto a = std::make_shared<Args>();
  auto* cmd = app.add_subcommand("eval", "Trajectory accuracy against ground truth (ATE, RPE, heading, success rate)");
  cmd->add_option("estimate", a->est, "Estimated trajectory (TUM, KITTI or BALM poses)")->required();
  cmd->add_option("groundtruth", a->gt, "Ground-truth trajectory")->required();
  cmd->add_flag("--align", a->align, "SE(3) Umeyama alignment of the estimate before ATE (off for map localization)");
  cmd->add_flag("--json", a->json, "Print one JSON object");
  cmd->add_option("--max-dt", a->max_dt_s, "Stamp association tolerance [s]")->capture_default_str();
  cmd->add_option("--delta", a->delta, "RPE step [frames]")->capture_default_str();
  cmd->add_option("--success-m", a->success_m, "Success threshold on position error [m]")->capture_default_str();
  cmd->add_option("--success-deg", a->success_deg, "Success threshold on rotation error [deg]")->capture_default_str();
  cmd->add_option("--map", a->map, "Prior map (point cloud or .nvdb): adds overlap ratio and mean deviation");
  cmd->add_option("--scans", a->scans, "Scan folder (scan k is placed at estimate pose k)");
  cmd->add_option("--overlap-radius", a->overlap_radius_m, "Overlap radius [m]")->capture_default_str();
  cmd->add_option("--max-scans", a->max_scans, "Scans used for the cloud metrics (evenly spaced)")->capture_default_str();
  cmd->callback([a] {
    using namespace vdbloc;
    const auto est = readTrajectory(a->est);
    const auto gt = readTrajectory(a->gt);
    TrajectoryMetricsSettings s;
    s.align = a->align;
    s.max_dt_s = a->max_dt_s;
    s.rpe_delta = a->delta;
    s.success_trans_m = a->success_m;
    s.success_rot_deg = a->success_deg;
    const auto m = evaluateTrajectory(est, gt, s);
    auto j = nlohmann::json::parse(toJson(m));
    if (!a->map.empty() || !a->scans.empty()) {
      if (a->map.empty() || a->scans.empty()) throw InvalidInput("eval: --map and --scans go together");
      const auto cm = cli::runCloudMetrics(a->map, a->scans, est, a->overlap_radius_m, a->max_scans);
      j["overlap_ratio"] = cm.overlap_ratio;
      j["mean_deviation_m"] = cm.mean_deviation_m;
      j["cloud_metric_scans"] = cm.scans;
      j["overlap_radius_m"] = a->overlap_radius_m;
    }
    if (a->json) {
      std::cout << j.dump() << "\n";
      return;
    }
    std::cout << fmt::format("matched {} of {} estimate poses ({} ground truth){}\n", m.matched, m.est_count, m.gt_count,
                             m.aligned ? ", SE(3)-aligned" : "");
    std::cout << fmt::format("ATE  [m]   rmse {:.4f}  mean {:.4f}  median {:.4f}  max {:.4f}\n", m.ate_m.rmse, m.ate_m.mean,
                             m.ate_m.median, m.ate_m.max);
    std::cout << fmt::format("RPE  ({} frame{})  trans rmse {:.4f} m  rot rmse {:.4f} deg\n", a->delta, a->delta > 1 ? "s" : "",
                             m.rpe_trans_m.rmse, m.rpe_rot_deg.rmse);
    std::cout << fmt::format("heading rmse {:.4f} deg, rotation rmse {:.4f} deg\n", m.heading_deg.rmse, m.rotation_deg.rmse);
    std::cout << fmt::format("success rate {:.1f} % (<= {} m and <= {} deg)\n", 100.0 * m.success_rate, a->success_m,
                             a->success_deg);
    if (j.contains("overlap_ratio"))
      std::cout << fmt::format("overlap ratio {:.3f} (r = {} m), mean deviation {:.4f} m over {} scans\n",
                               j["overlap_ratio"].get<double>(), a->overlap_radius_m, j["mean_deviation_m"].get<double>(),
                               j["cloud_metric_scans"].get<int>());
  });
}
VDBLOC_REGISTER_COMMAND("eval", setup);

}  // namespace
