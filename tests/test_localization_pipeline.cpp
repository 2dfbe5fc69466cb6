// Localizer on a small simulated dataset (analytic room, exact ray casting): tracking accuracy,
// gating and recovery on injected failures (odometry jumps, kidnapped robot), bad inputs.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "localization_scene.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/eval/trajectory_metrics.hpp"
#include "vdbloc/localization/localizer.hpp"
#include "vdbloc/map/level_set_map.hpp"

using namespace vdbloc;

namespace {

constexpr double kDeg = M_PI / 180.0;
constexpr int kScans = 30;
/// Tracking accuracy stated for this scene: exact geometry, 1 cm range noise, 10 cm map sampling.
constexpr double kAteTarget_m = 0.05;

struct Fixture {
  test::RoomScene scene;
  SensorModel sensor = SensorModel::preset("vlp16");
  std::shared_ptr<const LocalizationMap> map;
  std::vector<Pose3> gt;
  std::vector<PointCloud> scans;
  std::vector<Pose3> odom;  // drifting odometry (T_odom_lidar), starts at gt[0]

  Fixture() {
    map = std::make_shared<LocalizationMap>(LocalizationMap::fromPoints(scene.mapCloud(0.1), true, 0.1));
    std::mt19937 rng(42);
    for (int k = 0; k < kScans; ++k) gt.push_back(test::roomPath(double(k) / (kScans - 1)));
    for (int k = 0; k < kScans; ++k) {
      scans.push_back(scene.scan(sensor, gt[std::size_t(k)], rng));
      scans.back().stamp = 0.1 * k;
    }
    odom = drifting(gt);
  }

  /// Odometry with 3 % scale error and 0.5 deg/m yaw drift, starting at the true first pose.
  static std::vector<Pose3> drifting(const std::vector<Pose3>& truth) {
    std::vector<Pose3> o{truth[0]};
    for (std::size_t k = 1; k < truth.size(); ++k) {
      Pose3 d = truth[k - 1].inverse() * truth[k];
      const double dist = d.translation().norm();
      d.translation() *= 1.03;
      d.linear() = Eigen::AngleAxisd(0.5 * kDeg * dist, Eigen::Vector3d::UnitZ()).toRotationMatrix() * d.linear();
      o.push_back(o.back() * d);
    }
    return o;
  }
};

const Fixture& fx() {
  static const Fixture f;
  return f;
}

double ate(const std::vector<LocalizationResult>& res, const std::vector<Pose3>& gt) {
  Trajectory e, g;
  for (std::size_t k = 0; k < res.size(); ++k) {
    e.push_back({res[k].stamp, res[k].T_world_lidar});
    g.push_back({res[k].stamp, gt[k]});
  }
  return evaluateTrajectory(e, g).ate_m.rmse;
}

double posErr(const LocalizationResult& r, const Pose3& gt) { return (r.T_world_lidar.translation() - gt.translation()).norm(); }

}  // namespace

TEST(LocalizationPipeline, TracksWithDefaultConfig) {
  const auto& f = fx();
  Localizer loc(f.map, f.sensor);
  loc.setInitialPose(f.odom[0]);
  std::vector<LocalizationResult> res;
  for (int k = 0; k < kScans; ++k) res.push_back(loc.process(f.scans[std::size_t(k)], f.odom[std::size_t(k)]));
  int ok = 0;
  for (const auto& r : res) ok += r.status == LocalizationStatus::Ok;
  EXPECT_EQ(ok, kScans);
  const double e = ate(res, f.gt);
  EXPECT_LT(e, kAteTarget_m);
  // Odometry alone drifts well beyond that (the test can fail).
  std::vector<LocalizationResult> odo(res);
  for (int k = 0; k < kScans; ++k) odo[std::size_t(k)].T_world_lidar = f.odom[std::size_t(k)];
  EXPECT_GT(ate(odo, f.gt), 2 * kAteTarget_m);
  for (const auto& r : res) {
    EXPECT_GT(r.submap_points, 100u);
    EXPECT_TRUE(r.milliseconds.count("register"));
  }
}

TEST(LocalizationPipeline, RadiusSubmapConstantVelocity) {
  const auto& f = fx();
  LocalizerConfig c;
  c.submap = SubmapMode::Radius;
  Localizer loc(f.map, f.sensor, c);
  loc.setInitialPose(f.gt[0]);
  std::vector<LocalizationResult> res;
  for (int k = 0; k < kScans; ++k) res.push_back(loc.process(f.scans[std::size_t(k)]));  // no odometry
  EXPECT_LT(ate(res, f.gt), kAteTarget_m);
}

// Turning in place past submap_refresh_deg re-extracts a raycast submap (what the sensor sees
// changed) but not a radius crop (it depends only on the position).
TEST(LocalizationPipeline, TurningInPlaceRefreshesRaycastButNotRadiusSubmaps) {
  const auto& f = fx();
  std::mt19937 rng(7);
  std::vector<Pose3> turn;
  std::vector<PointCloud> scans;
  for (int k = 0; k < 4; ++k) {
    Pose3 T = f.gt[0];
    T.linear() = Eigen::AngleAxisd(20.0 * kDeg * k, Eigen::Vector3d::UnitZ()).toRotationMatrix() * T.linear();
    turn.push_back(T);
    scans.push_back(f.scene.scan(f.sensor, T, rng));
    scans.back().stamp = 0.1 * k;
  }
  for (SubmapMode mode : {SubmapMode::Raycast, SubmapMode::Radius}) {
    LocalizerConfig c;
    c.submap = mode;
    Localizer loc(f.map, f.sensor, c);
    loc.setInitialPose(turn[0]);
    int refreshes = 0;
    for (int k = 0; k < 4; ++k) {
      const LocalizationResult r = loc.process(scans[std::size_t(k)], turn[std::size_t(k)]);
      EXPECT_EQ(r.status, LocalizationStatus::Ok);
      EXPECT_LT(posErr(r, turn[std::size_t(k)]), kAteTarget_m);
      refreshes += r.milliseconds.count("submap_extract") ? 1 : 0;
    }
    if (mode == SubmapMode::Raycast) EXPECT_EQ(refreshes, 4) << "raycast: every 20 deg turn re-extracts";
    else EXPECT_EQ(refreshes, 1) << "radius: only the first scan extracts";
  }
}

TEST(LocalizationPipeline, PerturbedInitialPoseConverges) {
  const auto& f = fx();
  Localizer loc(f.map, f.sensor);
  loc.setInitialPose(f.gt[0] * poseFromXYZRPY(0.4, -0.3, 0.05, 0.0, 0.0, 4 * kDeg));
  const auto r = loc.process(f.scans[0]);
  EXPECT_EQ(r.status, LocalizationStatus::Ok);
  EXPECT_LT(posErr(r, f.gt[0]), 0.05);
}

TEST(LocalizationPipeline, DetectsAndRecoversOdometryJumps) {
  const auto& f = fx();
  // Odometry jumps (1.5 m sideways and 12 deg) at three scans; the jump persists in the odometry.
  std::vector<Pose3> odom = f.odom;
  const std::vector<int> jumps{7, 15, 23};
  for (int j : jumps)
    for (int k = j; k < kScans; ++k)
      odom[std::size_t(k)] = odom[std::size_t(k)] * poseFromXYZRPY(0.0, 1.5, 0.0, 0.0, 0.0, 12 * kDeg);
  LocalizerConfig c;
  c.max_consecutive_rejections = 1;
  Localizer loc(f.map, f.sensor, c);
  loc.setInitialPose(odom[0]);
  std::vector<LocalizationResult> res;
  for (int k = 0; k < kScans; ++k) res.push_back(loc.process(f.scans[std::size_t(k)], odom[std::size_t(k)]));
  int detected = 0;
  for (int j : jumps) {
    const auto& r = res[std::size_t(j)];
    // Detected: the jumped prediction is not published as a good match.
    if (r.status != LocalizationStatus::Ok) ++detected;
    EXPECT_TRUE(r.gate_flags != kGateNone) << "scan " << j;
    // Recovered by the next scan at the latest.
    EXPECT_LT(std::min(posErr(res[std::size_t(j)], f.gt[std::size_t(j)]), posErr(res[std::size_t(j + 1)], f.gt[std::size_t(j + 1)])),
              0.1)
        << "scan " << j;
  }
  EXPECT_EQ(detected, int(jumps.size()));
  for (int k = kScans - 4; k < kScans; ++k) EXPECT_LT(posErr(res[std::size_t(k)], f.gt[std::size_t(k)]), 0.1) << k;
}

TEST(LocalizationPipeline, KidnappedRobotIsDetectedAndRelocalized) {
  const auto& f = fx();
  // From scan 12 on, the robot is carried 8 scans ahead (~3.9 m, new heading): the scans come from
  // there while the odometry continues smoothly from where it was.
  const int kid = 12, skip = 8;
  std::vector<Pose3> truth;
  std::vector<const PointCloud*> scans;
  std::vector<Pose3> odom;
  for (int k = 0; k + skip < kScans; ++k) {
    const int src = k < kid ? k : k + skip;
    truth.push_back(f.gt[std::size_t(src)]);
    scans.push_back(&f.scans[std::size_t(src)]);
    odom.push_back(f.odom[std::size_t(k)]);
  }
  Localizer loc(f.map, f.sensor);
  loc.setInitialPose(odom[0]);
  std::vector<LocalizationResult> res;
  for (std::size_t k = 0; k < scans.size(); ++k) {
    PointCloud s = *scans[k];
    s.stamp = 0.1 * double(k);
    res.push_back(loc.process(s, odom[k]));
    if (std::getenv("VDBLOC_TEST_VERBOSE"))
      std::printf("kidnap %zu %s %s cand %d map %.2f ref %.3f err %.3f\n", k, toString(res.back().status),
                  gateFlagsToString(res.back().gate_flags).c_str(), res.back().candidates_scored, res.back().map_inlier_ratio, res.back().fit_reference,
                  posErr(res.back(), truth[k]));
  }
  EXPECT_NE(res[kid].status, LocalizationStatus::Ok);
  bool recovered = false;
  for (std::size_t k = kid; k < res.size(); ++k) recovered |= res[k].status == LocalizationStatus::Recovered;
  EXPECT_TRUE(recovered);
  for (std::size_t k = res.size() - 3; k < res.size(); ++k) EXPECT_LT(posErr(res[k], truth[k]), 0.1) << k;
}

TEST(LocalizationPipeline, FitDropCatchesAKidnapThePermissiveGatePasses) {
  const auto& f = fx();
  // A kidnapping as above, with an absolute gate so permissive (30 % map-fit inliers, no jump
  // limit) that the match at the kidnapped scan passes it: only the consistency check against the
  // recent accepted fits (fit_drop_margin) can flag it.
  const int kid = 12, skip = 8;
  auto run = [&](double fit_drop_margin, std::vector<Pose3>* truth, int last) {
    LocalizerConfig c;
    c.min_inlier_ratio = 0.3;
    c.max_rmse_m = 0.2;
    c.max_jump_m = 100.0;
    c.max_jump_deg = 180.0;
    c.fit_drop_margin = fit_drop_margin;
    Localizer loc(f.map, f.sensor, c);
    std::vector<LocalizationResult> res;
    truth->clear();
    for (int k = 0; k + skip < kScans && k <= last; ++k) {
      const int src = k < kid ? k : k + skip;
      truth->push_back(f.gt[std::size_t(src)]);
      if (k == 0) loc.setInitialPose(f.odom[0]);
      PointCloud s = f.scans[std::size_t(src)];
      s.stamp = 0.1 * double(k);
      res.push_back(loc.process(s, f.odom[std::size_t(k)]));
      if (std::getenv("VDBLOC_TEST_VERBOSE"))
        std::printf("fitdrop %.2f %d %s %s map %.2f ref %.3f err %.3f\n", fit_drop_margin, k, toString(res.back().status),
                    gateFlagsToString(res.back().gate_flags).c_str(), res.back().map_inlier_ratio, res.back().fit_reference,
                    posErr(res.back(), truth->back()));
    }
    return res;
  };
  std::vector<Pose3> truth;
  // Without the check the look-alike match passes: the failure goes unnoticed (the test can fail).
  const auto off = run(0.0, &truth, kid);
  ASSERT_EQ(off[kid].status, LocalizationStatus::Ok);
  EXPECT_GT(posErr(off[kid], truth[kid]), 1.0);
  EXPECT_LT(off[kid].map_inlier_ratio, 0.9);  // it fits clearly worse than tracking did (~1.0)
  // With it: flagged at the kidnapped scan, re-localized there or soon after, and the recovery is
  // confirmed by the following scans (status recovered while they confirm it, then ok).
  const auto on = run(LocalizerConfig{}.fit_drop_margin, &truth, kScans);
  EXPECT_NE(on[kid].status, LocalizationStatus::Ok);
  EXPECT_TRUE(on[kid].gate_flags & kGateFitDrop) << gateFlagsToString(on[kid].gate_flags);
  EXPECT_TRUE(on[kid].relocalized);  // checked against alternatives at once, not after 2 rejections
  EXPECT_GT(on[kid].fit_reference, 0.95);
  int first_recovered = -1;
  for (std::size_t k = kid; k < on.size() && first_recovered < 0; ++k)
    if (on[k].status == LocalizationStatus::Recovered) first_recovered = int(k);
  ASSERT_GE(first_recovered, kid);
  EXPECT_LE(first_recovered, kid + 3);
  const int confirm = LocalizerConfig{}.recovery_confirm_scans;
  for (int k = first_recovered; k <= first_recovered + confirm && k < int(on.size()); ++k) {
    EXPECT_EQ(on[std::size_t(k)].status, LocalizationStatus::Recovered) << k;
    EXPECT_LT(posErr(on[std::size_t(k)], truth[std::size_t(k)]), 0.1) << k;
  }
  if (first_recovered + confirm + 1 < int(on.size())) {
    EXPECT_EQ(on[std::size_t(first_recovered + confirm + 1)].status, LocalizationStatus::Ok);
  }
  for (std::size_t k = on.size() - 3; k < on.size(); ++k) EXPECT_LT(posErr(on[k], truth[k]), 0.1) << k;
}

TEST(LocalizationPipeline, ScoresTruePoseHighest) {
  const auto& f = fx();
  Localizer loc(f.map, f.sensor);
  const Pose3 T = f.gt[10];
  std::vector<Pose3> cands{T, T * poseFromXYZRPY(1.0, 0, 0, 0, 0, 0), T * poseFromXYZRPY(0, 0.8, 0, 0, 0, 0),
                           T * poseFromXYZRPY(0, 0, 0, 0, 0, 20 * kDeg)};
  const auto s = loc.scoreCandidates(f.scans[10], cands);
  ASSERT_EQ(s.size(), cands.size());
  EXPECT_GT(s[0], 0.7);  // 1 cm range noise, 10 cm map sampling: most rays agree within 0.3 m
  for (std::size_t i = 1; i < s.size(); ++i) EXPECT_LT(s[i], s[0] - 0.2) << i;
}

TEST(LocalizationPipeline, GlobalInitializationFindsThePose) {
  const auto& f = fx();
  LocalizerConfig c;
  c.global_search = true;
  c.global_search_z_m = 0.7;
  Localizer loc(f.map, f.sensor, c);
  const auto T = loc.globalInitialize(f.scans[5]);
  ASSERT_TRUE(T.has_value());
  EXPECT_LT((T->translation() - f.gt[5].translation()).norm(), 0.1);
  EXPECT_TRUE(loc.initialized());
}

TEST(LocalizationPipeline, EmptyAndNaNScansAreNotErrors) {
  const auto& f = fx();
  Localizer loc(f.map, f.sensor);
  loc.setInitialPose(f.gt[0]);
  PointCloud empty;
  empty.stamp = 0.0;
  const auto r0 = loc.process(empty);
  EXPECT_EQ(r0.status, LocalizationStatus::Rejected);
  EXPECT_TRUE(r0.gate_flags & kGateTooFewPoints);
  EXPECT_TRUE(r0.T_world_lidar.isApprox(f.gt[0]));
  PointCloud withNan = f.scans[1];
  withNan.stamp = 0.1;
  withNan.points[3] = Eigen::Vector4f(std::nanf(""), 0, 0, 1);
  const auto r1 = loc.process(withNan, std::nullopt);
  EXPECT_EQ(r1.status, LocalizationStatus::Ok);
  EXPECT_LT(posErr(r1, f.gt[1]), 0.1);
}

TEST(LocalizationPipeline, BadInputsThrow) {
  const auto& f = fx();
  Localizer loc(f.map, f.sensor);
  EXPECT_THROW(loc.process(f.scans[0]), InvalidInput);  // not initialised
  EXPECT_THROW(loc.setInitialPose(poseFromXYZRPY(std::nan(""), 0, 0, 0, 0, 0)), InvalidInput);
  auto empty = std::make_shared<LocalizationMap>();
  EXPECT_THROW(Localizer(empty, f.sensor), InvalidInput);
  auto no_ls = std::make_shared<LocalizationMap>(LocalizationMap::fromPoints(f.scene.mapCloud(0.5), false));
  EXPECT_THROW(Localizer(no_ls, f.sensor), InvalidInput);  // raycast submap needs the level set
  LocalizerConfig c;
  c.submap = SubmapMode::Radius;
  EXPECT_NO_THROW(Localizer(no_ls, f.sensor, c));
  EXPECT_THROW(LocalizationMap::load("/nonexistent/map.pcd"), IoError);
}
