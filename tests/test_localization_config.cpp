// LocalizerConfig YAML: keys = field names, unknown keys and bad values rejected; CLI bad inputs.
#include <gtest/gtest.h>

#include <sys/wait.h>

#include <algorithm>
#include <cstdio>
#include <fstream>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/localization/localizer.hpp"

using namespace vdbloc;

namespace {
std::string writeFile(const std::filesystem::path& dir, const std::string& name, const std::string& text) {
  const auto p = (dir / name).string();
  std::ofstream(p) << text;
  return p;
}

/// Runs the CLI; returns the exit status and fills `err` with stderr.
int runCli(const std::string& args, std::string& err) {
  const auto dir = test::scratchDir("loc_cli_err");
  const auto ef = (dir / "stderr.txt").string();
  const int rc = std::system((test::cliPath() + " " + args + " >/dev/null 2>" + ef).c_str());
  std::ifstream f(ef);
  err.assign(std::istreambuf_iterator<char>(f), {});
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}
}  // namespace

TEST(LocalizationConfig, YamlRoundTrip) {
  LocalizerConfig c;
  c.submap = SubmapMode::Radius;
  c.submap_radius_m = 25.0;
  c.max_jump_m = 0.7;
  c.raycast_max_brushes = 3;
  c.registration.method = RegistrationMethod::Ndt;
  c.registration.ndt_resolution_m = 1.5;
  const auto dir = test::scratchDir("loc_cfg");
  const auto p = writeFile(dir, "c.yaml", toYaml(c));
  const auto r = loadLocalizerConfig(p);
  EXPECT_EQ(r.submap, SubmapMode::Radius);
  EXPECT_DOUBLE_EQ(r.submap_radius_m, 25.0);
  EXPECT_DOUBLE_EQ(r.max_jump_m, 0.7);
  EXPECT_EQ(r.raycast_max_brushes, 3);
  EXPECT_EQ(r.registration.method, RegistrationMethod::Ndt);
  EXPECT_DOUBLE_EQ(r.registration.ndt_resolution_m, 1.5);
}

TEST(LocalizationConfig, PartialFileKeepsDefaults) {
  const auto dir = test::scratchDir("loc_cfg2");
  const auto p = writeFile(dir, "c.yaml", "submap: whole\nregistration:\n  method: icp\n");
  const auto r = loadLocalizerConfig(p);
  LocalizerConfig d;
  EXPECT_EQ(r.submap, SubmapMode::Whole);
  EXPECT_EQ(r.registration.method, RegistrationMethod::Icp);
  EXPECT_DOUBLE_EQ(r.scan_voxel_m, d.scan_voxel_m);
  EXPECT_EQ(r.registration.max_iterations, d.registration.max_iterations);
}

TEST(LocalizationConfig, BadFilesThrowNamingFileAndKey) {
  const auto dir = test::scratchDir("loc_cfg3");
  EXPECT_THROW(loadLocalizerConfig((dir / "missing.yaml").string()), IoError);
  const auto unknown = writeFile(dir, "u.yaml", "submap: raycast\nsubmap_radius: 3\n");
  try {
    loadLocalizerConfig(unknown);
    FAIL() << "unknown key accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("submap_radius"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(unknown), std::string::npos) << e.what();
  }
  EXPECT_THROW(loadLocalizerConfig(writeFile(dir, "t.yaml", "max_jump_m: far\n")), ConfigError);
  EXPECT_THROW(loadLocalizerConfig(writeFile(dir, "m.yaml", "submap: sideways\n")), ConfigError);
  EXPECT_THROW(loadLocalizerConfig(writeFile(dir, "v.yaml", "min_inlier_ratio: 1.5\n")), ConfigError);
  EXPECT_THROW(loadLocalizerConfig(writeFile(dir, "r.yaml", "registration:\n  no_such_key: 1\n")), ConfigError);
  EXPECT_THROW(loadLocalizerConfig(writeFile(dir, "s.yaml", "- 1\n- 2\n")), ConfigError);
  EXPECT_THROW(loadLocalizerConfig(writeFile(dir, "y.yaml", "submap: [unclosed\n")), ConfigError);
}

TEST(LocalizationConfig, EnumNames) {
  EXPECT_EQ(parseSubmapMode("RayCast"), SubmapMode::Raycast);
  EXPECT_EQ(parseSubmapMode("whole"), SubmapMode::Whole);
  EXPECT_THROW(parseSubmapMode("nope"), InvalidInput);
  EXPECT_EQ(gateFlagsToString(kGateNone), "none");
  EXPECT_EQ(gateFlagsToString(kGateJump | kGateRmse), "rmse,jump");
}

TEST(LocalizationCli, BadInputsExitOneWithOneLine) {
  const auto dir = test::scratchDir("loc_cli");
  std::string err;
  // Missing map file.
  EXPECT_EQ(runCli("localize --map " + (dir / "none.pcd").string() + " --scans " + dir.string() + " --out " +
                       (dir / "o").string() + " --init 0 0 0 0 0 0",
                   err),
            1);
  EXPECT_NE(err.find("vdbloc: error:"), std::string::npos) << err;
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
  // Missing trajectory files for eval.
  EXPECT_EQ(runCli("eval " + (dir / "a.tum").string() + " " + (dir / "b.tum").string(), err), 1);
  EXPECT_NE(err.find("a.tum"), std::string::npos) << err;
  // Bad config key.
  const auto cfg = writeFile(dir, "bad.yaml", "not_a_field: 1\n");
  const auto map = writeFile(dir, "map.xyz", "0 0 0\n1 0 0\n0 1 0\n1 1 0\n");
  std::filesystem::create_directories(dir / "scans");
  writeFile(dir / "scans", "000000.xyz", "1 0 0\n");
  EXPECT_EQ(runCli("localize --map " + map + " --scans " + (dir / "scans").string() + " --out " + (dir / "o").string() +
                       " --config " + cfg + " --init 0 0 0 0 0 0",
                   err),
            1);
  EXPECT_NE(err.find("not_a_field"), std::string::npos) << err;
  // Scan folder without scans.
  std::filesystem::create_directories(dir / "empty");
  EXPECT_EQ(runCli("localize --map " + map + " --scans " + (dir / "empty").string() + " --out " + (dir / "o").string() +
                       " --init 0 0 0 0 0 0",
                   err),
            1);
  EXPECT_NE(err.find("no scan files"), std::string::npos) << err;
  // No initial pose source.
  writeFile(dir / "scans", "000000.pcd", "");
  EXPECT_EQ(runCli("localize --map " + map + " --scans " + (dir / "scans").string() + " --out " + (dir / "o").string(), err), 1);
  EXPECT_FALSE(std::filesystem::exists(dir / "o" / "trajectory.tum"));
}
