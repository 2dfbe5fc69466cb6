// CUDA parity of the registration hot paths with the CPU reference (label cuda, GPU machine):
// correspondences, NDT score/gradient/Hessian, final poses (shared checks), and the fused ICP /
// point-to-plane / GICP linearization (CUDA only).
#include "registration_gpu_parity.hpp"

using namespace vdbloc;
using namespace vdbloc::test::reg_parity;

#define VDBLOC_REQUIRE_CUDA() \
  if (!cudaStatus().available) GTEST_SKIP() << "CUDA unavailable: " << cudaStatus().reason

TEST(RegistrationCuda, NdtScoreGradientHessianMatchCpu) {
  VDBLOC_REQUIRE_CUDA();
  expectNdtParity(Backend::Cuda);
}

TEST(RegistrationCuda, CorrespondencesMatchCpuKdTree) {
  VDBLOC_REQUIRE_CUDA();
  expectCorrespondenceParity(Backend::Cuda);
}

TEST(RegistrationCuda, FinalPoseMatchesCpu) {
  VDBLOC_REQUIRE_CUDA();
  expectFinalPoseParity(Backend::Cuda);
}

// Fused nearest neighbour + ICP / point-to-plane / GICP factor + reduction against the CPU factors
// (double) over the CPU kd-tree correspondences. Same float-vs-double reasoning as NDT.
constexpr double kIcpParityRel = 1e-3;

TEST(RegistrationCuda, FusedIcpLinearizationMatchesCpu) {
  VDBLOC_REQUIRE_CUDA();
  const Scene& S = scene();
  reg::KdTree tt, st;
  tt.build(S.target.points.data(), S.target.size());
  st.build(S.source.points.data(), S.source.size());
  std::vector<Eigen::Matrix3d> tcov, scov;
  std::vector<Eigen::Vector3d> tn;
  reg::estimateCovariances(S.target.points, tt, 10, 1e-3, &tcov, &tn);
  reg::estimateCovariances(S.source.points, st, 10, 1e-3, &scov, nullptr);
  auto g = reg::makeGpuTarget(Backend::Cuda, reg::GpuTargetData{&S.target.points, nullptr, 1.0, &tn, &tcov});
  ASSERT_TRUE(g->hasFusedLinearize());
  g->setSource(S.source.points);
  g->setSourceCovariances(scov);
  const Pose3 T = poseFromXYZRPY(0.2, -0.1, 0.0, 0.0, 0.0, 0.04);
  for (int mode : {0, 1, 2}) {
    std::vector<int> corr;
    const auto gpu = g->icpLinearize(mode, T, 1.0, 0, 1.0, corr);
    kern::LinearSystem<double> cpu;
    for (std::size_t i = 0; i < S.source.size(); ++i) {
      const Eigen::Vector3d p = S.source.point(i).cast<double>();
      float d2;
      const int j = tt.nearest((T * p).cast<float>(), 1.0f, &d2);
      if (j < 0) continue;
      const Eigen::Vector3d q = S.target.point(static_cast<std::size_t>(j)).cast<double>();
      if (mode == 0) kern::linearizePointToPoint<double>(T.linear(), T.translation(), p, q, 0, 1.0, cpu);
      else if (mode == 1)
        kern::linearizePointToPlane<double>(T.linear(), T.translation(), p, q, tn[static_cast<std::size_t>(j)], 0, 1.0, cpu);
      else
        kern::linearizeGicp<double>(T.linear(), T.translation(), p, scov[i], q, tcov[static_cast<std::size_t>(j)], 0,
                                    1.0, cpu);
    }
    EXPECT_NEAR(double(gpu.inliers), double(cpu.inliers), 0.005 * cpu.inliers) << mode;
    EXPECT_LT((gpu.H - cpu.H).norm(), kIcpParityRel * cpu.H.norm() * 5) << mode;  // + rare tie flips
    EXPECT_LT((gpu.b - cpu.b).norm(), kIcpParityRel * cpu.H.norm()) << mode;
    EXPECT_NEAR(gpu.e, cpu.e, 5 * kIcpParityRel * std::abs(cpu.e)) << mode;
  }
}
