// Parity checks of the GPU registration hot paths (CUDA and Vulkan) against the CPU reference:
// correspondences, NDT score/gradient/Hessian, and final poses. Shared by
// tests/gpu/test_registration_cuda.cpp (label cuda) and tests/test_registration_vulkan.cpp
// (lavapipe in CI): both backends are held to the same tolerances.
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>

#include "registration/reg_gpu.hpp"
#include "registration_test_data.hpp"
#include "vdbloc/core/transform.hpp"
#include "vdbloc/registration/registration.hpp"

namespace vdbloc::test::reg_parity {

// The shaders (and the CUDA kernels with VDBLOC_CUDA_REG_PRECISION=float) work in float32 (FMA
// contraction) and reduce 128 points per workgroup in float; the CPU works in double (CUDA by
// default too, with the NDT Gaussians in double and float copies of the points: well inside these
// bounds). Per-point relative rounding ~1e-6 and sums of ~1e4 terms give
// ~1e-4 relative; the e^-18 cut-off can flip for terms at the margin (each < 2e-8 of a peak).
// Hence 1e-3 relative.
constexpr double kNdtParityRel = 1e-3;
// Nearest neighbours: exact on both sides, but float distance ties/rounding may pick another
// point at the same distance: mismatches must be rare and at (float-)equal distance.
constexpr double kCorrMismatchMax = 0.005;
constexpr float kCorrDistTol = 1e-4f;  // [m^2]
// Final poses: same algorithm, float vs double derivatives -> sub-millimetre differences.
constexpr double kPoseParityM = 2e-3;
constexpr double kPoseParityDeg = 0.02;
// rmse (sqrt of the summed squared Euclidean residuals over the inliers at the final pose): the
// poses differ by < kPoseParityM against residuals of centimetres to decimetres, and the sums carry
// the float rounding of kNdtParityRel; 1 % relative (and at most 1 mm) keeps clear of both while a
// missing term (rmse 0, or a term set short) fails.
constexpr double kRmseParityRel = 0.01;
constexpr double kRmseParityAbsM = 1e-3;

struct Scene {
  PointCloud target, source;
  Pose3 T_true;
};
inline const Scene& scene() {
  static const Scene s = [] {
    Scene c;
    c.target = test::syntheticRoom(1, 0.1);
    c.T_true = poseFromXYZRPY(0.25, -0.15, 0.04, 0.01, -0.01, 0.06);
    c.source = transformCloud(test::syntheticRoom(2, 0.2, 0.005), c.T_true.inverse());
    return c;
  }();
  return s;
}

/// NDT score, gradient and Hessian per level and pose, GPU vs ndtLinearizeCpu.
inline void expectNdtParity(Backend backend) {
  const Scene& S = scene();
  std::vector<reg::NdtLevel> levels;
  levels.push_back(reg::buildNdtLevel(S.target.points, 1.0, 6, 0.01, 0.55, 2));
  levels.push_back(reg::buildNdtLevel(S.target.points, 0.5, 6, 0.01, 0.55, 1));
  auto g = reg::makeGpuTarget(backend, reg::GpuTargetData{&S.target.points, &levels, 1.0});
  g->setSource(S.source.points);
  for (int li = 0; li < 2; ++li) {
    for (const Pose3& T : {Pose3::Identity(), S.T_true, poseFromXYZRPY(0.1, 0.0, 0.0, 0.0, 0.0, 0.02)}) {
      const auto cpu = reg::ndtLinearizeCpu(levels[static_cast<std::size_t>(li)], S.source.points, T,
                                            levels[static_cast<std::size_t>(li)].neighbor_mode, true);
      const auto gpu = g->ndtLinearize(li, T, true);
      EXPECT_EQ(cpu.inliers, gpu.inliers);
      EXPECT_NEAR(gpu.e, cpu.e, kNdtParityRel * std::abs(cpu.e));
      ASSERT_GT(cpu.r2_euclid, 0.0);
      EXPECT_NEAR(gpu.r2, cpu.r2, kNdtParityRel * std::abs(cpu.r2)) << "sum of Mahalanobis terms";
      EXPECT_NEAR(gpu.r2_euclid, cpu.r2_euclid, kNdtParityRel * cpu.r2_euclid) << "sum of squared residuals (rmse)";
      EXPECT_LT((gpu.b - cpu.b).norm(), kNdtParityRel * cpu.b.norm() + 1e-6) << cpu.b.transpose() << "\n"
                                                                             << gpu.b.transpose();
      EXPECT_LT((gpu.H - cpu.H).norm(), kNdtParityRel * cpu.H.norm()) << cpu.H << "\n\n" << gpu.H;
      const auto gpu_nh = g->ndtLinearize(li, T, false);
      EXPECT_EQ(gpu_nh.H.norm(), 0.0);
      EXPECT_NEAR(gpu_nh.e, gpu.e, 1e-9 * std::abs(gpu.e));
    }
  }
}

/// Nearest-neighbour correspondences, GPU vs the CPU kd-tree.
inline void expectCorrespondenceParity(Backend backend) {
  const Scene& S = scene();
  for (double max_d : {1.0, 0.3}) {
    auto g = reg::makeGpuTarget(backend, reg::GpuTargetData{&S.target.points, nullptr, max_d});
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

/// Whole NDT and GICP registrations, GPU vs CPU, and both near the truth.
inline void expectFinalPoseParity(Backend backend) {
  Scene S = scene();  // a sparser source keeps the lavapipe run short
  S.source = transformCloud(test::syntheticRoom(3, 0.35, 0.005), S.T_true.inverse());
  for (RegistrationMethod m : {RegistrationMethod::Ndt, RegistrationMethod::Gicp}) {
    RegistrationSettings s;
    s.method = m;
    const auto cpu = registerPointClouds(S.source, S.target, s);
    s.backend = backend;
    const auto g = registerPointClouds(S.source, S.target, s);
    EXPECT_EQ(g.backend, backend);
    const auto [et, er] = test::poseError(cpu.T_target_source, g.T_target_source);
    EXPECT_LT(et, kPoseParityM) << toString(m);
    EXPECT_LT(er, kPoseParityDeg) << toString(m);
    EXPECT_EQ(g.converged, cpu.converged) << toString(m) << " iterations cpu " << cpu.iterations << " gpu " << g.iterations;
    ASSERT_GT(cpu.rmse, 0.0) << toString(m);
    std::printf("%s rmse: cpu %.6f m, gpu %.6f m\n", toString(m), cpu.rmse, g.rmse);
    EXPECT_NEAR(g.rmse, cpu.rmse, std::min(kRmseParityAbsM, kRmseParityRel * cpu.rmse)) << toString(m);
    EXPECT_LT(test::poseError(g.T_target_source, S.T_true).first, 0.02) << toString(m);
  }
}

/// A Registration that is given new targets (smaller and larger than the first, so device buffers
/// are reused and grown) aligns exactly as a fresh Registration with that target does: the same
/// pose bits, iterations and RMSE, and the first target again gives the first result. CUDA keeps
/// its device object across setTarget (GpuTarget::retarget); Vulkan makes a new one.
inline void expectRetargetMatchesFresh(Backend backend) {
  const Scene& S = scene();
  const PointCloud source = transformCloud(test::syntheticRoom(3, 0.35, 0.005), S.T_true.inverse());
  const PointCloud small = test::syntheticRoom(4, 0.2), large = test::syntheticRoom(5, 0.07);
  for (RegistrationMethod m : {RegistrationMethod::Ndt, RegistrationMethod::Gicp}) {
    RegistrationSettings s;
    s.method = m;
    s.backend = backend;
    Registration reused(s);
    reused.setTarget(S.target);
    const auto first = reused.align(source, Pose3::Identity());
    EXPECT_EQ(first.backend, backend);
    for (const PointCloud* t : {&small, &large, &S.target}) {
      reused.setTarget(*t);
      const auto a = reused.align(source, Pose3::Identity());
      Registration fresh(s);
      fresh.setTarget(*t);
      const auto b = fresh.align(source, Pose3::Identity());
      EXPECT_TRUE(a.T_target_source.matrix() == b.T_target_source.matrix()) << toString(m) << ", " << t->size() << " target points";
      EXPECT_EQ(a.iterations, b.iterations) << toString(m);
      EXPECT_EQ(a.rmse, b.rmse) << toString(m);
    }
    const auto again = reused.align(source, Pose3::Identity());
    EXPECT_TRUE(again.T_target_source.matrix() == first.T_target_source.matrix()) << toString(m);
  }
}

}  // namespace vdbloc::test::reg_parity
