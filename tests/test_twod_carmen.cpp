// CARMEN log parsing (incl. malformed lines), compressed real logs, relations and their scoring.
#include <gtest/gtest.h>

#include <fstream>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/twod/carmen.hpp"

using namespace vdbloc;
using namespace vdbloc::twod;

namespace {
const char* kLog =
    "# comment\n"
    "PARAM robot_use_laser on nohost 0\n"
    "ODOM 1.0 2.0 0.5 0.1 0.0 0.0 10.5 nohost 0.5\n"
    "FLASER 4 1.0 2.0 3.0 4.0 0.1 0.2 0.3 1.1 1.2 1.3 11.0 nohost 1.0\n"
    "NEFF 30\n"
    "ROBOTLASER1 0 -1.5708 3.14159 0.0174533 81.9 0.01 0 3 1.5 2.5 3.5 0 0.5 0.6 0.7 0.4 0.5 0.6 0 0 0 0 0 12.0 host 2.0\n"
    "RAWLASER1 0 -1.0 2.0 1.0 10 0.01 0 3 1 2 3 1 99 13.0 host 3.0\n"
    "TRUEPOS 1 2 3 4 5 6 14.0 host 4.0\n";
}

TEST(TwodCarmen, ParsesKnownMessagesAndSkipsUnknown) {
  const auto log = parseCarmenText(kLog, "mem.clf");
  ASSERT_EQ(log.scans.size(), 3u);
  ASSERT_EQ(log.odometry.size(), 1u);
  EXPECT_EQ(log.params.at("robot_use_laser"), "on");
  EXPECT_EQ(log.skipped_types.at("NEFF"), 1u);
  EXPECT_EQ(log.skipped_types.at("TRUEPOS"), 1u);
  const auto& f = log.scans[0];
  EXPECT_EQ(f.type, "FLASER");
  EXPECT_EQ(f.line, 4u);
  EXPECT_EQ(f.ranges.size(), 4u);
  EXPECT_FLOAT_EQ(f.ranges[3], 4.f);
  EXPECT_DOUBLE_EQ(f.laser_pose.x, 0.1);
  EXPECT_DOUBLE_EQ(f.odom.theta, 1.3);
  EXPECT_DOUBLE_EQ(f.stamp, 11.0);
  EXPECT_DOUBLE_EQ(f.logger_stamp, 1.0);
  EXPECT_NEAR(f.angle_min_rad, -M_PI / 2, 1e-12);
  EXPECT_NEAR(f.angle_increment_rad, M_PI / 4, 1e-12);
  const auto& r = log.scans[1];
  EXPECT_EQ(r.type, "ROBOTLASER1");
  EXPECT_NEAR(r.angle_increment_rad, 0.0174533, 1e-9);
  EXPECT_DOUBLE_EQ(r.max_range_m, 81.9);
  EXPECT_DOUBLE_EQ(r.laser_pose.y, 0.6);
  EXPECT_DOUBLE_EQ(r.odom.x, 0.4);
  EXPECT_DOUBLE_EQ(r.stamp, 12.0);
  const auto& w = log.scans[2];
  EXPECT_FALSE(w.has_pose);
  EXPECT_EQ(w.ranges.size(), 3u);
  EXPECT_DOUBLE_EQ(w.stamp, 13.0);
  EXPECT_DOUBLE_EQ(log.odometry[0].stamp, 10.5);
}

TEST(TwodCarmen, MalformedLinesNameFileAndLine) {
  auto expectErr = [](const std::string& text, const std::string& needle) {
    try {
      parseCarmenText(text, "bad.clf");
      ADD_FAILURE() << "no exception: " << needle;
    } catch (const IoError& e) {
      const std::string m = e.what();
      EXPECT_NE(m.find("bad.clf"), std::string::npos) << m;
      EXPECT_NE(m.find(needle), std::string::npos) << m;
    }
  };
  expectErr("ODOM 1 2 3 4 5 6 7 h 8\nFLASER 5 1 2 3\n", "line 2");
  expectErr("FLASER 3 1 2 x 0 0 0 0 0 0 1 h 1\n", "not a number");
  expectErr("FLASER 2 1 2 0 0 0 0 0 0 1 h 1 extra\n", "ipc_timestamp");
  expectErr("FLASER -2 1 2\n", "bad count");
  expectErr("FLASER 2 1 -2 0 0 0 0 0 0 1 h 1\n", "negative range");
  expectErr("ODOM 1 2 nan 0 0 0 1 h 1\n", "not finite");
  expectErr("ODOM 1 2\n", "missing field");
  // finite but absurd positions (1e300 m) overflowed AMCL's integer cell / KLD-bin indices (UBSan)
  expectErr("FLASER 2 1 2 1e300 0 0 0 0 0 1 h 1\n", "beyond 1e9 m");
  expectErr("FLASER 2 1 2 0 0 0 0 -1e300 0 1 h 1\n", "beyond 1e9 m");
  expectErr("ODOM 1 1e300 0 0 0 0 1 h 1\n", "beyond 1e9 m");
  // non-strict: counted and skipped
  CarmenOptions o;
  o.strict = false;
  const auto log = parseCarmenText("FLASER 5 1 2\nODOM 1 2 3 4 5 6 7 h 8\n", "x", o);
  EXPECT_EQ(log.malformed_lines, 1u);
  EXPECT_EQ(log.odometry.size(), 1u);
}

TEST(TwodCarmen, ReadsCompressedRealLogs) {
  VDBLOC_REQUIRE_DATA("carmen2d/aces.clf.bz2");
  const auto aces = readCarmenLog((test::dataDir() / "carmen2d/aces.clf.bz2").string());
  EXPECT_EQ(aces.scans.size(), 7374u);
  EXPECT_EQ(aces.odometry.size(), 7375u);
  EXPECT_EQ(aces.scans[0].ranges.size(), 180u);
  EXPECT_NEAR(aces.scans[0].stamp, 70.2899, 1e-9);
  const auto cor = readCarmenLog((test::dataDir() / "carmen2d/corrected/aces-corrected.log.gz").string());
  EXPECT_EQ(cor.scans.size(), 440u);
  EXPECT_EQ(cor.skipped_types.at("NEFF"), 440u);
  const auto m = matchScansByRanges(aces, cor);
  int matched = 0, last = -1;
  bool ordered = true;
  for (int i : m) {
    if (i < 0) continue;
    ++matched;
    ordered &= i > last;
    last = i;
  }
  EXPECT_EQ(matched, 440);
  EXPECT_TRUE(ordered);
  // the corrected stamps of aces are the raw ones minus the first raw stamp (70.1797 s)
  EXPECT_NEAR(aces.scans[static_cast<std::size_t>(m[0])].stamp - cor.scans[0].stamp, 70.1797, 1e-3);
  const auto rel = readRelations((test::dataDir() / "carmen2d/aces.relations").string());
  EXPECT_EQ(rel.size(), 1279u);
}

TEST(TwodCarmen, CorruptCompressedAndMissingFiles) {
  const auto dir = test::scratchDir("twod_carmen");
  {
    std::ofstream(dir / "x.clf.bz2") << "BZh91AY&SYnot really bzip2 data at all";
    std::ofstream(dir / "x.clf.gz") << "\x1f\x8b\x08garbage";
  }
  EXPECT_THROW(readCarmenLog((dir / "x.clf.bz2").string()), IoError);
  EXPECT_THROW(readCarmenLog((dir / "x.clf.gz").string()), IoError);
  EXPECT_THROW(readCarmenLog((dir / "nope.clf").string()), IoError);
  std::ofstream(dir / "r.relations") << "1 2 0.1 0 0 0 0 0.1\n1 2 3\n";
  try {
    readRelations((dir / "r.relations").string());
    ADD_FAILURE();
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("line 2"), std::string::npos);
  }
}

TEST(TwodCarmen, RelationScoring) {
  std::vector<StampedPose2> traj;
  for (int i = 0; i <= 10; ++i) traj.push_back({static_cast<double>(i), Pose2(0.5 * i, 0.0, 0.1 * i)});
  std::vector<Relation> rel;
  rel.push_back({1.0, 3.0, between(traj[1].pose, traj[3].pose)});
  rel.push_back({2.5, 4.0, between(interpolate(traj[2].pose, traj[3].pose, 0.5), traj[4].pose)});
  rel.push_back({20.0, 21.0, Pose2()});  // outside
  auto e = scoreRelations(traj, rel);
  EXPECT_EQ(e.n, 2u);
  EXPECT_EQ(e.skipped, 1u);
  EXPECT_NEAR(e.trans_mean_m, 0.0, 1e-12);
  EXPECT_NEAR(e.rot_mean_deg, 0.0, 1e-9);
  rel[0].delta.x += 0.1;
  rel[1].delta.theta += 0.01;
  e = scoreRelations(traj, rel);
  EXPECT_NEAR(e.trans_m[0], 0.1, 1e-9);
  EXPECT_NEAR(e.rot_deg[1], 0.01 * 180 / M_PI, 1e-9);
  EXPECT_NEAR(e.trans_mean_m, 0.05, 1e-3);
}
