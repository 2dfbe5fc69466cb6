// Registration on real data: kitti_pair (every method against the ground truth), room_scans
// (forward/backward agreement from the classic NDT guess), a small convergence-basin sweep.
#include <gtest/gtest.h>

#include <random>

#include "registration_test_data.hpp"
#include "vdbloc/registration/level_set_field.hpp"
#include "vdbloc/registration/registration.hpp"

using namespace vdbloc;
using vdbloc::test::poseError;

namespace {
// Acceptance of the issue: the two published ground-truth estimates differ by 0.02 m / 0.23 deg.
constexpr double kKittiTolM = 0.05;
constexpr double kKittiTolDeg = 0.5;
// room_scans has no ground truth; forward/backward must agree to the accuracy of the methods.
constexpr double kRoomAgreeM = 0.05;
constexpr double kRoomAgreeDeg = 0.5;
// Measured success counts (of 8 starts) minus one trial of margin: see docs/registration.md.
const std::map<RegistrationMethod, int> kBasinFloor = {{RegistrationMethod::Icp, 6},
                                                       {RegistrationMethod::IcpPlane, 7},
                                                       {RegistrationMethod::Gicp, 7},
                                                       {RegistrationMethod::Ndt, 7}};

const test::KittiPair& kitti() {
  static const test::KittiPair k = test::loadKittiPair(0.25);
  return k;
}

RegistrationSettings settingsFor(RegistrationMethod m) {
  RegistrationSettings s;
  s.method = m;
  s.max_correspondence_distance_m = 1.0;
  s.num_neighbors = 10;
  s.ndt_resolution_m = 1.0;
  s.max_iterations = 64;
  return s;
}
}  // namespace

class KittiPairMethods : public ::testing::TestWithParam<RegistrationMethod> {};

TEST_P(KittiPairMethods, MatchesGroundTruthFromIdentity) {
  VDBLOC_REQUIRE_DATA("kitti_pair");
  const auto& k = kitti();
  const RegistrationSettings s = settingsFor(GetParam());
  Registration reg(s);
  reg.setTarget(k.target);
  const RegistrationResult r = reg.align(k.source);
  const auto [et, er] = poseError(r.T_target_source, k.T_target_source);
  std::printf("[kitti] %-9s err %.4f m %.3f deg, iters %d, conv %d, inliers %.3f, rmse %.3f m, %.1f ms (+%.1f target)\n",
              toString(s.method), et, er, r.iterations, int(r.converged), r.inlier_ratio, r.rmse, r.milliseconds.at("total"),
              reg.targetBuildMilliseconds());
  EXPECT_TRUE(r.converged);
  EXPECT_LT(et, kKittiTolM);
  EXPECT_LT(er, kKittiTolDeg);
  EXPECT_GT(r.inlier_ratio, 0.5);
  EXPECT_FALSE(r.degeneracy.degenerate);
  EXPECT_TRUE(r.covariance.allFinite());
  EXPECT_GT(r.covariance.diagonal().minCoeff(), 0.0);
  // rmse is a per-inlier distance: within the correspondence gate for the point methods; for NDT
  // the distance to the mean of the containing voxel, so below the voxel's half-diagonal (a point
  // counted once, not once per neighbour voxel)
  EXPECT_GT(r.rmse, 0.0);
  const double rmse_cap = s.method == RegistrationMethod::Ndt ? 0.5 * std::sqrt(3.0) * s.ndt_resolution_m
                                                              : s.max_correspondence_distance_m;
  EXPECT_LT(r.rmse, rmse_cap) << toString(s.method);
}

INSTANTIATE_TEST_SUITE_P(AllPointMethods, KittiPairMethods,
                         ::testing::Values(RegistrationMethod::Icp, RegistrationMethod::IcpPlane,
                                           RegistrationMethod::Gicp, RegistrationMethod::Ndt),
                         [](const auto& info) {
                           std::string n = toString(info.param);
                           for (auto& c : n)
                             if (c == '-') c = '_';
                           return n;
                         });

// Direct method against a level set of the (full-resolution) target scan: 0.2 m voxels with a
// 1 m band (the identity start is 0.49 m off), Huber 0.1 m.
TEST(KittiPairDirect, MatchesGroundTruthFromIdentity) {
  VDBLOC_REQUIRE_DATA("kitti_pair");
  const auto& k = kitti();
  LevelSetBuildSettings ls;
  ls.voxel_m = 0.2;
  ls.band_voxels = 5;
  const LevelSetMap map = LevelSetMap::build(test::loadCloud(test::dataDir() / "kitti_pair" / "target.ply"), ls);
  RegistrationSettings s;
  s.method = RegistrationMethod::Direct;
  s.direct_max_distance_m = 1.0;
  s.robust_kernel = RobustKernel::Huber;
  s.robust_scale = 0.1;
  Registration reg(s);
  reg.setTarget(std::make_shared<LevelSetDistanceField>(map));
  const auto r = reg.align(k.source);
  const auto [et, er] = poseError(r.T_target_source, k.T_target_source);
  std::printf("[kitti] direct    err %.4f m %.3f deg, iters %d, conv %d, inliers %.3f, %.1f ms\n", et, er, r.iterations,
              int(r.converged), r.inlier_ratio, r.milliseconds.at("total"));
  EXPECT_TRUE(r.converged);
  EXPECT_LT(et, kKittiTolM);
  EXPECT_LT(er, kKittiTolDeg);
  EXPECT_FALSE(r.degeneracy.degenerate);
}

// room_scans from the classic PCL NDT example guess; forward (scan2 -> scan1) and backward
// (scan1 -> scan2, from the inverse guess) must compose to identity.
TEST(RoomScans, ForwardAndBackwardAgree) {
  VDBLOC_REQUIRE_DATA("room_scans");
  const auto d = test::dataDir() / "room_scans";
  const PointCloud s1 = voxelDownsample(test::loadCloud(d / "room_scan1.pcd"), 0.2);
  const PointCloud s2 = voxelDownsample(test::loadCloud(d / "room_scan2.pcd"), 0.2);
  const Pose3 guess = poseFromXYZRPY(1.79387, 0.720047, 0, 0, 0, 0.6931);
  for (RegistrationMethod m : {RegistrationMethod::Ndt, RegistrationMethod::Gicp, RegistrationMethod::Icp,
                               RegistrationMethod::IcpPlane}) {
    RegistrationSettings s = settingsFor(m);
    s.max_correspondence_distance_m = 0.5;  // indoor: 0.2 m voxels, the guess is within ~0.7 m
    const auto fwd = registerPointClouds(s2, s1, s, guess);
    const auto bwd = registerPointClouds(s1, s2, s, guess.inverse());
    const auto [et, er] = poseError(fwd.T_target_source * bwd.T_target_source, Pose3::Identity());
    const auto [gt, gr] = poseError(fwd.T_target_source, guess);
    std::printf("[room] %-9s fwd-bwd %.4f m %.3f deg (moved %.3f m %.2f deg from the guess), %d/%d iters\n",
                toString(m), et, er, gt, gr, fwd.iterations, bwd.iterations);
    EXPECT_TRUE(fwd.converged) << toString(m);
    EXPECT_TRUE(bwd.converged) << toString(m);
    EXPECT_LT(et, kRoomAgreeM) << toString(m);
    EXPECT_LT(er, kRoomAgreeDeg) << toString(m);
    EXPECT_GT(fwd.inlier_ratio, 0.5) << toString(m);
  }
}

// Convergence basin on kitti_pair: random starts up to 1 m / 10 deg around the ground truth
// (a few trials per method here; the full sweep with the table is in bench/ and docs).
TEST(KittiPairBasin, SuccessRateAboveMeasuredFloor) {
  VDBLOC_REQUIRE_DATA("kitti_pair");
  const auto& k = kitti();
  std::mt19937 rng(2024);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  constexpr int kTrials = 8;
  std::vector<Pose3> starts;
  for (int t = 0; t < kTrials; ++t) {
    Eigen::Vector3d dt(u(rng), u(rng), 0.2 * u(rng));
    dt *= std::abs(u(rng)) / std::max(dt.norm(), 1e-9);  // |dt| <= 1 m
    const double yaw = 10.0 * M_PI / 180.0 * u(rng);
    starts.push_back(k.T_target_source * poseFromXYZRPY(dt.x(), dt.y(), dt.z(), 0, 0, yaw));
  }
  for (RegistrationMethod m : {RegistrationMethod::Icp, RegistrationMethod::IcpPlane, RegistrationMethod::Gicp,
                               RegistrationMethod::Ndt}) {
    Registration reg(settingsFor(m));
    reg.setTarget(k.target);
    int ok = 0;
    for (const auto& T0 : starts) {
      const auto r = reg.align(k.source, T0);
      const auto [et, er] = poseError(r.T_target_source, k.T_target_source);
      ok += (et < kKittiTolM && er < kKittiTolDeg) ? 1 : 0;
    }
    std::printf("[basin] %-9s %d/%d\n", toString(m), ok, kTrials);
    EXPECT_GE(ok, kBasinFloor.at(m)) << toString(m);
  }
}
