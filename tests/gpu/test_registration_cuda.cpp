// CUDA parity of the registration hot paths with the CPU reference (label cuda, GPU machine):
// correspondences, NDT score/gradient/Hessian, final poses (shared checks), and the fused ICP /
// point-to-plane / GICP linearization (CUDA only).
#include <cstdlib>
#include <string>

#include "registration_gpu_parity.hpp"

using namespace vdbloc;
using namespace vdbloc::test::reg_parity;

#define VDBLOC_REQUIRE_CUDA() \
  if (!cudaStatus().available) GTEST_SKIP() << "CUDA unavailable: " << cudaStatus().reason

namespace {
/// The scene's target as one NDT level (1 m, DIRECT27) on the device, the scene's source set.
struct NdtDevice {
  std::vector<reg::NdtLevel> levels;
  std::shared_ptr<reg::GpuTarget> g;
  explicit NdtDevice(const Scene& S) {
    levels.push_back(reg::buildNdtLevel(S.target.points, 1.0, 6, 0.01, 0.55, 2));
    g = reg::makeGpuTarget(Backend::Cuda, reg::GpuTargetData{&S.target.points, &levels, 1.0});
    g->setSource(S.source.points);
  }
};
}  // namespace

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
    const auto gpu = g->icpLinearize(mode, T, 1.0, 0, 1.0);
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

TEST(RegistrationCuda, FusedCorrespondencesStayOnDeviceAndMatchCpu) {
  VDBLOC_REQUIRE_CUDA();
  const Scene& S = scene();
  reg::KdTree tt;
  tt.build(S.target.points.data(), S.target.size());
  std::vector<Eigen::Matrix3d> tcov;
  std::vector<Eigen::Vector3d> tn;
  reg::estimateCovariances(S.target.points, tt, 10, 1e-3, &tcov, &tn);
  auto g = reg::makeGpuTarget(Backend::Cuda, reg::GpuTargetData{&S.target.points, nullptr, 1.0, &tn, &tcov});
  g->setSource(S.source.points);
  const Pose3 T = poseFromXYZRPY(0.2, -0.1, 0.0, 0.0, 0.0, 0.04);
  (void)g->icpLinearize(0, T, 1.0, 0, 1.0);
  std::vector<int> corr;
  g->lastCorrespondences(corr);
  ASSERT_EQ(corr.size(), S.source.size());
  std::size_t mismatch = 0;
  for (std::size_t i = 0; i < S.source.size(); ++i) {
    const Eigen::Vector3f q = (T * S.source.point(i).cast<double>()).cast<float>();
    float d2;
    const int c = tt.nearest(q, 1.0f, &d2);
    if (c == corr[i]) continue;
    ++mismatch;
    ASSERT_GE(c, 0);
    ASSERT_GE(corr[i], 0);
    EXPECT_NEAR((S.target.point(static_cast<std::size_t>(corr[i])) - q).squaredNorm(), d2, kCorrDistTol);
  }
  EXPECT_LE(double(mismatch), kCorrMismatchMax * double(S.source.size()));
}

// The device reduction (block records in double, summed by the last block in block order) must
// not depend on which block finishes last: repeated evaluations are bitwise equal.
TEST(RegistrationCuda, DeviceReductionIsDeterministic) {
  VDBLOC_REQUIRE_CUDA();
  const Scene& S = scene();
  const NdtDevice dev(S);
  const auto& g = dev.g;
  const auto a = g->ndtLinearize(0, S.T_true, true);
  for (int r = 0; r < 20; ++r) {
    const auto b = g->ndtLinearize(0, S.T_true, true);
    EXPECT_EQ(a.e, b.e);
    EXPECT_EQ(a.inliers, b.inliers);
    EXPECT_TRUE(a.H == b.H);
    EXPECT_TRUE(a.b == b.b);
  }
}

// The reduced record reaches the host either through mapped pinned memory (the default) or by a
// copy into pinned memory (VDBLOC_CUDA_REG_RESULT=copy): the same kernel and reduction, so the
// same bits.
TEST(RegistrationCuda, MappedAndCopiedResultsAreIdentical) {
  VDBLOC_REQUIRE_CUDA();
  const Scene& S = scene();
  const char* old = std::getenv("VDBLOC_CUDA_REG_RESULT");
  const std::string saved = old ? old : "";
  ::unsetenv("VDBLOC_CUDA_REG_RESULT");
  const NdtDevice mapped(S);
  ::setenv("VDBLOC_CUDA_REG_RESULT", "copy", 1);
  const NdtDevice copied(S);
  if (old) ::setenv("VDBLOC_CUDA_REG_RESULT", saved.c_str(), 1);
  else ::unsetenv("VDBLOC_CUDA_REG_RESULT");
  for (const Pose3& T : {S.T_true, Pose3(S.T_true * poseFromXYZRPY(0.05, -0.02, 0.01, 0.0, 0.0, 0.01))}) {
    const auto a = mapped.g->ndtLinearize(0, T, true), b = copied.g->ndtLinearize(0, T, true);
    EXPECT_GT(a.inliers, 0);
    EXPECT_EQ(a.e, b.e);
    EXPECT_EQ(a.inliers, b.inliers);
    EXPECT_TRUE(a.H == b.H);
    EXPECT_TRUE(a.b == b.b);
  }
}

// Source covariances on the device (grid kNN + kern::neighborCovariance in double, stored as
// float) against the CPU kd-tree + estimateCovariances. Entries are O(1) (I - (1 - eps) n n^T):
// float storage gives ~1e-7; a neighbour set may differ only at distance ties, and a normal may
// turn where the two smallest eigenvalues are (nearly) equal, hence a small fraction allowed off.
constexpr double kCovParityAbs = 1e-5;
constexpr double kCovMismatchMax = 0.005;

namespace {
void expectSourceCovarianceParity(const std::vector<Eigen::Vector4f>& src, int k, const char* what) {
  auto g = reg::makeGpuTarget(Backend::Cuda, reg::GpuTargetData{&src, nullptr, 1.0});
  g->setSource(src);
  ASSERT_TRUE(g->computeSourceCovariances(k, 1e-3)) << what;
  std::vector<Eigen::Matrix3d> gpu, cpu;
  g->sourceCovariances(gpu);
  ASSERT_EQ(gpu.size(), src.size()) << what;
  reg::KdTree st;
  st.build(src.data(), src.size());
  reg::estimateCovariances(src, st, std::min<int>(k, static_cast<int>(src.size())), 1e-3, &cpu, nullptr);
  std::size_t off = 0;
  for (std::size_t i = 0; i < src.size(); ++i) off += (gpu[i] - cpu[i]).cwiseAbs().maxCoeff() > kCovParityAbs;
  EXPECT_LE(double(off), kCovMismatchMax * double(src.size()) + 1.0) << what << ": " << off << " of " << src.size();
}
}  // namespace

TEST(RegistrationCuda, SourceCovariancesMatchCpu) {
  VDBLOC_REQUIRE_CUDA();
  expectSourceCovarianceParity(scene().source.points, 10, "room k 10");
  expectSourceCovarianceParity(scene().source.points, 20, "room k 20");
  // a far outlier (the block-wide scan fallback) and a tiny cloud (k > n)
  std::vector<Eigen::Vector4f> odd = scene().source.points;
  odd.emplace_back(400.f, -300.f, 20.f, 1.f);
  odd.emplace_back(401.f, -300.f, 20.f, 1.f);
  expectSourceCovarianceParity(odd, 10, "outliers");
  std::vector<Eigen::Vector4f> tiny(odd.begin(), odd.begin() + 7);
  expectSourceCovarianceParity(tiny, 10, "tiny");
}

TEST(RegistrationCuda, SourceCovariancesMatchCpuOnKitti) {
  VDBLOC_REQUIRE_CUDA();
  VDBLOC_REQUIRE_DATA("kitti_pair");
  const auto kp = test::loadKittiPair(0.25);
  expectSourceCovarianceParity(kp.source.points, 10, "kitti k 10");
}

// Report stage on the device vs the CPU passes at the same pose. Both in double per point; the
// device reads the Gaussians in double, float copies of the normals (relative 6e-8), and sums in another order.
constexpr double kReportParityRel = 1e-5;

TEST(RegistrationCuda, NdtReportMatchesCpu) {
  VDBLOC_REQUIRE_CUDA();
  const Scene& S = scene();
  const NdtDevice dev(S);
  const std::vector<reg::NdtLevel>& levels = dev.levels;
  const auto& g = dev.g;
  for (const Pose3& T : {S.T_true, poseFromXYZRPY(0.1, 0.0, 0.0, 0.0, 0.0, 0.02)}) {
    kern::LinearSystem<double> gn;
    Eigen::Matrix<double, 6, 6> geo;
    ASSERT_TRUE(g->ndtReport(0, T, gn, geo));
    const auto cpu = reg::ndtGaussNewtonCpu(levels[0], S.source.points, T);
    Eigen::Matrix<double, 6, 6> geo_cpu = Eigen::Matrix<double, 6, 6>::Zero();
    const reg::NdtLevel& L = levels[0];
    for (std::size_t i = 0; i < S.source.size(); ++i) {
      const Eigen::Vector3d p = S.source.point(i).cast<double>();
      const Eigen::Vector3d q = T * p;
      int vi, vj, vk;
      kern::voxelCoord(float(q.x()), float(q.y()), float(q.z()), float(1.0 / L.resolution), vi, vj, vk);
      const int v = L.table.find(vi, vj, vk);
      if (v < 0) continue;
      const Eigen::Matrix<double, 1, 6> J =
          L.normal[static_cast<std::size_t>(v)].transpose() * kern::pointJacobian<double>(T.linear(), p);
      geo_cpu += J.transpose() * J;
    }
    EXPECT_EQ(gn.inliers, cpu.inliers);
    EXPECT_LT((gn.H - cpu.H).norm(), kReportParityRel * cpu.H.norm());
    EXPECT_LT((gn.b - cpu.b).norm(), kReportParityRel * cpu.H.norm());
    EXPECT_NEAR(gn.r2, cpu.r2, kReportParityRel * cpu.r2);
    EXPECT_NEAR(gn.e, cpu.e, kReportParityRel * cpu.e);
    EXPECT_NEAR(gn.r2_euclid, cpu.r2_euclid, kReportParityRel * cpu.r2_euclid);
    EXPECT_LT((geo - geo_cpu).norm(), kReportParityRel * geo_cpu.norm());
  }
}

TEST(RegistrationCuda, IcpGeometricInformationMatchesCpu) {
  VDBLOC_REQUIRE_CUDA();
  const Scene& S = scene();
  reg::KdTree tt;
  tt.build(S.target.points.data(), S.target.size());
  std::vector<Eigen::Vector3d> tn;
  reg::estimateCovariances(S.target.points, tt, 10, 1e-3, nullptr, &tn);
  auto g = reg::makeGpuTarget(Backend::Cuda, reg::GpuTargetData{&S.target.points, nullptr, 1.0, &tn, nullptr});
  g->setSource(S.source.points);
  const Pose3 T = poseFromXYZRPY(0.2, -0.1, 0.0, 0.0, 0.0, 0.04);
  (void)g->icpLinearize(1, T, 1.0, 0, 1.0);
  std::vector<int> corr;
  g->lastCorrespondences(corr);
  const Pose3 T2 = poseFromXYZRPY(0.21, -0.1, 0.0, 0.0, 0.0, 0.041);  // the report's pose differs from the last evaluation's
  Eigen::Matrix<double, 6, 6> geo;
  ASSERT_TRUE(g->icpGeometricInformation(T2, geo));
  Eigen::Matrix<double, 6, 6> cpu = Eigen::Matrix<double, 6, 6>::Zero();
  for (std::size_t i = 0; i < S.source.size(); ++i) {
    if (corr[i] < 0) continue;
    const Eigen::Matrix<double, 1, 6> J = tn[static_cast<std::size_t>(corr[i])].transpose() *
                                          kern::pointJacobian<double>(T2.linear(), S.source.point(i).cast<double>());
    cpu += J.transpose() * J;
  }
  EXPECT_LT((geo - cpu).norm(), kReportParityRel * cpu.norm());
}

// Whole results, CUDA vs CPU: the poses differ by up to kPoseParityM / kPoseParityDeg (float vs
// double evaluations), so the reported Hessians / covariances / eigenvalues, which depend on the
// pose and on the correspondences there, are compared at 2 % relative; inlier counts at 0.5 %.
constexpr double kResultParityRel = 2e-2;

TEST(RegistrationCuda, ResultReportMatchesCpu) {
  VDBLOC_REQUIRE_CUDA();
  const Scene& S = scene();
  for (RegistrationMethod m : {RegistrationMethod::Ndt, RegistrationMethod::Gicp, RegistrationMethod::Icp,
                               RegistrationMethod::IcpPlane}) {
    RegistrationSettings s;
    s.method = m;
    const auto cpu = registerPointClouds(S.source, S.target, s);
    s.backend = Backend::Cuda;
    const auto g = registerPointClouds(S.source, S.target, s);
    ASSERT_EQ(g.backend, Backend::Cuda);
    const char* name = toString(m);
    EXPECT_LT(test::poseError(cpu.T_target_source, g.T_target_source).first, kPoseParityM) << name;
    EXPECT_NEAR(double(g.num_inliers), double(cpu.num_inliers), 0.005 * double(cpu.num_inliers)) << name;
    EXPECT_LT((g.H - cpu.H).norm(), kResultParityRel * cpu.H.norm()) << name;
    EXPECT_LT((g.covariance - cpu.covariance).norm(), kResultParityRel * cpu.covariance.norm()) << name;
    EXPECT_EQ(g.degeneracy.degenerate, cpu.degeneracy.degenerate) << name;
    EXPECT_EQ(g.degeneracy.weak_directions.size(), cpu.degeneracy.weak_directions.size()) << name;
    for (int i = 0; i < 6; ++i)
      EXPECT_NEAR(g.degeneracy.eigenvalues(i), cpu.degeneracy.eigenvalues(i),
                  kResultParityRel * cpu.degeneracy.eigenvalues.cwiseAbs().maxCoeff())
          << name << " eigenvalue " << i;
    EXPECT_NEAR(g.rmse, cpu.rmse, kResultParityRel * cpu.rmse + 1e-4) << name;
  }
}

// The DIRECT1 warm stage on the device (containing voxel through the Gaussian table) against
// ndtLinearizeCpu with neighbor_mode Direct1; same float-vs-double reasoning as the NDT parity.
TEST(RegistrationCuda, NdtDirect1MatchesCpu) {
  VDBLOC_REQUIRE_CUDA();
  const Scene& S = scene();
  const NdtDevice dev(S);
  const std::vector<reg::NdtLevel>& levels = dev.levels;
  const auto& g = dev.g;
  ASSERT_TRUE(g->hasNdtDirect1());
  for (const Pose3& T : {Pose3::Identity(), S.T_true, poseFromXYZRPY(0.1, 0.0, 0.0, 0.0, 0.0, 0.02)}) {
    const auto cpu = reg::ndtLinearizeCpu(levels[0], S.source.points, T, static_cast<int>(NdtNeighbors::Direct1), true);
    const auto gpu = g->ndtLinearizeDirect1(0, T, true);
    EXPECT_EQ(cpu.inliers, gpu.inliers);
    EXPECT_NEAR(gpu.e, cpu.e, kNdtParityRel * std::abs(cpu.e));
    EXPECT_LT((gpu.b - cpu.b).norm(), kNdtParityRel * cpu.b.norm() + 1e-6);
    EXPECT_LT((gpu.H - cpu.H).norm(), kNdtParityRel * cpu.H.norm());
    EXPECT_NEAR(gpu.r2_euclid, cpu.r2_euclid, kNdtParityRel * cpu.r2_euclid);
  }
}

// Registration::setTarget re-targets the resident device object (GpuTarget::retarget: stream and
// buffers kept) instead of making a new one: see expectRetargetMatchesFresh.
TEST(RegistrationCuda, RetargetGivesTheResultOfAFreshTarget) {
  VDBLOC_REQUIRE_CUDA();
  expectRetargetMatchesFresh(Backend::Cuda);
}
