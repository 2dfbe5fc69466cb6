// Bad input to the vdbloc program (found by the bad-input audit): each case must end with exit
// status 1 and one line on stderr naming the problem, never a crash, a hang or partial output.
#include <algorithm>
#include <fstream>

#include "test_support.hpp"
#include "vdbloc/core/backend.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/localization/localizer.hpp"

using vdbloc::test::runCli;

namespace {
std::size_t lines(const std::string& s) { return static_cast<std::size_t>(std::count(s.begin(), s.end(), '\n')); }

/// rc 1, exactly one stderr line "vdbloc: error: ..." that contains `needle`.
void expectOneLineError(const vdbloc::test::CliRun& r, const std::string& needle) {
  EXPECT_EQ(r.rc, 1) << r.err;
  EXPECT_EQ(lines(r.err), 1u) << r.err;
  EXPECT_EQ(r.err.rfind("vdbloc: error: ", 0), 0u) << r.err;
  EXPECT_NE(r.err.find(needle), std::string::npos) << "expected '" << needle << "' in: " << r.err;
}

/// A small cloud (20 x 20 grids on two walls and a floor) written to `file`.
void writeScan(const std::filesystem::path& file) {
  vdbloc::PointCloud c;
  for (int i = 0; i < 20; ++i)
    for (int j = 0; j < 20; ++j) {
      c.push_back(Eigen::Vector3f(0.2f * float(i), 3.f, 0.1f * float(j)));
      c.push_back(Eigen::Vector3f(3.f, 0.2f * float(i), 0.1f * float(j)));
      c.push_back(Eigen::Vector3f(0.2f * float(i), 0.2f * float(j), -1.f));
    }
  vdbloc::writePointCloud(file.string(), c);
}
}  // namespace

// Old: `balm-eval --trials 0` (and a folder with one scan) left no localization runs and indexed
// an empty vector: SIGSEGV after the map was built.
TEST(BadInputCli, BalmEvalZeroTrialsAndOneScan) {
  const auto dir = vdbloc::test::scratchDir("bad_balm");
  std::filesystem::create_directories(dir / "scans");
  writeScan(dir / "scans/scan_000.pcd");
  writeScan(dir / "scans/scan_001.pcd");
  {
    std::ofstream p(dir / "poses.tum");
    p << "0 0 0 0 0 0 0 1\n1 0.1 0 0 0 0 0 1\n";
  }
  const std::string base = "balm-eval --scans " + (dir / "scans").string() + " --poses " + (dir / "poses.tum").string() +
                           " --out " + (dir / "out").string();
  expectOneLineError(runCli(base + " --trials 0", dir), "--trials");
  expectOneLineError(runCli(base + " --offsets 1:", dir), "--offsets");
  expectOneLineError(runCli(base + " --offsets nan:5", dir), "--offsets");
  EXPECT_FALSE(std::filesystem::exists(dir / "out"));
  std::filesystem::remove(dir / "scans/scan_001.pcd");
  expectOneLineError(runCli(base, dir), "at least 2 scans");
  EXPECT_FALSE(std::filesystem::exists(dir / "out"));
  std::filesystem::remove_all(dir);
}

// Old: `balm-eval` with more poses than scans (a subset of the scan files with the full poses.txt)
// paired the k-th scan with the k-th pose, silently mismatched, and ran to exit 0.
TEST(BadInputCli, BalmEvalPoseCountMustMatchScans) {
  const auto dir = vdbloc::test::scratchDir("bad_balm_count");
  std::filesystem::create_directories(dir / "scans");
  writeScan(dir / "scans/scan_001.pcd");
  writeScan(dir / "scans/scan_003.pcd");
  const auto poses = dir / "poses.tum";
  {
    std::ofstream p(poses);
    p << "0 0 0 0 0 0 0 1\n1 0.1 0 0 0 0 0 1\n2 0.2 0 0 0 0 0 1\n3 0.3 0 0 0 0 0 1\n";
  }
  const std::string base = "balm-eval --scans " + (dir / "scans").string() + " --poses " + poses.string() + " --out " +
                           (dir / "out").string() + " --trials 1 --offsets 0:0";
  auto r = runCli(base, dir);
  expectOneLineError(r, poses.string() + ": 4 poses for 2 scans in " + (dir / "scans").string());
  EXPECT_FALSE(std::filesystem::exists(dir / "out"));
  {
    std::ofstream p(poses);
    p << "0 0 0 0 0 0 0 1\n";
  }
  expectOneLineError(runCli(base, dir), ": 1 poses for 2 scans");
  EXPECT_FALSE(std::filesystem::exists(dir / "out"));
  std::filesystem::remove_all(dir);
}

namespace {
/// A tiny `vdbloc sim` dataset (3 scans, coarse survey) in `dir`/ds.
std::filesystem::path tinyDataset(const std::filesystem::path& dir) {
  const auto ds = dir / "ds";
  const auto r = runCli("sim --out " + ds.string() + " --scans 3 --map-voxel 0.3 --survey-step 2 --no-progress", dir);
  EXPECT_EQ(r.rc, 0) << r.err;
  return ds;
}
std::string readText(const std::filesystem::path& p) {
  std::ifstream f(p);
  return std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}
}  // namespace

// Old: an error in rig.yaml's `sensor:` mapping named a temporary file (/tmp/vdbloc_rig_sensor_PID.yaml)
// instead of rig.yaml; a misspelt key was ignored; a folder given as --rig, or a NaN T_base_lidar,
// gave no file name.
TEST(BadInputCli, RigErrorsNameTheRigFile) {
  const auto dir = vdbloc::test::scratchDir("bad_rig");
  const auto ds = tinyDataset(dir);
  const std::string rig = readText(ds / "rig.yaml");
  auto variant = [&](const std::string& name, const std::string& from, const std::string& to) {
    std::string t = rig;
    const auto at = t.find(from);
    EXPECT_NE(at, std::string::npos) << from;
    if (at != std::string::npos) t.replace(at, from.size(), to);
    const auto p = dir / name;
    std::ofstream(p) << t;
    return p.string();
  };
  const std::string base = "localize --dataset " + ds.string() + " --out " + (dir / "out").string() + " --no-progress --rig ";
  const auto typo = variant("typo.yaml", "columns:", "colums:");
  expectOneLineError(runCli(base + typo, dir), typo + ": key 'sensor': unknown key 'colums'");
  const auto bad = variant("bad.yaml", "columns: 1800", "columns: abc");
  expectOneLineError(runCli(base + bad, dir), bad + ": key 'sensor'");
  const auto nan = variant("nan.yaml", "matrix_row_major: [1,", "matrix_row_major: [.nan,");
  expectOneLineError(runCli(base + nan + " --odom-frame base", dir), nan + ": T_base_lidar has non-finite entries");
  expectOneLineError(runCli(base + dir.string(), dir), dir.string() + ": is a directory");
  EXPECT_FALSE(std::filesystem::exists(dir / "out"));
  std::filesystem::remove_all(dir);
}

// Old: `localize --ply OUT` with an unknown extension (or a folder) failed only after the run, with
// trajectory.tum and per_scan.csv already written (no summary.json): partial output.
TEST(BadInputCli, LocalizeBadPlyPathLeavesNoOutput) {
  const auto dir = vdbloc::test::scratchDir("bad_ply");
  const auto ds = tinyDataset(dir);
  const auto out = dir / "out";
  const std::string base = "localize --dataset " + ds.string() + " --out " + out.string() + " --no-progress --ply ";
  expectOneLineError(runCli(base + (dir / "aligned").string(), dir), "unknown point-cloud extension");
  EXPECT_FALSE(std::filesystem::exists(out / "trajectory.tum"));
  EXPECT_FALSE(std::filesystem::exists(out / "per_scan.csv"));
  expectOneLineError(runCli(base + dir.string(), dir), "is a directory");
  expectOneLineError(runCli(base + (dir / "no/such/a.ply").string(), dir), "does not exist");
  EXPECT_FALSE(std::filesystem::exists(out / "trajectory.tum"));
  std::filesystem::remove_all(dir);
}

// Old: `convert traj.tum out.pcd` wrote TUM text into out.pcd (exit 0); `--min-range nan` was
// silently ignored (CLI11's NonNegativeNumber passes NaN).
TEST(BadInputCli, ConvertTrajectoryToCloudNameAndNanRange) {
  const auto dir = vdbloc::test::scratchDir("bad_convert");
  {
    std::ofstream t(dir / "t.tum");
    t << "0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n";
  }
  writeScan(dir / "c.pcd");
  for (const char* ext : {"pcd", "ply", "bin", "nvdb"}) {
    const auto out = dir / (std::string("out.") + ext);
    expectOneLineError(runCli("convert " + (dir / "t.tum").string() + " " + out.string(), dir), "is a trajectory");
    EXPECT_FALSE(std::filesystem::exists(out)) << ext;
  }
  EXPECT_EQ(runCli("convert " + (dir / "t.tum").string() + " " + (dir / "out.kitti").string(), dir).rc, 0);
  expectOneLineError(runCli("convert " + (dir / "c.pcd").string() + " " + (dir / "o.ply").string() + " --min-range nan", dir),
                     "NaN");
  EXPECT_FALSE(std::filesystem::exists(dir / "o.ply"));
  std::filesystem::remove_all(dir);
}

// Old: a run that failed after creating its output folder (a truncated scan half-way through
// localize; a map without free cells in amcl) left the empty folder behind.
TEST(BadInputCli, FailedRunsLeaveNoOutputFolder) {
  const auto dir = vdbloc::test::scratchDir("bad_outdir");
  const auto ds = tinyDataset(dir);
  {
    const auto scan = ds / "scans/000001.pcd";
    const std::string bytes = readText(scan);
    std::ofstream(scan, std::ios::binary | std::ios::trunc) << bytes.substr(0, bytes.size() / 2);
  }
  const auto out = dir / "out";
  expectOneLineError(runCli("localize --dataset " + ds.string() + " --out " + out.string() + " --no-progress", dir),
                     "000001.pcd: truncated");
  EXPECT_FALSE(std::filesystem::exists(out));
  // amcl on a 1 x 1 map (no free cell) with a one-scan log
  std::ofstream(dir / "one.pgm", std::ios::binary) << std::string("P5\n1 1\n255\n") + std::string(1, '\0');
  std::ofstream(dir / "one.yaml") << "image: one.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n"
                                     "occupied_thresh: 0.65\nfree_thresh: 0.196\n";
  {
    std::ofstream log(dir / "one.clf");
    log << "FLASER 3 1.0 1.0 1.0 0 0 0 0 0 0 1.0 host 1.0\n";
  }
  const auto r = runCli("amcl --map " + (dir / "one.yaml").string() + " --log " + (dir / "one.clf").string() + " --out " +
                            out.string(),
                        dir);
  EXPECT_EQ(r.rc, 1) << r.err;
  EXPECT_FALSE(std::filesystem::exists(out));
  std::filesystem::remove_all(dir);
}

// Old: amcl on a map without free cells failed with "Amcl: the map has no free cells", naming no file.
TEST(BadInputCli, AmclMapWithoutFreeCellsNamesTheMap) {
  const auto dir = vdbloc::test::scratchDir("bad_amcl_nofree");
  std::ofstream(dir / "full.pgm", std::ios::binary) << std::string("P5\n2 2\n255\n") + std::string(4, '\0');
  std::ofstream(dir / "full.yaml") << "image: full.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n"
                                      "occupied_thresh: 0.65\nfree_thresh: 0.196\n";
  std::ofstream(dir / "one.clf") << "FLASER 3 1.0 1.0 1.0 0 0 0 0 0 0 1.0 host 1.0\n";
  const auto map = (dir / "full.yaml").string();
  expectOneLineError(runCli("amcl --map " + map + " --log " + (dir / "one.clf").string() + " --out " + (dir / "out").string(), dir),
                     map + ": the map has no free cells");
  EXPECT_FALSE(std::filesystem::exists(dir / "out"));
  std::filesystem::remove_all(dir);
}

// Old: `depth2cloud --rig RIG` with no sensor of the --sensor name said "SensorRig: no sensor named
// 'camera'" without naming the rig file.
TEST(BadInputCli, Depth2CloudRigWithoutTheCamera) {
  VDBLOC_REQUIRE_DATA("rgbd");
  const auto dir = vdbloc::test::scratchDir("bad_d2c_rig");
  std::ofstream(dir / "rig.yaml") << "sensors:\n  - name: lidar\n    xyz: [0, 0, 0.5]\n";
  const auto out = dir / "c.pcd";
  expectOneLineError(runCli("depth2cloud " + (vdbloc::test::dataDir() / "rgbd/TUM_depth.png").string() +
                                " --tum-fr1 --stride 16 --rig " + (dir / "rig.yaml").string() + " -o " + out.string(),
                            dir),
                     (dir / "rig.yaml").string() + ": SensorRig: no sensor named 'camera'");
  EXPECT_FALSE(std::filesystem::exists(out));
  std::filesystem::remove_all(dir);
}

// Old: `localize --init 1e300 0 0 0 0 0` ran, wrote trajectory.tum / per_scan.csv / summary.json
// with NaN metrics and then failed with "[json.exception.type_error.302] type must be number, but
// is null".
TEST(BadInputCli, LocalizeAbsurdInitialPosition) {
  const auto dir = vdbloc::test::scratchDir("bad_init");
  const auto ds = tinyDataset(dir);
  const auto out = dir / "out";
  expectOneLineError(runCli("localize --dataset " + ds.string() + " --out " + out.string() +
                                " --no-progress --init 1e300 0 0 0 0 0",
                            dir),
                     "--init: position beyond 1e9 m");
  EXPECT_FALSE(std::filesystem::exists(out));
  std::filesystem::remove_all(dir);
}

// Old: `localize --inject-odom-jumps -1` (or --inject-kidnaps -1) was treated as 0: the run went
// ahead without injections and exited 0.
TEST(BadInputCli, LocalizeNegativeInjectionCounts) {
  const auto dir = vdbloc::test::scratchDir("bad_inject");
  const auto ds = tinyDataset(dir);
  const auto out = dir / "out";
  const std::string base = "localize --dataset " + ds.string() + " --out " + out.string() + " --no-progress ";
  expectOneLineError(runCli(base + "--inject-odom-jumps -1", dir), "--inject-odom-jumps must be >= 0, got -1");
  EXPECT_FALSE(std::filesystem::exists(out));
  expectOneLineError(runCli(base + "--inject-kidnaps -2", dir), "--inject-kidnaps must be >= 0, got -2");
  expectOneLineError(runCli(base + "--inject-kidnaps 1 --kidnap-skip 0", dir), "--kidnap-skip must be >= 1");
  EXPECT_FALSE(std::filesystem::exists(out));
  std::filesystem::remove_all(dir);
}

// Old: `demo --matrix bogus` failed only after simulating, building the map and running the default
// configuration (outputs left behind); `demo --stride 0` printed three lines (narration, the sim's
// error, demo's own).
TEST(BadInputCli, DemoChecksOptionsFirst) {
  const auto dir = vdbloc::test::scratchDir("bad_demo");
  const auto ds = tinyDataset(dir);
  const auto out = dir / "out";
  expectOneLineError(runCli("demo --dataset " + ds.string() + " --out " + out.string() + " --matrix bogus --no-plots", dir),
                     "--matrix must be quick, full or none");
  EXPECT_FALSE(std::filesystem::exists(out));
  expectOneLineError(runCli("demo --out " + out.string() + " --stride 0 --no-plots", dir), "--stride must be in [1, 1000]");
  expectOneLineError(runCli("demo --out " + out.string() + " --sensor kinect --no-plots", dir), "not a spinning LiDAR");
  EXPECT_FALSE(std::filesystem::exists(out));
  std::filesystem::remove_all(dir);
}

// Old: `map build` of a map in millimetres (a 12 m room written as 12,000 units) built a valid but
// huge grid (33 s, 2.8 GB on a real map) instead of failing; points beyond 1e6 m were dropped
// without a word.
TEST(BadInputCli, MapBuildRefusesAMapInMillimetres) {
  const auto dir = vdbloc::test::scratchDir("bad_map_mm");
  vdbloc::PointCloud mm;
  for (int i = 0; i <= 60; ++i)
    for (int j = 0; j <= 10; ++j) {
      mm.push_back(Eigen::Vector3f(200.f * float(i), 0.f, 100.f * float(j)));  // a 12 m wall, in mm
      mm.push_back(Eigen::Vector3f(200.f * float(i), 3000.f, 100.f * float(j)));
    }
  const auto mm_file = dir / "room_mm.pcd";
  vdbloc::writePointCloud(mm_file.string(), mm);
  const auto out = dir / "room.nvdb";
  const std::string build = "map build " + mm_file.string() + " -o " + out.string();
  auto r = runCli(build, dir);
  expectOneLineError(r, mm_file.string());
  EXPECT_NE(r.err.find("millimetres"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("--max-extent-m"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("12000 m"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(out));
  // the named override builds it (a coarse voxel keeps the grid small)
  r = runCli(build + " --max-extent-m 0 --voxel 50", dir);
  EXPECT_EQ(r.rc, 0) << r.err;
  EXPECT_TRUE(std::filesystem::exists(out));
  std::filesystem::remove(out);
  expectOneLineError(runCli(build + " --max-extent-m -1", dir), "max_extent_m");
  // localize-style loading of the cloud names the file too
  try {
    (void)vdbloc::LocalizationMap::load(mm_file.string(), true, 0.5);
    ADD_FAILURE() << "LocalizationMap::load accepted a map in millimetres";
  } catch (const vdbloc::InvalidInput& e) {
    EXPECT_EQ(std::string(e.what()).rfind(mm_file.string() + ": the map cloud spans", 0), 0u) << e.what();
  }
  // points beyond 1e6 m are dropped with one warning giving the count
  vdbloc::PointCloud far;
  for (int i = 0; i < 20; ++i)
    for (int j = 0; j < 20; ++j) far.push_back(Eigen::Vector3f(0.2f * float(i), 0.2f * float(j), 0.f));
  far.push_back(Eigen::Vector3f(2e6f, 0.f, 0.f));
  far.push_back(Eigen::Vector3f(0.f, 0.f, -3e7f));
  const auto far_file = dir / "far.pcd";
  vdbloc::writePointCloud(far_file.string(), far);
  r = runCli("map build " + far_file.string() + " -o " + out.string() + " --voxel 0.2", dir);
  EXPECT_EQ(r.rc, 0) << r.err;
  EXPECT_NE(r.err.find("dropped 2 of 402 map points"), std::string::npos) << r.err;
  std::filesystem::remove_all(dir);
}

// Old: a misspelt --backends or --submaps name in `compare` failed as a table row after the other
// runs had run (exit 0). Now every name is checked first, before the output folder is made.
TEST(BadInputCli, CompareChecksEveryNameFirst) {
  const auto dir = vdbloc::test::scratchDir("bad_compare_names");
  const auto ds = tinyDataset(dir);
  const auto out = dir / "out";
  const std::string base = "compare --dataset " + ds.string() + " --out " + out.string() + " --no-plots --methods icp ";
  expectOneLineError(runCli(base + "--submaps radius --backends cpu,nosuch", dir), "unknown backend 'nosuch'");
  expectOneLineError(runCli(base + "--submaps radius,nosuch --backends cpu", dir), "nosuch");
  expectOneLineError(runCli(base + "--submaps , --backends cpu", dir), "at least one name");
  EXPECT_FALSE(std::filesystem::exists(out));
  std::filesystem::remove_all(dir);
}

// Old: `compare` exited 0 when every run of the matrix failed (here: the CUDA backend without a
// device). The table with the errors is still written; the command fails naming the first error.
TEST(BadInputCli, CompareFailsWhenEveryRunFails) {
  if (vdbloc::cudaStatus().available) GTEST_SKIP() << "a CUDA device answers: the cuda runs would succeed";
  const auto dir = vdbloc::test::scratchDir("bad_compare_all_fail");
  const auto ds = tinyDataset(dir);
  const auto out = dir / "out";
  const auto r = runCli("compare --dataset " + ds.string() + " --out " + out.string() +
                            " --no-plots --methods icp --submaps radius,whole --backends cuda",
                        dir);
  EXPECT_EQ(r.rc, 1) << r.err;
  const auto last = r.err.rfind("vdbloc: error: ");
  ASSERT_NE(last, std::string::npos) << r.err;
  EXPECT_NE(r.err.find("all 2 runs failed", last), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("icp_radius_cuda", last), std::string::npos) << r.err;
  EXPECT_TRUE(std::filesystem::exists(out / "compare.md"));
  EXPECT_NE(readText(out / "compare.md").find("failed:"), std::string::npos);
  std::filesystem::remove_all(dir);
}

// `raycast --max-brushes` outside 1..255 is one clear error and writes no output; a valid limit runs.
TEST(BadInputCli, RaycastRefusesABadBrushLimit) {
  const auto dir = vdbloc::test::scratchDir("bad_brushes");
  const auto ds = tinyDataset(dir);
  const auto map = dir / "map.nvdb";
  ASSERT_EQ(runCli("map build " + (ds / "map.pcd").string() + " -o " + map.string() + " --voxel 0.2", dir).rc, 0);
  const auto out = dir / "hits.pcd";
  const std::string base = "raycast --map " + map.string() + " --sensor vlp16 --pose 5 5 1 0 0 0 -o " + out.string() +
                           " --max-brushes ";
  for (const char* bad : {"0", "256", "-3"}) {
    expectOneLineError(runCli(base + bad, dir), "--max-brushes");
    EXPECT_FALSE(std::filesystem::exists(out)) << bad;
  }
  const auto r = runCli(base + "3", dir);
  EXPECT_EQ(r.rc, 0) << r.err;
  EXPECT_TRUE(std::filesystem::exists(out));
  std::filesystem::remove_all(dir);
}
