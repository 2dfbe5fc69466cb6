// `vdbloc eval EST GT --json`: the command-line contract (keys, values against the library).
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>

#include "test_support.hpp"
#include "vdbloc/eval/trajectory_metrics.hpp"

using namespace vdbloc;

TEST(EvalCli, JsonContract) {
  const auto dir = test::scratchDir("eval_cli");
  Trajectory gt, est;
  for (int i = 0; i < 20; ++i) {
    gt.push_back({1.0 + 0.1 * i, poseFromXYZRPY(0.3 * i, 0.1 * i, 0, 0, 0, 0.02 * i)});
    est.push_back({1.0 + 0.1 * i, poseFromXYZRPY(0.3 * i + 0.01 * (i % 4), 0.1 * i, 0.02, 0, 0, 0.02 * i + 0.01)});
  }
  auto write = [](const std::string& p, const Trajectory& t) {
    std::ofstream f(p);
    f.precision(12);
    for (const auto& s : t) {
      const Eigen::Quaterniond q(s.T.rotation());
      f << s.stamp << ' ' << s.T.translation().transpose() << ' ' << q.x() << ' ' << q.y() << ' ' << q.z() << ' ' << q.w() << '\n';
    }
  };
  const auto ep = (dir / "est.tum").string(), gp = (dir / "gt.tum").string(), op = (dir / "out.json").string();
  write(ep, est);
  write(gp, gt);
  const int rc = std::system((test::cliPath() + " eval " + ep + " " + gp + " --json > " + op).c_str());
  ASSERT_TRUE(WIFEXITED(rc) && WEXITSTATUS(rc) == 0);
  std::ifstream f(op);
  const auto j = nlohmann::json::parse(f);
  for (const char* k : {"ate_rmse_m", "ate_mean_m", "ate_median_m", "ate_max_m", "rpe_trans_m", "rpe_rot_deg",
                        "heading_rmse_deg", "success_rate"})
    ASSERT_TRUE(j.contains(k)) << k;
  const auto m = evaluateTrajectory(est, gt);
  EXPECT_NEAR(j["ate_rmse_m"].get<double>(), m.ate_m.rmse, 1e-6);
  EXPECT_NEAR(j["heading_rmse_deg"].get<double>(), m.heading_deg.rmse, 1e-4);
  EXPECT_NEAR(j["success_rate"].get<double>(), 1.0, 1e-12);
  EXPECT_FALSE(j["aligned"].get<bool>());
}
