// Sensor rig (YAML, composition, inversion) and time synchronisation of two streams.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <random>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/fusion/sensor_rig.hpp"
#include "vdbloc/fusion/time_sync.hpp"

using namespace vdbloc;

namespace {
constexpr double kDeg = 3.14159265358979323846 / 180.0;
const char* kRig = R"(base_frame: base_link
sensors:
  - name: lidar
    type: lidar2d
    rate_hz: 40
    xyz: [0.13, 0.0, 0.23]
    rpy_deg: [0, 0, 0]
  - name: camera
    type: depth_camera
    rate_hz: 30
    xyz: [0.145, 0.0, 0.3]
    rpy_deg: [-90, 0, -90]
  - name: imu
    T_base_sensor: [0, -1, 0, 0.01,  1, 0, 0, 0.02,  0, 0, 1, 0.05,  0, 0, 0, 1]
)";
}  // namespace

TEST(FusionRig, YamlComposesAndInverts) {
  const SensorRig rig = SensorRig::fromYamlString(kRig, "rig.yaml");
  ASSERT_EQ(rig.sensors().size(), 3u);
  EXPECT_EQ(rig.baseFrame(), "base_link");
  EXPECT_DOUBLE_EQ(rig.sensor("lidar").rate_hz, 40.0);
  const Pose3 Tbl = rig.T_base("lidar"), Tbc = rig.T_base("camera");
  EXPECT_TRUE(Tbl.translation().isApprox(Eigen::Vector3d(0.13, 0, 0.23)));
  EXPECT_TRUE(Tbc.translation().isApprox(Eigen::Vector3d(0.145, 0, 0.3)));
  // optical frame: camera z (forward) is base x, camera x (right) is base -y, camera y (down) is base -z
  EXPECT_TRUE((Tbc.linear() * Eigen::Vector3d::UnitZ()).isApprox(Eigen::Vector3d::UnitX(), 1e-12));
  EXPECT_TRUE((Tbc.linear() * Eigen::Vector3d::UnitX()).isApprox(-Eigen::Vector3d::UnitY(), 1e-12));
  EXPECT_TRUE((Tbc.linear() * Eigen::Vector3d::UnitY()).isApprox(-Eigen::Vector3d::UnitZ(), 1e-12));
  // a point 2 m in front of the camera is 2.145 m ahead of the base, 0.3 m up; in the lidar frame
  // it is 2.015 m ahead and 0.07 m up
  const Eigen::Vector3d p_cam(0, 0, 2.0);
  EXPECT_TRUE((Tbc * p_cam).isApprox(Eigen::Vector3d(2.145, 0, 0.3), 1e-12));
  EXPECT_TRUE((rig.T("lidar", "camera") * p_cam).isApprox(Eigen::Vector3d(2.015, 0, 0.07), 1e-12));
  // T_a_b * T_b_a = I, T_a_b = T_a_c T_c_b, base frame name gives identity
  EXPECT_TRUE((rig.T("lidar", "camera") * rig.T("camera", "lidar")).isApprox(Pose3::Identity(), 1e-12));
  EXPECT_TRUE(rig.T("lidar", "camera").isApprox(rig.T("lidar", "imu") * rig.T("imu", "camera"), 1e-12));
  EXPECT_TRUE(rig.T("base_link", "camera").isApprox(Tbc));
  EXPECT_TRUE(rig.T_base("imu").translation().isApprox(Eigen::Vector3d(0.01, 0.02, 0.05)));
  EXPECT_NEAR(poseToXYZRPY(rig.T_base("imu"))(5), 90 * kDeg, 1e-12);
  // round trip through toYaml
  const SensorRig back = SensorRig::fromYamlString(rig.toYaml(), "back.yaml");
  for (const auto& s : rig.sensors()) EXPECT_TRUE(back.T_base(s.name).isApprox(s.T_base_sensor, 1e-12));
  EXPECT_TRUE(SensorRig::exampleRobot().T_base("camera").isApprox(Tbc, 1e-12));
}

TEST(FusionRig, BadYamlThrowsConfigErrorNamingFileAndKey) {
  auto expectKey = [](const std::string& yaml, const std::string& key) {
    try {
      SensorRig::fromYamlString(yaml, "bad_rig.yaml");
      ADD_FAILURE() << "no throw for " << key;
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find("bad_rig.yaml"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(key), std::string::npos) << e.what();
    }
  };
  expectKey("sensors:\n  - name: a\n    xyz: [1, 2]\n", "xyz");
  expectKey("sensors:\n  - name: a\n    colour: red\n", "colour");
  expectKey("frames: 1\nsensors: []\n", "frames");
  expectKey("sensors:\n  - name: a\n    T_base_sensor: [2,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]\n", "T_base_sensor");
  expectKey("sensors:\n  - name: a\n  - name: a\n", "sensors.a");
  expectKey("sensors:\n  - name: a\n    xyz: [0, 0, .nan]\n", "xyz");
  expectKey("sensors:\n  - name: a\n    xyz: [0, 0, 0]\n    T_base_sensor: [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]\n", "sensors.a");
  expectKey("sensors: [\n", "YAML");
  EXPECT_THROW(SensorRig::fromYaml("/nonexistent/rig.yaml"), IoError);
  EXPECT_THROW(SensorRig::fromYamlString(kRig).sensor("radar"), InvalidInput);
  EXPECT_THROW(rigidFromMatrix({1, 0, 0}), InvalidInput);
}

TEST(FusionRig, ExampleFileMatchesExampleRobot) {
  const SensorRig f = SensorRig::fromYaml(std::string(vdbloc::test::configuredSourceDir()) + "/docs/examples/robot_rig.yaml");
  const SensorRig r = SensorRig::exampleRobot();
  ASSERT_EQ(f.sensors().size(), r.sensors().size());
  for (const auto& s : r.sensors()) {
    EXPECT_TRUE(f.T_base(s.name).isApprox(s.T_base_sensor, 1e-12)) << s.name;
    EXPECT_EQ(f.sensor(s.name).rate_hz, s.rate_hz);
  }
}

TEST(FusionRig, ReadsTheSimDatasetRig) {
  const char* sim = R"(# vdbloc sim rig
base_frame: base
lidar_frame: lidar
sensor:
  name: vlp16
  rate_hz: 10
T_base_lidar:
  translation: [0.1, 0, 0.3]
  quaternion_xyzw: [0, 0, 0.70710678118654757, 0.70710678118654757]
  matrix_row_major: [0, -1, 0, 0.1, 1, 0, 0, 0, 0, 0, 1, 0.3, 0, 0, 0, 1]
)";
  const SensorRig r = SensorRig::fromYamlString(sim, "rig.yaml");
  EXPECT_EQ(r.baseFrame(), "base");
  ASSERT_EQ(r.sensors().size(), 1u);
  EXPECT_EQ(r.sensor("lidar").type, "vlp16");
  EXPECT_DOUBLE_EQ(r.sensor("lidar").rate_hz, 10.0);
  EXPECT_TRUE((r.T_base("lidar") * Eigen::Vector3d(1, 0, 0)).isApprox(Eigen::Vector3d(0.1, 1, 0.3), 1e-12));
  std::string quat_only = sim;
  quat_only = quat_only.substr(0, quat_only.find("  matrix_row_major"));
  EXPECT_TRUE(SensorRig::fromYamlString(quat_only, "q.yaml").T_base("lidar").isApprox(r.T_base("lidar"), 1e-9));
  EXPECT_THROW(SensorRig::fromYamlString("T_base_lidar:\n  translation: [0, 0]\n  quaternion_xyzw: [0, 0, 0, 1]\n", "bad.yaml"), ConfigError);
  EXPECT_THROW(SensorRig::fromYamlString("T_base_lidar:\n  translation: [0, 0, 0]\n  quaternion_xyzw: [0, 0, 0, 2]\n", "bad.yaml"), ConfigError);
}

TEST(FusionSync, PairsNearestWithinToleranceOneToOne) {
  // lidar at 40 Hz, camera at 30 Hz over 1 s: every camera frame has a lidar scan within 1/80 s
  std::vector<double> cam, lidar;
  for (int i = 0; i < 30; ++i) cam.push_back(i / 30.0);
  for (int i = 0; i < 40; ++i) lidar.push_back(i / 40.0 + 0.001);
  SyncStats st;
  const auto pairs = pairNearest(cam, lidar, SyncSettings{}, &st);
  EXPECT_EQ(st.paired, 30u);
  EXPECT_EQ(st.a_dropped, 0u);
  EXPECT_EQ(st.b_unused, 10u);
  EXPECT_LE(st.max_abs_dt_s, 0.0125);
  for (const auto& p : pairs) {
    EXPECT_NEAR(lidar[p.b] - cam[p.a], p.dt_s, 1e-15);
    // it is the nearest lidar stamp
    for (double t : lidar) EXPECT_GE(std::abs(t - cam[p.a]) + 1e-12, std::abs(p.dt_s));
  }
  // a gap in the lidar stream drops the camera frames inside it
  std::vector<double> gap;
  for (double t : lidar)
    if (t < 0.4 || t > 0.6) gap.push_back(t);
  pairNearest(cam, gap, SyncSettings{}, &st);
  EXPECT_EQ(st.a_dropped, 6u);  // camera frames 12/30 .. 17/30 (lidar 0.376 is 24 ms before 0.4)
  // one-to-one: two camera frames near one lidar scan get one pair
  SyncSettings s;
  s.tolerance_s = 0.02;
  auto p1 = pairNearest({0.0, 0.01}, {0.004}, s, &st);
  ASSERT_EQ(p1.size(), 1u);
  EXPECT_EQ(p1[0].a, 0u);
  s.one_to_one = false;
  EXPECT_EQ(pairNearest({0.0, 0.01}, {0.004}, s).size(), 2u);
}

TEST(FusionSync, BadStampsThrow) {
  EXPECT_THROW(pairNearest({0.0, 1.0}, {0.5, 0.2}), InvalidInput);
  EXPECT_THROW(pairNearest({std::nan("")}, {0.0}), InvalidInput);
  SyncSettings s;
  s.tolerance_s = -1;
  EXPECT_THROW(pairNearest({0.0}, {0.0}, s), InvalidInput);
  EXPECT_TRUE(pairNearest({}, {0.0}).empty());
  EXPECT_THROW(baseMotion(Trajectory{}, 0.0, 1.0), InvalidInput);
}

TEST(FusionSync, MotionCompensationByInterpolation) {
  // base drives at 1 m/s along x while yawing at 0.5 rad/s; a lidar point seen at t = 0.1 s and
  // expressed in the base frame at t = 0.125 s must land where the true motion puts it
  Trajectory traj;
  for (int i = 0; i <= 100; ++i) {
    const double t = 0.01 * i;
    traj.push_back(StampedPose{t, poseFromXYZRPY(t, 0, 0, 0, 0, 0.5 * t)});
  }
  const Pose3 Tbl = poseFromXYZRPY(0.13, 0, 0.23, 0, 0, 0);
  PointCloud c;
  c.push_back({2.f, 1.f, 0.f});
  const PointCloud b = toBaseAt(c, Tbl, traj, 0.1, 0.125);
  const Eigen::Vector3d expect =
      poseFromXYZRPY(0.125, 0, 0, 0, 0, 0.0625).inverse() * poseFromXYZRPY(0.1, 0, 0, 0, 0, 0.05) * Tbl * Eigen::Vector3d(2, 1, 0);
  EXPECT_NEAR((b.point(0).cast<double>() - expect).norm(), 0.0, 1e-5);
  EXPECT_EQ(b.frame_id, "base_link");
  EXPECT_TRUE(baseMotion(traj, 0.3, 0.3).isApprox(Pose3::Identity()));
}
