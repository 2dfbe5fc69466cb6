// reg::KdTree (the registration module's own kd-tree) against brute force: nearest within a
// radius (with and without a warm-start hint, including bad hints), k nearest, degenerate input
// (duplicates, collinear points, fewer points than k).
#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <vector>

#include "registration/kdtree.hpp"

using vdbloc::reg::KdTree;

namespace {
std::vector<Eigen::Vector4f> cloud(std::size_t n, unsigned seed, bool degenerate) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-5.f, 5.f);
  std::vector<Eigen::Vector4f> p;
  for (std::size_t i = 0; i < n; ++i) {
    if (degenerate && i % 3 == 0) p.emplace_back(1.f, 2.f, 3.f, 0.f);           // duplicates
    else if (degenerate && i % 3 == 1) p.emplace_back(u(rng), 0.5f, 0.5f, 0.f);  // collinear
    else p.emplace_back(u(rng), u(rng), 0.2f * u(rng), 0.f);
  }
  return p;
}
// the tree's own formula (same rounding), so that distances compare exactly
float d2(const Eigen::Vector4f& a, const Eigen::Vector3f& q) {
  const float dx = a.x() - q.x(), dy = a.y() - q.y(), dz = a.z() - q.z();
  return dx * dx + dy * dy + dz * dz;
}
}  // namespace

TEST(RegistrationKdTree, NearestAndKnnMatchBruteForce) {
  for (bool degenerate : {false, true}) {
    for (std::size_t n : {1u, 7u, 100u, 3000u}) {
      const auto pts = cloud(n, 3 + static_cast<unsigned>(n), degenerate);
      KdTree tree;
      tree.build(pts.data(), pts.size());
      ASSERT_EQ(tree.size(), n);
      std::mt19937 rng(11);
      std::uniform_real_distribution<float> u(-6.f, 6.f);
      std::uniform_int_distribution<int> pick(-1, static_cast<int>(n) - 1);
      for (int trial = 0; trial < 300; ++trial) {
        const Eigen::Vector3f q(u(rng), u(rng), 0.3f * u(rng));
        const float max_d2 = trial % 2 ? 1.0f : 1e9f;
        float best = max_d2;
        for (const auto& p : pts) best = std::min(best, d2(p, q) < max_d2 ? d2(p, q) : best);
        const bool any = best < max_d2;
        // any hint (none, random, far away) gives the same exact distance
        for (int hint : {-1, pick(rng)}) {
          float got_d2 = -1.f;
          const int got = tree.nearest(q, max_d2, &got_d2, hint);
          ASSERT_EQ(got >= 0, any) << "n " << n << " trial " << trial << " hint " << hint;
          if (any) {
            EXPECT_EQ(got_d2, best);
            EXPECT_EQ(d2(pts[static_cast<std::size_t>(got)], q), best);
          }
        }
        // k nearest, sorted, same distances as a full sort
        const int k = 1 + trial % 12;
        std::vector<float> all;
        for (const auto& p : pts) all.push_back(d2(p, q));
        std::sort(all.begin(), all.end());
        std::vector<int> idx(static_cast<std::size_t>(k));
        std::vector<float> dd(static_cast<std::size_t>(k));
        const int found = tree.knn(q, k, idx.data(), dd.data());
        ASSERT_EQ(found, std::min<int>(k, static_cast<int>(n)));
        for (int j = 0; j < found; ++j) {
          EXPECT_EQ(dd[static_cast<std::size_t>(j)], all[static_cast<std::size_t>(j)]);
          EXPECT_EQ(d2(pts[static_cast<std::size_t>(idx[static_cast<std::size_t>(j)])], q), dd[static_cast<std::size_t>(j)]);
        }
      }
    }
  }
}

TEST(RegistrationKdTree, EmptyTreeFindsNothing) {
  KdTree tree;
  tree.build(nullptr, 0);
  float d = 0.f;
  EXPECT_EQ(tree.nearest(Eigen::Vector3f::Zero(), 1.f, &d), -1);
  int idx[3];
  float dd[3];
  EXPECT_EQ(tree.knn(Eigen::Vector3f::Zero(), 3, idx, dd), 0);
}

// nearestCached() must give the exact nearest neighbour for queries that move by small and large
// steps (ICP iterations): compare with a fresh tree search at every step.
TEST(RegistrationKdTree, CachedNearestIsExactForMovingQueries) {
  const auto pts = cloud(4000, 5, false);
  KdTree tree;
  tree.build(pts.data(), pts.size());
  std::mt19937 rng(17);
  std::uniform_real_distribution<float> u(-5.5f, 5.5f);
  std::normal_distribution<float> step(0.f, 1.f);
  long cached_answers = 0, total = 0;
  for (int walk = 0; walk < 200; ++walk) {
    Eigen::Vector3f q(u(rng), u(rng), 0.2f * u(rng));
    KdTree::Cache cache;
    const float max_d = walk % 3 == 0 ? 0.3f : 1.0f;
    for (int it = 0; it < 12; ++it) {
      // steps from 1 m down to 1e-4 m, as an ICP converges
      const float s = std::pow(10.f, -static_cast<float>(it) / 3.f);
      q += s * Eigen::Vector3f(step(rng), step(rng), step(rng));
      const bool was_valid = cache.valid_m > 0.f && (q - cache.q0).norm() < cache.valid_m;
      float want_d2 = 0.f, got_d2 = 0.f;
      const int want = tree.nearest(q, max_d * max_d, &want_d2);
      const int got = tree.nearestCached(q, max_d, cache, &got_d2);
      ASSERT_EQ(got >= 0, want >= 0) << "walk " << walk << " it " << it;
      if (want >= 0) {
        EXPECT_EQ(got_d2, want_d2);
        EXPECT_EQ(d2(pts[static_cast<std::size_t>(got)], q), want_d2);
      }
      cached_answers += was_valid ? 1 : 0;
      ++total;
    }
  }
  // the cache must actually answer most of the small steps (else it tests nothing)
  EXPECT_GT(cached_answers, total / 3);
}
