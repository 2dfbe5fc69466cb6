// CUDA parity of the registration hot paths with the CPU reference (label cuda, GPU machine):
// correspondences, NDT score/gradient/Hessian, and final poses.
#include <gtest/gtest.h>

#include "registration/reg_gpu.hpp"
#include "registration_test_data.hpp"
#include "vdbloc/core/transform.hpp"
#include "vdbloc/registration/registration.hpp"

using namespace vdbloc;

namespace {
// The kernel works in float32 (FMA contraction) and reduces 128 points per block in float; the CPU works in
// double. Per-point relative rounding ~1e-6 and sums of ~1e4 terms give ~1e-4 relative; the e^-18
// cut-off can flip for terms at the margin (each < 2e-8 of a peak). Hence 1e-3 relative.
constexpr double kNdtParityRel = 1e-3;
// Nearest neighbours: exact on both sides, but float distance ties/rounding may pick another
// point at the same distance: mismatches must be rare and at (float-)equal distance.
constexpr double kCorrMismatchMax = 0.005;
constexpr float kCorrDistTol = 1e-4f;  // [m^2]
// Final poses: same algorithm, float vs double derivatives -> sub-millimetre differences.
constexpr double kPoseParityM = 2e-3;
constexpr double kPoseParityDeg = 0.02;

struct Scene {
  PointCloud target, source;
  Pose3 T_true;
};
const Scene& scene() {
  static const Scene s = [] {
    Scene c;
    c.target = test::syntheticRoom(1, 0.1);
    c.T_true = poseFromXYZRPY(0.25, -0.15, 0.04, 0.01, -0.01, 0.06);
    c.source = transformCloud(test::syntheticRoom(2, 0.2, 0.005), c.T_true.inverse());
    return c;
  }();
  return s;
}
}  // namespace

TEST(RegistrationCuda, NdtScoreGradientHessianMatchCpu) {
  if (!cudaStatus().available) GTEST_SKIP() << "CUDA unavailable: " << cudaStatus().reason;
  const Scene& S = scene();
  std::vector<reg::NdtLevel> levels;
  levels.push_back(reg::buildNdtLevel(S.target.points, 1.0, 6, 0.01, 0.55, 2));
  levels.push_back(reg::buildNdtLevel(S.target.points, 0.5, 6, 0.01, 0.55, 1));
  auto g = reg::makeGpuTarget(Backend::Cuda, reg::GpuTargetData{&S.target.points, &levels, 1.0});
  g->setSource(S.source.points);
  for (int li = 0; li < 2; ++li) {
    for (const Pose3& T : {Pose3::Identity(), S.T_true, poseFromXYZRPY(0.1, 0.0, 0.0, 0.0, 0.0, 0.02)}) {
      const auto cpu = reg::ndtLinearizeCpu(levels[static_cast<std::size_t>(li)], S.source.points, T,
                                            levels[static_cast<std::size_t>(li)].neighbor_mode, true);
      const auto gpu = g->ndtLinearize(li, T, true);
      EXPECT_EQ(cpu.inliers, gpu.inliers);
      EXPECT_NEAR(gpu.e, cpu.e, kNdtParityRel * std::abs(cpu.e));
      EXPECT_LT((gpu.b - cpu.b).norm(), kNdtParityRel * cpu.b.norm() + 1e-6) << cpu.b.transpose() << "\n"
                                                                             << gpu.b.transpose();
      EXPECT_LT((gpu.H - cpu.H).norm(), kNdtParityRel * cpu.H.norm()) << cpu.H << "\n\n" << gpu.H;
      const auto gpu_nh = g->ndtLinearize(li, T, false);
      EXPECT_EQ(gpu_nh.H.norm(), 0.0);
      EXPECT_NEAR(gpu_nh.e, gpu.e, 1e-9 * std::abs(gpu.e));
    }
  }
}

TEST(RegistrationCuda, CorrespondencesMatchCpuKdTree) {
  if (!cudaStatus().available) GTEST_SKIP() << "CUDA unavailable: " << cudaStatus().reason;
  const Scene& S = scene();
  for (double max_d : {1.0, 0.3}) {
    auto g = reg::makeGpuTarget(Backend::Cuda, reg::GpuTargetData{&S.target.points, nullptr, max_d});
    g->setSource(S.source.points);
    reg::KdTree tree;
    tree.build(S.target.points.data(), S.target.size());
    const Pose3 T = poseFromXYZRPY(0.2, -0.1, 0.0, 0.0, 0.0, 0.04);
    std::vector<int> corr;
    g->correspondences(T, max_d, corr);
    ASSERT_EQ(corr.size(), S.source.size());
    std::size_t mismatch = 0, found = 0;
    for (std::size_t i = 0; i < S.source.size(); ++i) {
      const Eigen::Vector3f q = (T * S.source.point(i).cast<double>()).cast<float>();
      float d2;
      const int c = tree.nearest(q, float(max_d * max_d), &d2);
      found += c >= 0;
      if (c == corr[i]) continue;
      ++mismatch;
      ASSERT_GE(c, 0);
      ASSERT_GE(corr[i], 0);
      const float dg = (S.target.point(static_cast<std::size_t>(corr[i])) - q).squaredNorm();
      EXPECT_NEAR(dg, d2, kCorrDistTol);
    }
    EXPECT_GT(found, S.source.size() / 2);
    EXPECT_LE(double(mismatch), kCorrMismatchMax * double(S.source.size())) << mismatch << " mismatches";
  }
}

TEST(RegistrationCuda, FinalPoseMatchesCpu) {
  if (!cudaStatus().available) GTEST_SKIP() << "CUDA unavailable: " << cudaStatus().reason;
  Scene S = scene();  // the same sparser source as the Vulkan test
  S.source = transformCloud(test::syntheticRoom(3, 0.35, 0.005), S.T_true.inverse());
  for (RegistrationMethod m : {RegistrationMethod::Ndt, RegistrationMethod::Gicp}) {
    RegistrationSettings s;
    s.method = m;
    const auto cpu = registerPointClouds(S.source, S.target, s);
    s.backend = Backend::Cuda;
    const auto cu = registerPointClouds(S.source, S.target, s);
    EXPECT_EQ(cu.backend, Backend::Cuda);
    const auto [et, er] = test::poseError(cpu.T_target_source, cu.T_target_source);
    EXPECT_LT(et, kPoseParityM) << toString(m);
    EXPECT_LT(er, kPoseParityDeg) << toString(m);
    EXPECT_EQ(cu.converged, cpu.converged) << toString(m) << " iterations cpu " << cpu.iterations << " vulkan " << cu.iterations;
    EXPECT_LT(test::poseError(cu.T_target_source, S.T_true).first, 0.02) << toString(m);
  }
}

// Fused nearest neighbour + ICP / point-to-plane / GICP factor + reduction against the CPU factors
// (double) over the CPU kd-tree correspondences. Same float-vs-double reasoning as NDT.
constexpr double kIcpParityRel = 1e-3;

TEST(RegistrationCuda, FusedIcpLinearizationMatchesCpu) {
  if (!cudaStatus().available) GTEST_SKIP() << "CUDA unavailable: " << cudaStatus().reason;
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
