// Cross-check of ATE / RPE against the evo package (PyPI), called through Python.
// Skips with a message when evo is not importable (tools/test.sh installs it, so CI runs it).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>

#include "test_support.hpp"
#include "vdbloc/eval/trajectory_metrics.hpp"

using namespace vdbloc;

namespace {

std::string python() {
  if (const char* e = std::getenv("VDBLOC_PYTHON")) return e;
  return "python3";
}

std::string run(const std::string& cmd, int& rc) {
  std::string out;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) {
    rc = -1;
    return out;
  }
  char buf[4096];
  std::size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
  rc = ::pclose(p);
  return out;
}

void writeTum(const std::string& path, const Trajectory& t) {
  std::ofstream f(path);
  f.precision(12);
  for (const auto& p : t) {
    const Eigen::Quaterniond q(p.T.rotation());
    f << p.stamp << ' ' << p.T.translation().x() << ' ' << p.T.translation().y() << ' ' << p.T.translation().z()
      << ' ' << q.x() << ' ' << q.y() << ' ' << q.z() << ' ' << q.w() << '\n';
  }
}

const char* kEvoScript = R"PY(
import copy, json, sys
from evo.tools import file_interface
from evo.core import sync, metrics
ref = file_interface.read_tum_trajectory_file(sys.argv[1])
est = file_interface.read_tum_trajectory_file(sys.argv[2])
ref, est = sync.associate_trajectories(ref, est, max_diff=0.01)
out = {"matched": len(ref.timestamps)}
for name, align in (("raw", False), ("aligned", True)):
    e = copy.deepcopy(est)
    if align:
        e.align(ref, correct_scale=False)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, e))
    out[name] = ape.get_all_statistics()
for name, rel in (("rpe_t", metrics.PoseRelation.translation_part), ("rpe_r", metrics.PoseRelation.rotation_angle_deg)):
    rpe = metrics.RPE(rel, delta=1, delta_unit=metrics.Unit.frames, all_pairs=False)
    rpe.process_data((ref, est))
    out[name] = rpe.get_all_statistics()
print(json.dumps(out))
)PY";

}  // namespace

TEST(EvalEvo, AteAndRpeMatchEvo) {
  int rc = 0;
  run(python() + " -c 'import evo, numpy' 2>/dev/null", rc);
  if (rc != 0) GTEST_SKIP() << "evo is not importable by '" << python() << "' (pip install evo); skipping cross-check";

  // A curved ground-truth path; the estimate is offset, rotated and noisy, stamps jittered by 3 ms.
  std::mt19937 rng(7);
  std::normal_distribution<double> n(0.0, 0.05), na(0.0, 0.01);
  Trajectory gt, est;
  const Pose3 offset = poseFromXYZRPY(0.4, -0.3, 0.1, 0.01, -0.02, 0.15);
  for (int i = 0; i < 60; ++i) {
    const double t = 100.0 + 0.1 * i, a = 0.05 * i;
    const Pose3 g = poseFromXYZRPY(5.0 * std::sin(a), 3.0 * (1 - std::cos(a)), 0.2 * std::sin(2 * a), 0.02 * std::sin(a),
                                   0.01 * i * 0.1, a);
    gt.push_back({t, g});
    const Pose3 noise = poseFromXYZRPY(n(rng), n(rng), n(rng), na(rng), na(rng), na(rng));
    est.push_back({t + 0.003 * ((i % 3) - 1), offset * g * noise});
  }
  const auto dir = test::scratchDir("evo");
  const auto gtp = (dir / "gt.tum").string(), estp = (dir / "est.tum").string(), py = (dir / "evo_check.py").string();
  writeTum(gtp, gt);
  writeTum(estp, est);
  std::ofstream(py) << kEvoScript;
  const std::string out = run(python() + " " + py + " " + gtp + " " + estp, rc);
  ASSERT_EQ(rc, 0) << "evo script failed: " << out;
  const auto j = nlohmann::json::parse(out);

  // Re-read what was written (same rounding as evo sees) by evaluating the in-memory data: the text
  // has 12 significant digits, far below the tolerance.
  constexpr double kTol = 1e-6;  // metres / degrees: both sides compute in double from 12-digit text
  TrajectoryMetricsSettings s;
  const auto raw = evaluateTrajectory(est, gt, s);
  EXPECT_EQ(raw.matched, j["matched"].get<std::size_t>());
  EXPECT_NEAR(raw.ate_m.rmse, j["raw"]["rmse"].get<double>(), kTol);
  EXPECT_NEAR(raw.ate_m.mean, j["raw"]["mean"].get<double>(), kTol);
  EXPECT_NEAR(raw.ate_m.median, j["raw"]["median"].get<double>(), kTol);
  EXPECT_NEAR(raw.ate_m.max, j["raw"]["max"].get<double>(), kTol);
  EXPECT_NEAR(raw.ate_m.std, j["raw"]["std"].get<double>(), kTol);
  EXPECT_NEAR(raw.rpe_trans_m.rmse, j["rpe_t"]["rmse"].get<double>(), kTol);
  EXPECT_NEAR(raw.rpe_rot_deg.rmse, j["rpe_r"]["rmse"].get<double>(), 1e-5);
  s.align = true;
  const auto al = evaluateTrajectory(est, gt, s);
  EXPECT_NEAR(al.ate_m.rmse, j["aligned"]["rmse"].get<double>(), kTol);
  EXPECT_NEAR(al.ate_m.max, j["aligned"]["max"].get<double>(), kTol);
  EXPECT_LT(al.ate_m.rmse, raw.ate_m.rmse);  // alignment removes the constant offset
}
