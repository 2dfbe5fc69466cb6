// Cloud agreement metrics (overlap ratio, mean deviation) and the internal kd-tree.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "eval/kdtree.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/eval/cloud_metrics.hpp"

using namespace vdbloc;

namespace {
PointCloud randomCloud(std::size_t n, unsigned seed, float extent = 5.f) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-extent, extent);
  PointCloud c;
  for (std::size_t i = 0; i < n; ++i) c.push_back({u(rng), u(rng), u(rng)});
  return c;
}
}  // namespace

TEST(FusionKdTree, MatchesBruteForceOnHostileInputs) {
  // uniform, lattice with ties, far outliers, duplicate points
  std::vector<std::vector<Eigen::Vector3f>> sets;
  {
    auto c = randomCloud(3000, 1);
    std::vector<Eigen::Vector3f> v;
    for (auto& p : c.points) v.push_back(p.head<3>());
    sets.push_back(v);
  }
  {
    std::vector<Eigen::Vector3f> v;
    for (int x = 0; x < 12; ++x)
      for (int y = 0; y < 12; ++y)
        for (int z = 0; z < 3; ++z) v.emplace_back(float(x), float(y), float(z));
    v.emplace_back(1e6f, -1e6f, 3.f);
    sets.push_back(v);
  }
  sets.push_back(std::vector<Eigen::Vector3f>(50, Eigen::Vector3f(1, 2, 3)));
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(-8.f, 14.f);
  for (const auto& pts : sets) {
    detail::KdTree3 tree(pts, 4);
    for (int k = 0; k < 300; ++k) {
      const Eigen::Vector3f q(u(rng), u(rng), u(rng));
      float best = std::numeric_limits<float>::infinity();
      for (const auto& p : pts) best = std::min(best, (p - q).squaredNorm());
      float d2;
      const auto i = tree.nearest(q, d2);
      ASSERT_GE(i, 0);
      EXPECT_FLOAT_EQ(d2, best);
      std::vector<std::uint32_t> in;
      tree.radius(q, 1.5f, in);
      std::size_t expect = 0;
      for (const auto& p : pts) expect += (p - q).squaredNorm() <= 1.5f * 1.5f;
      EXPECT_EQ(in.size(), expect);
    }
  }
}

TEST(FusionMetrics, KnownShiftGivesExactValues) {
  // Reference: lattice with 1 m spacing. Other: the same lattice shifted by 0.05 m in x, but only its
  // half with x < 5: the overlap ratio is the share of reference points with x < 5 (plus x = 5 whose
  // neighbour at 4.05 is 0.95 m away, i.e. out of a 0.2 m radius).
  PointCloud ref, other;
  for (int x = 0; x < 10; ++x)
    for (int y = 0; y < 10; ++y) {
      ref.push_back({float(x), float(y), 0.f});
      if (x < 5) other.push_back({float(x) + 0.05f, float(y), 0.f});
    }
  CloudMetricsSettings s;
  s.overlap_radius_m = 0.2;
  const CloudMetrics m = compareClouds(ref, other, s);
  EXPECT_EQ(m.reference_points, 100u);
  EXPECT_EQ(m.overlapping_points, 50u);
  EXPECT_DOUBLE_EQ(m.overlap_ratio, 0.5);
  EXPECT_NEAR(m.mean_inlier_deviation_m, 0.05, 1e-6);
  // x = 5..9 reference columns are 0.95, 1.95, ..., 4.95 m away from x = 4.05
  const double expect_mean = (50 * 0.05 + 10 * (0.95 + 1.95 + 2.95 + 3.95 + 4.95)) / 100.0;
  EXPECT_NEAR(m.mean_deviation_m, expect_mean, 1e-5);
  EXPECT_NEAR(overlapRatio(ref, other, 0.2), 0.5, 1e-12);
  EXPECT_NEAR(meanDeviation(ref, other), expect_mean, 1e-5);
  s.max_deviation_m = 1.0;  // drop reference points the other cloud never saw
  const CloudMetrics k = compareClouds(ref, other, s);
  EXPECT_EQ(k.deviation_points, 60u);
  EXPECT_NEAR(k.mean_deviation_m, (50 * 0.05 + 10 * 0.95) / 60.0, 1e-5);
}

TEST(FusionMetrics, IdenticalCloudsAndNaNsSkipped) {
  PointCloud a = randomCloud(2000, 3);
  PointCloud b = a;
  b.push_back({std::nanf(""), 0.f, 0.f});
  a.push_back({0.f, std::numeric_limits<float>::infinity(), 0.f});
  const CloudMetrics m = compareClouds(a, b);
  EXPECT_EQ(m.reference_points, 2000u);
  EXPECT_EQ(m.other_points, 2000u);
  EXPECT_DOUBLE_EQ(m.overlap_ratio, 1.0);
  EXPECT_DOUBLE_EQ(m.mean_deviation_m, 0.0);
  const auto d = nearestNeighbourDistances(a, b);
  ASSERT_EQ(d.size(), a.size());
  EXPECT_TRUE(std::isinf(d.back()));
}

TEST(FusionMetrics, BadInputThrows) {
  PointCloud empty, nan_only, a = randomCloud(10, 4);
  nan_only.push_back({std::nanf(""), 1.f, 1.f});
  EXPECT_THROW(compareClouds(empty, a), InvalidInput);
  EXPECT_THROW(compareClouds(a, empty), InvalidInput);
  EXPECT_THROW(compareClouds(nan_only, a), InvalidInput);
  EXPECT_THROW(compareClouds(a, nan_only), InvalidInput);
  CloudMetricsSettings s;
  s.overlap_radius_m = 0.0;
  EXPECT_THROW(compareClouds(a, a, s), InvalidInput);
  s.overlap_radius_m = std::nan("");
  EXPECT_THROW(compareClouds(a, a, s), InvalidInput);
}
