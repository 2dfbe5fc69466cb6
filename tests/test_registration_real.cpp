// Registration on real data: kitti_pair (every method against the ground truth), room_scans
// (forward/backward agreement from the classic NDT guess), a small convergence-basin sweep.
#include <gtest/gtest.h>

#include <random>

#include "registration_test_data.hpp"
#include "vdbloc/registration/registration.hpp"

using namespace vdbloc;
using vdbloc::test::poseError;

namespace {
// Acceptance of the issue: the two published ground-truth estimates differ by 0.02 m / 0.23 deg.
constexpr double kKittiTolM = 0.05;
constexpr double kKittiTolDeg = 0.5;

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
  std::printf("[kitti] %-9s err %.4f m %.3f deg, iters %d, conv %d, inliers %.3f, %.1f ms (+%.1f target)\n",
              toString(s.method), et, er, r.iterations, int(r.converged), r.inlier_ratio, r.milliseconds.at("total"),
              reg.targetBuildMilliseconds());
  EXPECT_TRUE(r.converged);
  EXPECT_LT(et, kKittiTolM);
  EXPECT_LT(er, kKittiTolDeg);
  EXPECT_GT(r.inlier_ratio, 0.5);
  EXPECT_FALSE(r.degeneracy.degenerate);
  EXPECT_TRUE(r.covariance.allFinite());
  EXPECT_GT(r.covariance.diagonal().minCoeff(), 0.0);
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
