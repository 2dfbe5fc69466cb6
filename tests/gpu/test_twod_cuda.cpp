// CUDA parity of the AMCL measurement batch (label cuda; runs on the GPU machine).
#include <gtest/gtest.h>

#include <filesystem>
#include <random>

#include "test_support.hpp"
#include "vdbloc/core/backend.hpp"
#include "vdbloc/twod/amcl.hpp"

using namespace vdbloc;
using namespace vdbloc::twod;

// Same float math on both sides (kernels/amcl_math.hpp); CUDA contracts a*b+c to FMA and uses its
// own expf/logf/cosf, which can move an endpoint across a cell border (a different table entry) or
// a ray over a cell corner: per-particle sums of 180 beams agree to a small share of a beam's range
// of log-probabilities (|log(z_rand/z_max)| ~ 6). Tolerance per particle, and most must agree tightly.
constexpr double kLfTolPerParticle = 13.0;    // at most ~2 beams in other cells
constexpr double kTightTol = 1e-3;            // most particles: FMA-level differences only
constexpr double kMinTightShare = 0.95;

TEST(TwodCuda, MeasurementBatchParity) {
  if (!cudaStatus().available) GTEST_SKIP() << cudaStatus().reason;
  VDBLOC_REQUIRE_DATA("carmen2d/aces.clf.bz2");
  const std::string D = (test::dataDir() / "carmen2d").string();
  auto map = std::make_shared<const OccupancyGrid>(OccupancyGrid::load(D + "/maps/aces-corrected.yaml"));
  const auto log = readCarmenLog(D + "/aces.clf.bz2");
  AmclSettings s;
  s.max_beams = 180;
  Amcl amcl(map, s);
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0.0, 0.5);
  std::vector<Pose2> poses;
  for (int i = 0; i < 20000; ++i) poses.push_back({0.9 + n(rng), -0.18 + n(rng), -0.45 + n(rng)});
  for (auto model : {LaserModel::LikelihoodField, LaserModel::Beam}) {
    Backend used;
    const auto cpu = amcl.logLikelihoods(poses, log.scans[2000], model, Backend::Cpu, &used);
    ASSERT_EQ(used, Backend::Cpu);
    const auto gpu = amcl.logLikelihoods(poses, log.scans[2000], model, Backend::Cuda, &used);
    ASSERT_EQ(used, Backend::Cuda);
    ASSERT_EQ(cpu.size(), gpu.size());
    std::size_t tight = 0;
    for (std::size_t i = 0; i < cpu.size(); ++i) {
      EXPECT_NEAR(cpu[i], gpu[i], kLfTolPerParticle) << "particle " << i;
      tight += std::abs(cpu[i] - gpu[i]) <= kTightTol * std::max(1.0, std::abs(cpu[i]));
    }
    EXPECT_GE(static_cast<double>(tight) / static_cast<double>(cpu.size()), kMinTightShare);
  }
}

namespace {
// A synthetic room (free cells inside occupied walls) with a pillar at a given column: maps of the
// same size whose contents differ.
std::shared_ptr<const OccupancyGrid> roomWithPillar(int pillar_x) {
  auto g = std::make_shared<OccupancyGrid>(200, 160, 0.05, -5.0, -4.0, CellClass::Free);
  for (int x = 0; x < 200; ++x) {
    g->set(x, 0, CellClass::Occupied);
    g->set(x, 159, CellClass::Occupied);
  }
  for (int y = 0; y < 160; ++y) {
    g->set(0, y, CellClass::Occupied);
    g->set(199, y, CellClass::Occupied);
  }
  for (int y = 60; y < 100; ++y)
    for (int x = pillar_x; x < pillar_x + 12; ++x) g->set(x, y, CellClass::Occupied);
  return g;
}
LaserScan2D fanScan() {
  LaserScan2D s;
  s.angle_min_rad = -1.5;
  s.angle_increment_rad = 0.0125;
  s.max_range_m = 8.0;
  for (int i = 0; i < 240; ++i) s.ranges.push_back(1.0f + 0.01f * float(i % 97));
  return s;
}
}  // namespace

// Each filter has its own device copy of its map: a second filter on another map of the same size
// (created after the first is gone, so its cells may reuse the freed host memory) and two live
// filters called in turn each give their own CPU result.
TEST(TwodCuda, EachFilterScoresAgainstItsOwnMap) {
  if (!cudaStatus().available) GTEST_SKIP() << cudaStatus().reason;
  const LaserScan2D scan = fanScan();
  std::vector<Pose2> poses;
  for (int i = 0; i < 512; ++i) poses.push_back({-3.0 + 0.011 * i, -2.0 + 0.007 * i, -0.5 + 0.002 * i});
  const auto check = [&](const Amcl& a, const char* what) {
    for (auto model : {LaserModel::LikelihoodField, LaserModel::Beam}) {
      Backend used;
      const auto cpu = a.logLikelihoods(poses, scan, model, Backend::Cpu, &used);
      const auto gpu = a.logLikelihoods(poses, scan, model, Backend::Cuda, &used);
      ASSERT_EQ(used, Backend::Cuda);
      std::size_t tight = 0;
      for (std::size_t i = 0; i < cpu.size(); ++i) {
        EXPECT_NEAR(cpu[i], gpu[i], kLfTolPerParticle) << what << ", particle " << i;
        tight += std::abs(cpu[i] - gpu[i]) <= kTightTol * std::max(1.0, std::abs(cpu[i]));
      }
      EXPECT_GE(static_cast<double>(tight) / static_cast<double>(cpu.size()), kMinTightShare) << what;
    }
  };
  AmclSettings s;
  s.max_beams = 120;
  std::vector<double> first;
  {
    Amcl a(roomWithPillar(40), s);
    check(a, "first filter");
    first = a.logLikelihoods(poses, scan, LaserModel::LikelihoodField, Backend::Cpu);
  }
  Amcl b(roomWithPillar(140), s);
  check(b, "second filter, after the first");
  // the maps differ where the scans see them, so a stale device map would not pass the check
  EXPECT_NE(first, b.logLikelihoods(poses, scan, LaserModel::LikelihoodField, Backend::Cpu));
  Amcl c(roomWithPillar(90), s);
  check(b, "second filter, with a third alive");
  check(c, "third filter");
}
