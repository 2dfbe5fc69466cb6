// `vdbloc info` and `vdbloc convert` end to end (the CLI built with the tests), and the
// info-handler registry that other subcommands extend.
#include <nlohmann/json.hpp>

#include <array>
#include <cstdio>
#include <fstream>

#include "test_support.hpp"
#include "../tools/vdbloc/info_handlers.hpp"

namespace fs = std::filesystem;

namespace {
using vdbloc::test::CliRun;
using vdbloc::test::runCli;

std::size_t lineCount(const std::string& s) { return static_cast<std::size_t>(std::count(s.begin(), s.end(), '\n')); }
}  // namespace

TEST(CliInfo, RealFilesJson) {
  VDBLOC_REQUIRE_DATA("room_scans");
  VDBLOC_REQUIRE_DATA("balm_seq");
  const auto dir = vdbloc::test::scratchDir("cli_info");
  CliRun r = runCli("info --json " + (vdbloc::test::dataDir() / "room_scans/room_scan1.pcd").string(), dir);
  ASSERT_EQ(r.rc, 0) << r.err;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["kind"], "point_cloud");
  EXPECT_EQ(j["points"], 112586);  // tools/read_reference_values.py
  EXPECT_EQ(j["encoding"], "binary_compressed");
  EXPECT_EQ(j["fields"].size(), 3u);
  EXPECT_FLOAT_EQ(j["bounds"]["min"][0].get<float>(), -13.799779891967773f);
  r = runCli("info --json " + (vdbloc::test::dataDir() / "balm_seq/poses.txt").string(), dir);
  ASSERT_EQ(r.rc, 0) << r.err;
  j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["kind"], "trajectory");
  EXPECT_EQ(j["format"], "balm");
  EXPECT_EQ(j["poses"], 90);
  EXPECT_NEAR(j["path_length_m"].get<double>(), 30.056985, 1e-5);
  EXPECT_NEAR(j["duration_s"].get<double>(), 1630577803.069484 - 1630577758.569490, 1e-5);
  fs::remove_all(dir);
}

TEST(CliInfo, BadInputOneLineExit1) {
  const auto dir = vdbloc::test::scratchDir("cli_bad");
  std::ofstream(dir / "t.pcd") << "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 10\nPOINTS 10\nDATA binary\nabc";
  std::ofstream(dir / "x.weird") << "hello";
  for (const std::string f : {"t.pcd", "x.weird", "missing.ply"}) {
    const CliRun r = runCli("info " + (dir / f).string(), dir);
    EXPECT_EQ(r.rc, 1) << f;
    EXPECT_TRUE(r.out.empty()) << f;
    EXPECT_EQ(lineCount(r.err), 1u) << r.err;
    EXPECT_EQ(r.err.rfind("vdbloc: error: ", 0), 0u) << r.err;
    EXPECT_NE(r.err.find(f), std::string::npos) << r.err;
  }
  fs::remove_all(dir);
}

TEST(CliConvert, CloudAndTrajectory) {
  const auto dir = vdbloc::test::scratchDir("cli_convert");
  {
    std::ofstream f(dir / "a.xyz");
    for (int i = 0; i < 100; ++i) f << 0.01 * i << " " << -0.5 * i << " 1.5 " << i << "\n";
  }
  CliRun r = runCli("convert -q " + (dir / "a.xyz").string() + " " + (dir / "a.pcd").string() +
                     " --encoding binary_compressed", dir);
  ASSERT_EQ(r.rc, 0) << r.err;
  r = runCli("info --json " + (dir / "a.pcd").string(), dir);
  ASSERT_EQ(r.rc, 0) << r.err;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["points"], 100);
  EXPECT_EQ(j["encoding"], "binary_compressed");
  EXPECT_EQ(j["attributes"].size(), 4u);
  // Trajectory: TUM -> KITTI.
  std::ofstream(dir / "t.tum") << "0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n2 1 1 0 0 0 0.7071068 0.7071068\n";
  r = runCli("convert -q " + (dir / "t.tum").string() + " " + (dir / "t.kitti").string(), dir);
  ASSERT_EQ(r.rc, 0) << r.err;
  r = runCli("info --json " + (dir / "t.kitti").string(), dir);
  j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["poses"], 3);
  EXPECT_NEAR(j["path_length_m"].get<double>(), 2.0, 1e-9);
  // Bad encoding for the target format: one line, exit 1, no output file.
  r = runCli("convert " + (dir / "a.xyz").string() + " " + (dir / "b.ply").string() + " --encoding binary_compressed", dir);
  EXPECT_EQ(r.rc, 1);
  EXPECT_EQ(lineCount(r.err), 1u) << r.err;
  EXPECT_FALSE(fs::exists(dir / "b.ply"));
  fs::remove_all(dir);
}

TEST(CliInfo, HandlerRegistry) {
  auto& reg = vdbloc::cli::infoHandlers();
  const std::size_t before = reg.size();
  int calls = 0;
  vdbloc::cli::registerInfoHandler("NVDBX", [&](const std::string&, bool) { ++calls; return true; });
  ASSERT_EQ(reg.size(), before + 1);
  EXPECT_EQ(reg.back().first, ".nvdbx");  // normalised: lower case, leading dot
  EXPECT_TRUE(reg.back().second("m.nvdbx", false));
  EXPECT_EQ(calls, 1);
  reg.pop_back();
}

TEST(CliInfo, DatasetFolder) {
  // A folder in the `vdbloc sim` layout (docs/sim.md); odometry has one pose too many.
  const auto dir = vdbloc::test::scratchDir("cli_dataset");
  const fs::path ds = dir / "ds";
  fs::create_directories(ds / "scans");
  std::ofstream(ds / "map.pcd") << "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\n"
                                   "HEIGHT 1\nPOINTS 2\nDATA ascii\n1 2 3\n4 5 6\n";
  for (const char* s : {"000000.xyz", "000001.xyz"}) std::ofstream(ds / "scans" / s) << "1 2 3\n4 5 6\n7 8 9\n";
  std::ofstream(ds / "groundtruth.tum") << "0 0 0 0 0 0 0 1\n0.1 1 0 0 0 0 0 1\n";
  std::ofstream(ds / "odometry.tum") << "0 0 0 0 0 0 0 1\n0.1 1 0 0 0 0 0 1\n0.2 2 0 0 0 0 0 1\n";
  std::ofstream(ds / "rig.yaml") << "sensor: {}\n";
  const CliRun r = runCli("info --json " + ds.string(), dir);
  ASSERT_EQ(r.rc, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["kind"], "dataset");
  EXPECT_EQ(j["map"]["points"], 2);
  EXPECT_EQ(j["scans"]["count"], 2);
  EXPECT_EQ(j["scans"]["first_points"], 3);
  EXPECT_EQ(j["groundtruth"]["poses"], 2);
  EXPECT_FALSE(j["consistent"].get<bool>());
  ASSERT_EQ(j["problems"].size(), 1u);
  EXPECT_NE(j["problems"][0].get<std::string>().find("odometry.tum has 3 poses for 2 scans"), std::string::npos);
  fs::remove_all(dir);
}
