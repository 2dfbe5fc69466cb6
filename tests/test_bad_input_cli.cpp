// Bad input to the vdbloc program (found by the bad-input audit): each case must end with exit
// status 1 and one line on stderr naming the problem, never a crash, a hang or partial output.
#include <algorithm>
#include <fstream>

#include "test_support.hpp"
#include "vdbloc/io/point_cloud_io.hpp"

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
