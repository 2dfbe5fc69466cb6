// Trajectory metrics against hand-computed cases.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>

#include "vdbloc/core/errors.hpp"
#include "vdbloc/eval/trajectory_metrics.hpp"

using namespace vdbloc;

namespace {
constexpr double kDeg = M_PI / 180.0;

Trajectory line(int n, double dt = 0.1) {
  Trajectory t;
  for (int i = 0; i < n; ++i) t.push_back({i * dt, poseFromXYZRPY(i * 0.5, 0, 0, 0, 0, 0)});
  return t;
}
}  // namespace

TEST(EvalTrajectory, IdenticalTrajectoriesHaveZeroError) {
  const auto gt = line(10);
  const auto m = evaluateTrajectory(gt, gt);
  EXPECT_EQ(m.matched, 10u);
  EXPECT_DOUBLE_EQ(m.ate_m.rmse, 0.0);
  EXPECT_DOUBLE_EQ(m.rpe_trans_m.rmse, 0.0);
  EXPECT_DOUBLE_EQ(m.heading_deg.rmse, 0.0);
  EXPECT_DOUBLE_EQ(m.success_rate, 1.0);
}

TEST(EvalTrajectory, HandComputedPositionErrors) {
  // Errors 0.1, 0.2, 0.3, 0.4 along y: mean 0.25, median 0.25, rmse sqrt(0.3/4), max 0.4.
  auto gt = line(4);
  Trajectory est = gt;
  for (int i = 0; i < 4; ++i) est[i].T.translation().y() += 0.1 * (i + 1);
  TrajectoryMetricsSettings s;
  s.success_trans_m = 0.25;
  const auto m = evaluateTrajectory(est, gt, s);
  EXPECT_NEAR(m.ate_m.mean, 0.25, 1e-12);
  EXPECT_NEAR(m.ate_m.median, 0.25, 1e-12);
  EXPECT_NEAR(m.ate_m.rmse, std::sqrt((0.01 + 0.04 + 0.09 + 0.16) / 4.0), 1e-12);
  EXPECT_NEAR(m.ate_m.max, 0.4, 1e-12);
  EXPECT_NEAR(m.ate_m.min, 0.1, 1e-12);
  EXPECT_NEAR(m.success_rate, 0.5, 1e-12);  // 0.1 and 0.2 pass 0.25 m
  // RPE: consecutive relative motions differ by 0.1 m in y every step.
  EXPECT_EQ(m.rpe_trans_m.count, 3u);
  EXPECT_NEAR(m.rpe_trans_m.rmse, 0.1, 1e-12);
  EXPECT_NEAR(m.rpe_rot_deg.rmse, 0.0, 1e-9);
}

TEST(EvalTrajectory, HeadingAndRotationErrors) {
  auto gt = line(3);
  Trajectory est = gt;
  // 3 deg yaw on pose 0, 1 deg roll on pose 1, yaw wrap-around case on pose 2.
  est[0].T.linear() = poseFromXYZRPY(0, 0, 0, 0, 0, 3 * kDeg).linear();
  est[1].T.linear() = poseFromXYZRPY(0, 0, 0, 1 * kDeg, 0, 0).linear();
  gt[2].T.linear() = poseFromXYZRPY(0, 0, 0, 0, 0, 179 * kDeg).linear();
  est[2].T.linear() = poseFromXYZRPY(0, 0, 0, 0, 0, -179 * kDeg).linear();
  TrajectoryMetricsSettings s;
  s.success_rot_deg = 2.5;
  const auto m = evaluateTrajectory(est, gt, s);
  // Headings: 3, 0, 2 deg.
  EXPECT_NEAR(m.heading_deg.rmse, std::sqrt((9.0 + 0.0 + 4.0) / 3.0), 1e-9);
  EXPECT_NEAR(m.rotation_deg.max, 3.0, 1e-9);
  EXPECT_NEAR(m.rotation_errors[1], 1.0, 1e-9);
  EXPECT_NEAR(m.rotation_errors[2], 2.0, 1e-9);
  EXPECT_NEAR(m.success_rate, 2.0 / 3.0, 1e-12);
}

TEST(EvalTrajectory, AssociationWithinToleranceOnly) {
  const auto gt = line(10, 0.1);
  Trajectory est;
  // Stamps jittered by 4 ms (inside 10 ms) and one far away (outside).
  for (int i = 0; i < 10; i += 2) est.push_back({gt[i].stamp + 0.004, gt[i].T});
  est.push_back({5.0, gt[0].T});
  const auto pairs = associateByStamp(est, gt, 0.01);
  ASSERT_EQ(pairs.size(), 5u);
  for (std::size_t k = 0; k < pairs.size(); ++k)
    EXPECT_TRUE(pairs[k].T_gt.isApprox(gt[2 * k].T)) << k;
  // Each ground-truth pose at most once: two estimates near the same stamp keep the closer one.
  Trajectory dup{{0.201, gt[2].T}, {0.2005, gt[2].T}};
  const auto p2 = associateByStamp(dup, gt, 0.01);
  ASSERT_EQ(p2.size(), 1u);
  EXPECT_DOUBLE_EQ(p2[0].stamp, 0.2005);
}

TEST(EvalTrajectory, UmeyamaRecoversKnownTransform) {
  auto gt = line(6);
  for (int i = 0; i < 6; ++i) gt[i].T.translation().y() = 0.3 * i * i;  // non-collinear
  gt[2].T.translation().z() = 0.7;
  const Pose3 T = poseFromXYZRPY(1.0, -2.0, 0.5, 0.1, -0.05, 0.7);
  Trajectory est = gt;
  for (auto& p : est) p.T = T * p.T;
  TrajectoryMetricsSettings s;
  s.align = true;
  const auto m = evaluateTrajectory(est, gt, s);
  EXPECT_LT(m.ate_m.max, 1e-9);
  EXPECT_TRUE(m.T_gt_est.isApprox(T.inverse(), 1e-9));
  // Without alignment the same input is off by the offset.
  s.align = false;
  EXPECT_GT(evaluateTrajectory(est, gt, s).ate_m.mean, 1.0);
}

TEST(EvalTrajectory, RpeDeltaSkipsFrames) {
  auto gt = line(7);
  Trajectory est = gt;
  for (int i = 0; i < 7; ++i) est[i].T.translation().x() += 0.05 * i;  // drift 0.05 m per frame
  TrajectoryMetricsSettings s;
  s.rpe_delta = 3;
  const auto m = evaluateTrajectory(est, gt, s);
  EXPECT_EQ(m.rpe_trans_m.count, 2u);  // (0,3), (3,6)
  EXPECT_NEAR(m.rpe_trans_m.rmse, 0.15, 1e-12);
}

TEST(EvalTrajectory, JsonHasContractKeys) {
  const auto gt = line(5);
  const auto j = nlohmann::json::parse(toJson(evaluateTrajectory(gt, gt)));
  for (const char* k : {"ate_rmse_m", "ate_mean_m", "ate_median_m", "ate_max_m", "rpe_trans_m", "rpe_rot_deg",
                        "heading_rmse_deg", "success_rate"})
    EXPECT_TRUE(j.contains(k)) << k;
}

TEST(EvalTrajectory, BadInputsThrow) {
  const auto gt = line(5);
  EXPECT_THROW(evaluateTrajectory({}, gt), InvalidInput);
  EXPECT_THROW(evaluateTrajectory(gt, {}), InvalidInput);
  Trajectory far = gt;
  for (auto& p : far) p.stamp += 100.0;
  EXPECT_THROW(evaluateTrajectory(far, gt), InvalidInput);
  TrajectoryMetricsSettings s;
  s.rpe_delta = 0;
  EXPECT_THROW(evaluateTrajectory(gt, gt, s), InvalidInput);
  // eval --success-m nan / -1 reported a 0 % success rate instead of an error
  s = TrajectoryMetricsSettings{};
  s.success_trans_m = std::nan("");
  EXPECT_THROW(evaluateTrajectory(gt, gt, s), InvalidInput);
  s = TrajectoryMetricsSettings{};
  s.success_rot_deg = -1;
  EXPECT_THROW(evaluateTrajectory(gt, gt, s), InvalidInput);
  Trajectory nan = gt;
  nan[1].stamp = std::nan("");
  EXPECT_THROW(associateByStamp(nan, gt, 0.01), InvalidInput);
  EXPECT_THROW(umeyamaAlignment({Eigen::Vector3d::Zero()}, {Eigen::Vector3d::Zero()}), InvalidInput);
}
