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
