// Fused clouds in base_link from the simulated rig and registration-based merging per method.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/fusion/cloud_fusion.hpp"

using namespace vdbloc;

TEST(FusionCloud, CastRectanglesIsExact) {
  std::vector<PlaneRectangle> scene{PlaneRectangle{{2, 0, 0}, {0, 1, 0}, {0, 0, 1}}};  // x = 2 square
  EXPECT_NEAR(castRectangles(scene, Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitX(), 10), 2.0, 1e-12);
  const Eigen::Vector3d d = Eigen::Vector3d(2, 0.5, 0).normalized();
  EXPECT_NEAR(castRectangles(scene, Eigen::Vector3d::Zero(), d, 10), std::sqrt(4.25), 1e-12);
  EXPECT_LT(castRectangles(scene, Eigen::Vector3d::Zero(), Eigen::Vector3d(2, 1.5, 0).normalized(), 10), 0);  // misses the edge
  EXPECT_LT(castRectangles(scene, Eigen::Vector3d::Zero(), -Eigen::Vector3d::UnitX(), 10), 0);
  EXPECT_LT(castRectangles(scene, Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitX(), 1.5), 0);  // beyond max range
}

TEST(FusionCloud, SimulatedRigFusesIntoBaseLink) {
  const SensorRig rig = SensorRig::exampleRobot();
  FusionSimSettings s;
  s.duration_s = 1.0;
  s.camera_stride = 8;
  s.speed_mps = 0.0;  // standing still: lidar points stay at the mounting height exactly
  s.yaw_rate_rps = 0.0;
  s.lidar_noise_m = 0.0;
  const FusionSimResult r = simulateFusion(rig, s);
  ASSERT_GT(r.frames.size(), 20u);
  EXPECT_EQ(r.sync.paired, r.frames.size());
  EXPECT_EQ(r.sync.a_total + r.camera_lost, 31u);  // 30 Hz over [0, 1] s
  EXPECT_EQ(r.sync.b_total + r.lidar_lost, 41u);
  EXPECT_LE(r.sync.max_abs_dt_s, s.sync.tolerance_s);
  const FusedFrame& f = r.frames.front();
  EXPECT_EQ(f.cloud.frame_id, "base_link");
  ASSERT_EQ(f.cloud.size(), f.camera_points + f.lidar_points);
  ASSERT_GT(f.lidar_points, 500u);
  ASSERT_GT(f.camera_points, 1000u);
  // the lidar block comes last: at z = 0.23 m in base_link
  for (std::size_t i = f.camera_points; i < f.cloud.size(); ++i) ASSERT_NEAR(f.cloud.points[i].z(), 0.23f, 1e-4);
  // camera points: in the building (z between floor and ceiling in world), and each lies on a wall,
  // the floor or the ceiling (within the Kinect noise at <= 4.5 m)
  std::size_t on_surface = 0;
  for (std::size_t i = 0; i < f.camera_points; ++i) {
    const Eigen::Vector3d w = f.T_world_base * f.cloud.point(i).cast<double>();
    double best = 1e9;
    for (const auto& rect : r.scene) best = std::min(best, std::abs(rect.normal().dot(w - rect.center)));
    on_surface += best < 0.06;
  }
  EXPECT_GT(on_surface, f.camera_points * 99 / 100);
}

TEST(FusionCloud, RegistrationMergingImprovesOnTheGuess) {
  const SensorRig rig = SensorRig::exampleRobot();
  FusionSimSettings s;
  s.duration_s = 1.0;
  s.camera_stride = 4;
  const FusionSimResult r = simulateFusion(rig, s);
  ASSERT_GE(r.frames.size(), 2u);
  const FusedFrame& a = r.frames.front();
  const FusedFrame& b = r.frames.back();  // about 1 s later: 0.4 m ahead, 14 deg turned
  const Pose3 truth = a.T_world_base.inverse() * b.T_world_base;
  const Pose3 guess = truth * poseFromXYZRPY(0.07, 0.07, 0, 0, 0, 3 * 3.14159265358979 / 180);
  MergeSettings ms;
  ms.methods = {RegistrationMethod::Icp, RegistrationMethod::Gicp, RegistrationMethod::Ndt};
  MergeResult base;
  const auto res = mergeClouds(a.cloud, b.cloud, guess, ms, &truth, &base);
  ASSERT_EQ(res.size(), 3u);
  EXPECT_NEAR(base.translation_error_m, 0.099, 0.001);
  for (const auto& m : res) {
    SCOPED_TRACE(toString(m.method));
    EXPECT_GT(m.metrics.overlap_ratio, base.metrics.overlap_ratio + 0.1);
    EXPECT_LT(m.metrics.mean_deviation_m, base.metrics.mean_deviation_m);
    EXPECT_LT(m.translation_error_m, 0.06);
    EXPECT_LT(m.rotation_error_deg, 1.5);
    EXPECT_EQ(m.merged.size(), m.metrics.reference_points + m.metrics.other_points);
  }
  EXPECT_THROW(mergeClouds(PointCloud{}, b.cloud, guess), InvalidInput);
}

TEST(FusionCloud, BadInputAndCli) {
  SensorRig rig;  // no camera / lidar
  EXPECT_THROW(simulateFusion(rig), InvalidInput);
  FusionSimSettings s;
  s.camera_stride = 0;
  EXPECT_THROW(simulateFusion(SensorRig::exampleRobot(), s), InvalidInput);
  const std::string bad = vdbloc::test::cliPath() + " fuse --reference /nonexistent.pcd --source /nonexistent.pcd 2>/dev/null";
  EXPECT_NE(std::system(bad.c_str()), 0);
  const std::string bad2 = vdbloc::test::cliPath() + " fuse --methods sift 2>/dev/null";
  EXPECT_NE(std::system(bad2.c_str()), 0);
  // fuse --gap 1e9 simulated 1e9 s (no end); --gap nan|-1 and --max-corr 0|nan exited 0
  s = FusionSimSettings{};
  s.duration_s = 1e9;
  EXPECT_THROW(simulateFusion(SensorRig::exampleRobot(), s), InvalidInput);
  for (const char* args : {" fuse --methods icp --gap nan", " fuse --methods icp --gap -1", " fuse --methods icp --max-corr 0",
                           " fuse --methods icp --max-corr nan"}) {
    const std::string cmd = vdbloc::test::cliPath() + args + " >/dev/null 2>&1";
    const int st = std::system(cmd.c_str());
    EXPECT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 1) << args;
  }
}

TEST(FusionCloud, RealRoomScansMergeWithGicp) {
  VDBLOC_REQUIRE_DATA("room_scans/room_scan1.pcd");
  const auto d = vdbloc::test::dataDir() / "room_scans";
  const std::string cmd = vdbloc::test::cliPath() + " fuse --reference " + (d / "room_scan1.pcd").string() + " --source " +
                          (d / "room_scan2.pcd").string() +
                          " --guess 1.79387,0.720047,0,0,0,0.6931 --voxel 0.2 --radius 0.3 --max-corr 1.0 --methods gicp --json > " +
                          (vdbloc::test::scratchDir("fuse_cli") / "out.json").string();
  EXPECT_EQ(std::system(cmd.c_str()), 0);
}
