// Trajectory I/O: the real BALM poses.txt (values from tools/read_reference_values.py, which
// parses it with numpy), TUM/KITTI round trips, format detection and malformed lines.
#include <cmath>
#include <fstream>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/io/trajectory_io.hpp"

using namespace vdbloc;
namespace fs = std::filesystem;

namespace {
Trajectory makeTrajectory(std::size_t n) {
  Trajectory t;
  for (std::size_t i = 0; i < n; ++i) {
    const double s = static_cast<double>(i);
    t.push_back({1.7e9 + 0.1 * s, poseFromXYZRPY(0.5 * s, std::sin(s), 0.01 * s, 0.1 * std::sin(s), 0.05 * s, 0.3 * s)});
  }
  return t;
}

std::string writeText(const fs::path& p, const std::string& s) {
  std::ofstream(p, std::ios::binary) << s;
  return p.string();
}

template <typename F>
void expectIoError(F&& f, const std::string& path, const std::string& what) {
  try {
    f();
    ADD_FAILURE() << "no IoError for " << path << " (expected '" << what << "')";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << "message: " << e.what();
  }
}
}  // namespace

TEST(IoTrajectory, BalmPosesReal) {
  VDBLOC_REQUIRE_DATA("balm_seq");
  const std::string p = (test::dataDir() / "balm_seq/poses.txt").string();
  EXPECT_EQ(detectTrajectoryFormat(p), TrajectoryFormat::Balm);
  const Trajectory t = readTrajectory(p);
  // tools/read_reference_values.py: 90 poses, t0 1630577758.569490, t1 1630577803.069484,
  // path length 30.056985 m, last translation (-14.490757, 11.468312, -0.631842).
  ASSERT_EQ(t.size(), 90u);
  EXPECT_NEAR(t.front().stamp, 1630577758.569490, 1e-6);
  EXPECT_NEAR(t.back().stamp, 1630577803.069484, 1e-6);
  EXPECT_NEAR(pathLength(t), 30.056985, 1e-5);
  EXPECT_NEAR(t.back().T.translation().x(), -14.490757, 1e-9);
  EXPECT_NEAR(t.back().T.translation().y(), 11.468312, 1e-9);
  EXPECT_NEAR(t.back().T.translation().z(), -0.631842, 1e-9);
  // The file's 6-decimal rotations were re-orthonormalised.
  const Eigen::Matrix3d R = t[10].T.linear();
  EXPECT_LT((R.transpose() * R - Eigen::Matrix3d::Identity()).norm(), 1e-12);
}

TEST(IoTrajectory, TumAndKittiRoundTrip) {
  const auto dir = test::scratchDir("traj_rt");
  const Trajectory t = makeTrajectory(50);
  const std::string tum = (dir / "a.tum").string(), kit = (dir / "a.kitti").string(), txt = (dir / "b.txt").string();
  writeTrajectoryTum(tum, t);
  writeTrajectoryKitti(kit, t);
  writeTrajectory(txt, t);  // Auto: TUM for anything but .kitti
  EXPECT_EQ(detectTrajectoryFormat(txt), TrajectoryFormat::Tum);
  const Trajectory a = readTrajectory(tum), b = readTrajectory(kit), c = readTrajectory(txt);
  ASSERT_EQ(a.size(), 50u);
  ASSERT_EQ(b.size(), 50u);
  ASSERT_EQ(c.size(), 50u);
  for (std::size_t i = 0; i < t.size(); ++i) {
    EXPECT_NEAR(a[i].stamp, t[i].stamp, 1e-9);
    EXPECT_NEAR(b[i].stamp, static_cast<double>(i), 0);  // KITTI: stamp = index * kitti_dt_s
    // %.9g text: 1e-8 relative for translation, ~1e-9 for rotation entries.
    EXPECT_LT((a[i].T.matrix() - t[i].T.matrix()).cwiseAbs().maxCoeff(), 1e-7) << i;
    EXPECT_LT((b[i].T.matrix() - t[i].T.matrix()).cwiseAbs().maxCoeff(), 1e-7) << i;
  }
  fs::remove_all(dir);
}

TEST(IoTrajectory, MalformedLines) {
  const auto dir = test::scratchDir("traj_bad");
  const std::string ok = "1.0 0 0 0 0 0 0 1\n";
  auto p = writeText(dir / "a.tum", ok + "2.0 0 0 0 0 0 1\n");
  expectIoError([&] { readTrajectory(p); }, p, "line 2: 7 columns, tum needs 8");
  p = writeText(dir / "b.tum", ok + "2.0 0 zero 0 0 0 0 1\n");
  expectIoError([&] { readTrajectory(p); }, p, "line 2: column 3 'zero' is not a number");
  p = writeText(dir / "c.tum", ok + "2.0 0 nan 0 0 0 0 1\n");
  expectIoError([&] { readTrajectory(p); }, p, "line 2: column 3 is not finite");
  p = writeText(dir / "d.tum", ok + "2.0 0 0 0 0 0 0 0.9\n");
  expectIoError([&] { readTrajectory(p); }, p, "line 2: quaternion norm");
  p = writeText(dir / "e.tum", "# header\n" + ok + "0.5 0 0 0 0 0 0 1\n");
  expectIoError([&] { readTrajectory(p); }, p, "line 3: stamp 0.500000000 is not after");
  p = writeText(dir / "f.tum", ok + ok);
  expectIoError([&] { readTrajectory(p); }, p, "not after");
  p = writeText(dir / "c2.tum", ok + "2.0 0 1e300 0 0 0 0 1\n");
  expectIoError([&] { readTrajectory(p); }, p, "line 2: position beyond 1e9 m");
  p = writeText(dir / "c3.kitti", "1 0 0 -2e9 0 1 0 0 0 0 1 0\n");
  expectIoError([&] { readTrajectory(p); }, p, "line 1: position beyond 1e9 m");
  p = writeText(dir / "g.kitti", "1 0 0 0 0 1 0 0 0 0 2 0\n");
  expectIoError([&] { readTrajectory(p); }, p, "line 1: the 3x3 block is not a rotation");
  p = writeText(dir / "h.txt", "1 2 3 4 5\n");
  expectIoError([&] { readTrajectory(p); }, p, "5 columns: not a trajectory");
  p = writeText(dir / "i.tum", "# only a comment\n");
  expectIoError([&] { readTrajectory(p); }, p, "no poses");
  TrajectoryReadOptions o;
  o.allow_empty = true;
  EXPECT_TRUE(readTrajectory(p, o).empty());
  p = writeText(dir / "j.txt", "0 1.0 1 0 0 0 0 1 0 0 0 0 1 0\n0.5 2.0 1 0 0 0 0 1 0 0 0 0 1 0\n");
  expectIoError([&] { readTrajectory(p); }, p, "line 2: index '0.5' is not a non-negative integer");
  expectIoError([&] { readTrajectory((dir / "missing.tum").string()); }, (dir / "missing.tum").string(), "no such file");
  // Explicit format overrides detection.
  p = writeText(dir / "k.txt", "1 0 0 0 0 1 0 0 0 0 1 0\n");
  EXPECT_EQ(readTrajectory(p, TrajectoryFormat::Kitti).size(), 1u);
  expectIoError([&] { readTrajectory(p, TrajectoryFormat::Tum); }, p, "12 columns, tum needs 8");
  // Non-finite poses are refused by the writers.
  Trajectory bad = makeTrajectory(3);
  bad[1].T.translation().x() = std::nan("");
  EXPECT_THROW(writeTrajectoryTum((dir / "w.tum").string(), bad), InvalidInput);
  EXPECT_FALSE(fs::exists(dir / "w.tum"));
  fs::remove_all(dir);
}
