// Depth image to point cloud (libpng reader, intrinsics, scale, range limits), real TUM frame.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/fusion/depth_camera.hpp"

using namespace vdbloc;

TEST(FusionDepth, SyntheticImageBackProjectsExactly) {
  CameraIntrinsics K;
  K.width = 8;
  K.height = 6;
  K.fx = 10;
  K.fy = 12;
  K.cx = 3.5;
  K.cy = 2.5;
  DepthImage img;
  img.width = 8;
  img.height = 6;
  img.data.assign(48, 0);
  img.data[0] = 5000;        // (0,0) at 1 m
  img.data[2 * 8 + 5] = 10000;  // (5,2) at 2 m
  img.data[5 * 8 + 7] = 1000;   // 0.2 m: too near
  img.data[1 * 8 + 1] = 30000;  // 6 m: too far
  const auto dir = vdbloc::test::scratchDir("depth");
  const std::string p = (dir / "d.png").string();
  writeDepthPng(p, img);
  const DepthImage back = readDepthPng(p);
  ASSERT_EQ(back.data, img.data);
  DepthToCloudStats st;
  const PointCloud c = depthToCloud(back, K, DepthToCloudSettings{}, &st);
  ASSERT_EQ(c.size(), 2u);
  EXPECT_EQ(st.no_return, 44u);
  EXPECT_EQ(st.too_near, 1u);
  EXPECT_EQ(st.too_far, 1u);
  EXPECT_NEAR(c.points[0].x(), (0 - 3.5) * 1.0 / 10, 1e-6);
  EXPECT_NEAR(c.points[0].y(), (0 - 2.5) * 1.0 / 12, 1e-6);
  EXPECT_NEAR(c.points[0].z(), 1.0, 1e-6);
  EXPECT_NEAR(c.points[1].x(), (5 - 3.5) * 2.0 / 10, 1e-6);
  EXPECT_NEAR(c.points[1].y(), (2 - 2.5) * 2.0 / 12, 1e-6);
  EXPECT_NEAR(c.points[1].z(), 2.0, 1e-6);
  DepthToCloudSettings s;
  s.depth_scale = 1000;  // the same raw values in millimetres: 5 m, 10 m (too far), 1 m, 30 m
  s.max_depth_m = 12;
  EXPECT_EQ(depthToCloud(back, K, s).size(), 3u);
}

TEST(FusionDepth, RealTumFrame) {
  VDBLOC_REQUIRE_DATA("rgbd/TUM_depth.png");
  const auto d = vdbloc::test::dataDir() / "rgbd";
  const DepthImage img = readDepthPng((d / "TUM_depth.png").string());
  EXPECT_EQ(img.width, 640);
  EXPECT_EQ(img.height, 480);
  // the JSON next to it holds Open3D's PrimeSense defaults (525, 319.5, 239.5), not the fr1 values
  const CameraIntrinsics Kj = CameraIntrinsics::fromFile((d / "camera_primesense.json").string());
  EXPECT_DOUBLE_EQ(Kj.fx, 525.0);
  EXPECT_DOUBLE_EQ(Kj.cy, 239.5);
  const CameraIntrinsics K = CameraIntrinsics::tumFreiburg1();
  DepthToCloudStats st;
  const PointCloud c = depthToCloud(img, K, DepthToCloudSettings{}, &st);
  EXPECT_EQ(st.pixels, 640u * 480u);
  EXPECT_EQ(st.valid + st.no_return + st.too_near + st.too_far, st.pixels);
  EXPECT_EQ(st.valid, 244655u);  // regression value of this frame with the Kinect limits 0.5-4.5 m
  EXPECT_GE(st.min_depth_m, 0.5);
  EXPECT_LE(st.max_depth_m, 4.5);
  EXPECT_NEAR(st.median_depth_m, 2.4, 0.05);
  // every point projects back onto an integer pixel with its raw depth
  for (std::size_t i = 0; i < c.size(); i += 997) {
    const Eigen::Vector3f p = c.point(i);
    const double u = K.fx * p.x() / p.z() + K.cx, v = K.fy * p.y() / p.z() + K.cy;
    ASSERT_NEAR(u, std::round(u), 1e-3);
    ASSERT_NEAR(v, std::round(v), 1e-3);
    EXPECT_NEAR(p.z(), img.at(static_cast<int>(std::lround(u)), static_cast<int>(std::lround(v))) / 5000.0, 1e-6);
  }
  DepthToCloudSettings s;
  s.stride = 2;
  EXPECT_LT(depthToCloud(img, K, s).size(), c.size() / 3);
  // CLI
  const auto out = vdbloc::test::scratchDir("depth_cli") / "tum.pcd";
  const std::string cmd = vdbloc::test::cliPath() + " depth2cloud " + (d / "TUM_depth.png").string() + " --intrinsics " +
                          (d / "camera_primesense.json").string() + " --scale 5000 -o " + out.string() + " > /dev/null";
  EXPECT_EQ(std::system(cmd.c_str()), 0);
  EXPECT_TRUE(std::filesystem::exists(out));
}

TEST(FusionDepth, BadInputThrows) {
  const auto dir = vdbloc::test::scratchDir("depth_bad");
  EXPECT_THROW(readDepthPng((dir / "missing.png").string()), IoError);
  const std::string txt = (dir / "not.png").string();
  std::ofstream(txt) << "hello";
  EXPECT_THROW(readDepthPng(txt), IoError);
  // truncated PNG
  DepthImage img;
  img.width = 64;
  img.height = 64;
  img.data.assign(64 * 64, 0);
  for (std::size_t i = 0; i < img.data.size(); ++i) img.data[i] = static_cast<std::uint16_t>(i * 7919u);
  const std::string good = (dir / "good.png").string(), cut = (dir / "cut.png").string();
  writeDepthPng(good, img);
  {
    std::ifstream f(good, std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    std::ofstream(cut, std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  }
  try {
    readDepthPng(cut);
    FAIL() << "no throw";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("cut.png"), std::string::npos);
  }
  // 8-bit colour image is not a depth image
  if (std::filesystem::exists(vdbloc::test::dataDir() / "rgbd/TUM_color.png")) {
    EXPECT_THROW(readDepthPng((vdbloc::test::dataDir() / "rgbd/TUM_color.png").string()), IoError);
  }
  CameraIntrinsics K;  // 640x480 vs 64x64 image
  EXPECT_THROW(depthToCloud(img, K), InvalidInput);
  K.width = K.height = 64;
  DepthToCloudSettings s;
  s.depth_scale = 0;
  EXPECT_THROW(depthToCloud(img, K, s), InvalidInput);
  s = DepthToCloudSettings{};
  s.min_depth_m = 5;
  s.max_depth_m = 1;
  EXPECT_THROW(depthToCloud(img, K, s), InvalidInput);
  K.fx = -1;
  EXPECT_THROW(depthToCloud(img, K), InvalidInput);
  const std::string kbad = (dir / "k.json").string();
  std::ofstream(kbad) << R"({"width": 640, "height": 480, "fx": 500, "focal": 3})";
  EXPECT_THROW(CameraIntrinsics::fromFile(kbad), ConfigError);
  const std::string kneg = (dir / "k.yaml").string();
  std::ofstream(kneg) << "width: 640\nheight: 480\nfx: -5\nfy: 500\ncx: 320\ncy: 240\n";
  EXPECT_THROW(CameraIntrinsics::fromFile(kneg), ConfigError);
  // CLI: one line on stderr, exit 1
  const std::string cmd = vdbloc::test::cliPath() + " depth2cloud " + cut + " --tum-fr1 -o " + (dir / "o.pcd").string() + " 2> " +
                          (dir / "err.txt").string();
  EXPECT_NE(std::system(cmd.c_str()), 0);
  EXPECT_FALSE(std::filesystem::exists(dir / "o.pcd"));
}
