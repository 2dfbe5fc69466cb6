// vdbloc register: JSON contract on kitti_pair, and bad input -> one stderr line, exit 1.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <fstream>
#include <sstream>

#include "registration_test_data.hpp"

namespace fs = std::filesystem;

namespace {
using CliResult = vdbloc::test::CliRun;
CliResult runRegister(const std::string& args) {
  const auto dir = vdbloc::test::scratchDir("reg_cli");
  CliResult r = vdbloc::test::runCli("register " + args, dir);
  fs::remove_all(dir);
  return r;
}
}  // namespace

TEST(RegistrationCli, KittiNdtJson) {
  VDBLOC_REQUIRE_DATA("kitti_pair");
  if (!fs::exists(vdbloc::test::cliPath())) GTEST_SKIP() << "CLI not built";
  const auto d = vdbloc::test::dataDir() / "kitti_pair";
  const CliResult r = runRegister((d / "source.ply").string() + " " + (d / "target.ply").string() +
                            " --method ndt --backend cpu --voxel 0.25 --json");
  ASSERT_EQ(r.rc, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  ASSERT_EQ(j["T_target_source"].size(), 16u);
  Eigen::Matrix4d M;
  for (int i = 0; i < 16; ++i) M(i / 4, i % 4) = j["T_target_source"][static_cast<std::size_t>(i)].template get<double>();
  const auto gt = vdbloc::test::loadPose4x4(d / "T_target_source.txt");
  const auto [et, er] = vdbloc::test::poseError(vdbloc::orthonormalized(M), gt);
  EXPECT_LT(et, 0.05);
  EXPECT_LT(er, 0.5);
  EXPECT_TRUE(j["converged"].template get<bool>());
  EXPECT_EQ(j["backend"], "cpu");
  EXPECT_EQ(j["method"], "ndt");
  EXPECT_EQ(j["covariance"].size(), 6u);
  EXPECT_TRUE(j.contains("degenerate_directions"));
  EXPECT_GT(j["milliseconds"]["total"].template get<double>(), 0.0);
  EXPECT_GT(j["inlier_ratio"].template get<double>(), 0.5);
  EXPECT_TRUE(j.contains("iterations") && j.contains("fitness"));
}

TEST(RegistrationCli, BadInputIsOneLineAndExitOne) {
  if (!fs::exists(vdbloc::test::cliPath())) GTEST_SKIP() << "CLI not built";
  const auto d = vdbloc::test::dataDir() / "kitti_pair";
  for (const std::string& args : {std::string("/nonexistent.ply /nonexistent2.ply --json"),
                                 (d / "source.ply").string() + " " + (d / "target.ply").string() + " --method sift",
                                 (d / "source.ply").string() + " " + (d / "target.ply").string() + " --method direct",
                                 (d / "source.ply").string() + " " + (d / "target.ply").string() + " --voxel -1"}) {
    const CliResult r = runRegister(args);
    EXPECT_EQ(r.rc, 1) << args;
    EXPECT_TRUE(r.out.empty()) << args;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_EQ(r.err.rfind("vdbloc: error:", 0), 0u) << r.err;
  }
}
