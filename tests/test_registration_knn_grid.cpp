// The exact grid kNN of the GPU source covariances (kern::gridKnn on a host-built grid, the same
// structure and search code the CUDA kernels use) against the registration kd-tree, and the
// shared per-point covariance math (kern::neighborCovariance) against reg::estimateCovariances.
#include <gtest/gtest.h>

#include <random>

#include "registration/kdtree.hpp"
#include "registration/knn_grid.hpp"
#include "registration/reg_internal.hpp"
#include "registration_test_data.hpp"

using namespace vdbloc;

namespace {

// Both searches are exact in float; they may order or pick differently only among points at the
// same float distance (the kd-tree keeps the first found, the grid the lower index), so sets are
// compared up to points at the k-th distance and sorted distances must agree to rounding.
constexpr float kKnnDistTol = 1e-6f;  // [m^2] FMA/rounding differences of |p - q|^2

struct KnnStats {
  std::size_t queries = 0, fallbacks = 0, set_mismatch = 0;
};

/// Every point's k nearest among pts, grid (with the brute-force fallback) vs kd-tree.
KnnStats compareWithKdTree(const std::vector<Eigen::Vector4f>& pts, int k) {
  KnnStats st;
  reg::KdTree tree;
  tree.build(pts.data(), pts.size());
  const reg::KnnGrid G = reg::buildKnnGrid(pts, reg::knnGridGeometry(pts, k));
  const kern::KnnGridView v = G.view();
  const int kk = std::min<int>(k, static_cast<int>(pts.size()));
  std::vector<int> gi(static_cast<std::size_t>(kk)), ti(static_cast<std::size_t>(kk));
  std::vector<float> gd(static_cast<std::size_t>(kk)), td(static_cast<std::size_t>(kk));
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const Eigen::Vector3f q = pts[i].head<3>();
    int count = 0;
    if (!kern::gridKnn(v, q.x(), q.y(), q.z(), kk, reg::kKnnMaxShell, gi.data(), gd.data(), count)) {
      ++st.fallbacks;
      count = reg::bruteForceKnn(pts, q, kk, gi.data(), gd.data());
    }
    const int tc = tree.knn(q, kk, ti.data(), td.data());
    ++st.queries;
    EXPECT_EQ(count, tc) << i;
    if (count != tc) continue;
    for (int j = 0; j < count; ++j) {
      EXPECT_NEAR(gd[static_cast<std::size_t>(j)], td[static_cast<std::size_t>(j)], kKnnDistTol) << i << " " << j;
      if (j > 0) {
        EXPECT_TRUE(kern::knnBefore(gd[j - 1], gi[j - 1], gd[j], gi[j])) << "grid order " << i;
      }
    }
    // same set except points tied with the k-th distance
    std::vector<int> a(gi.begin(), gi.begin() + count), b(ti.begin(), ti.begin() + tc);
    std::sort(a.begin(), a.end());
    std::sort(b.begin(), b.end());
    if (a != b) {
      ++st.set_mismatch;
      const float kth = gd[static_cast<std::size_t>(count - 1)];
      for (int j = 0; j < count; ++j) {
        if (std::binary_search(b.begin(), b.end(), gi[static_cast<std::size_t>(j)])) continue;
        EXPECT_NEAR(gd[static_cast<std::size_t>(j)], kth, kKnnDistTol) << "non-tied neighbour differs at " << i;
      }
    }
  }
  return st;
}

}  // namespace

TEST(RegistrationKnnGrid, MatchesKdTreeOnKittiSource) {
  VDBLOC_REQUIRE_DATA("kitti_pair");
  const auto kp = test::loadKittiPair(0.25);
  for (int k : {10, 20}) {
    const KnnStats st = compareWithKdTree(kp.source.points, k);
    // the fallback (a scan of all points) is for sparse neighbourhoods only; measured on this
    // source: see the printed rate (docs/registration.md, GPU section)
    std::printf("kitti source k %d: %zu points, %zu fallbacks (%.2f %%), %zu tie swaps\n", k, st.queries, st.fallbacks,
                100.0 * double(st.fallbacks) / double(st.queries), st.set_mismatch);
    EXPECT_LT(double(st.fallbacks), 0.05 * double(st.queries)) << "cell heuristic sends too many points to the scan";
    EXPECT_LE(double(st.set_mismatch), 0.01 * double(st.queries));
  }
}

TEST(RegistrationKnnGrid, MatchesKdTreeOnHardCases) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  // duplicates (distance ties), a line, a plane, a far outlier, fewer points than k
  std::vector<Eigen::Vector4f> dup, line, plane, outlier, tiny;
  for (int i = 0; i < 300; ++i) {
    const Eigen::Vector4f p(std::round(4 * u(rng)) * 0.5f, std::round(4 * u(rng)) * 0.5f, 0.f, 1.f);
    dup.push_back(p);
    line.emplace_back(10.f * u(rng), 0.f, 0.f, 1.f);
    plane.emplace_back(5.f * u(rng), 5.f * u(rng), 2.f, 1.f);
    outlier.emplace_back(u(rng), u(rng), 0.1f * u(rng), 1.f);
  }
  outlier.emplace_back(400.f, -300.f, 20.f, 1.f);
  for (int i = 0; i < 7; ++i) tiny.emplace_back(u(rng), u(rng), u(rng), 1.f);
  for (const auto* c : {&dup, &line, &plane, &outlier, &tiny}) {
    const KnnStats st = compareWithKdTree(*c, 10);
    EXPECT_EQ(st.queries, c->size());
  }
  // the isolated point must take the fallback: its neighbours are ~500 m away
  const reg::KnnGrid G = reg::buildKnnGrid(outlier, reg::knnGridGeometry(outlier, 10));
  int idx[10], count = 0;
  float d2[10];
  const auto& q = outlier.back();
  EXPECT_FALSE(kern::gridKnn(G.view(), q.x(), q.y(), q.z(), 10, reg::kKnnMaxShell, idx, d2, count));
}

TEST(RegistrationKnnGrid, SharedCovarianceMathMatchesEstimateCovariances) {
  // grid neighbours + kern::neighborCovariance (what the CUDA kernel does, in double) against the
  // CPU path (kd-tree + estimateCovariances): the same neighbours in the same order give the same
  // numbers; ties reorder at most a few
  const PointCloud room = test::syntheticRoom(2, 0.2, 0.005);
  const auto& pts = room.points;
  const int k = 10;
  reg::KdTree tree;
  tree.build(pts.data(), pts.size());
  std::vector<Eigen::Matrix3d> cpu;
  std::vector<Eigen::Vector3d> nrm;
  reg::estimateCovariances(pts, tree, k, 1e-3, &cpu, &nrm);
  const reg::KnnGrid G = reg::buildKnnGrid(pts, reg::knnGridGeometry(pts, k));
  std::size_t differ = 0;
  for (std::size_t i = 0; i < pts.size(); ++i) {
    int idx[k], count = 0;
    float d2[k];
    const Eigen::Vector3f q = pts[i].head<3>();
    if (!kern::gridKnn(G.view(), q.x(), q.y(), q.z(), k, reg::kKnnMaxShell, idx, d2, count))
      count = reg::bruteForceKnn(pts, q, k, idx, d2);
    const Eigen::Vector3d o = q.cast<double>();
    kern::NeighborMoments mom;
    for (int j = 0; j < count; ++j) mom.add(pts[static_cast<std::size_t>(idx[j])].head<3>().cast<double>() - o);
    Eigen::Matrix3d C;
    Eigen::Vector3d n;
    kern::neighborCovariance(mom, 1e-3, &C, &n);
    if ((C - cpu[i]).norm() > 1e-9) {
      ++differ;
      continue;
    }
    EXPECT_NEAR(std::abs(n.dot(nrm[i])), 1.0, 1e-9) << i;
  }
  EXPECT_LE(double(differ), 0.01 * double(pts.size()));
}
