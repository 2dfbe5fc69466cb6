// Registration on synthetic data: analytic derivative checks (NDT, direct), convergence of every
// method in a synthetic room, DOF locking, covariance against the spread of noisy repeats,
// degeneracy of collinear/planar scenes, and bad input.
#include <gtest/gtest.h>

#include <random>

#include "registration/reg_gpu.hpp"
#include "registration_test_data.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/transform.hpp"
#include "vdbloc/registration/registration.hpp"

using namespace vdbloc;
using vdbloc::test::poseError;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;

namespace {
Pose3 retractTest(const Pose3& T, const Vec6& d) {  // same parameterisation as the library
  Pose3 o = T;
  const Eigen::Vector3d phi = d.tail<3>();
  const double th = phi.norm();
  o.translation() = T.translation() + T.linear() * d.head<3>();
  if (th > 0) o.linear() = T.linear() * Eigen::AngleAxisd(th, phi / th).toRotationMatrix();
  return o;
}

PointCloud randomCloudNear(const PointCloud& c, std::size_t n, double noise, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<std::size_t> pick(0, c.size() - 1);
  std::normal_distribution<float> nz(0.f, static_cast<float>(noise));
  PointCloud o;
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3f p = c.point(pick(rng));
    o.push_back(p + Eigen::Vector3f(nz(rng), nz(rng), nz(rng)));
  }
  return o;
}
}  // namespace

// ---- analytic derivatives --------------------------------------------------------------------

// Finite-difference steps/tolerances: double precision central differences with h = 1e-6 have a
// truncation + rounding error well below 1e-5 relative for these smooth terms.
constexpr double kFdStep = 1e-6;
constexpr double kFdRelTol = 1e-4;
// second differences: h = 1e-4 keeps O(h^2) truncation and eps*f/h^2 rounding near 1e-8 relative
constexpr double kFdHessStep = 1e-4;

TEST(RegistrationNdt, GradientAndHessianMatchFiniteDifferences) {
  const PointCloud room = test::syntheticRoom(3, 0.08);
  const reg::NdtLevel L = reg::buildNdtLevel(room.points, 1.0, 6, 0.01, 0.55);
  ASSERT_GT(L.coords.size(), 50u);
  const PointCloud src = randomCloudNear(room, 400, 0.05, 11);
  const Pose3 T = poseFromXYZRPY(0.12, -0.08, 0.03, 0.01, -0.02, 0.05);
  for (int mode : {0, 1, 2}) {
    const auto sys = reg::ndtLinearizeCpu(L, src.points, T, mode, true);
    ASSERT_GT(sys.inliers, 100);
    // the voxel association is piecewise constant: freeze it at T so that the finite differences
    // see the smooth score (the analytic derivatives are those of the frozen association too)
    int off[27][3];
    const int no = reg::ndtNeighborOffsets(mode, off);
    std::vector<std::pair<Eigen::Vector3d, std::size_t>> pairs;
    for (const auto& p4 : src.points) {
      const Eigen::Vector3d q = T * p4.head<3>().cast<double>();
      int vi, vj, vk;
      kern::voxelCoord(float(q.x()), float(q.y()), float(q.z()), 1.0f, vi, vj, vk);
      for (int o = 0; o < no; ++o) {
        const int v = L.table.find(vi + off[o][0], vj + off[o][1], vk + off[o][2]);
        if (v >= 0) pairs.emplace_back(p4.head<3>().cast<double>(), static_cast<std::size_t>(v));
      }
    }
    auto cost = [&](const Vec6& d) {
      const Pose3 X = retractTest(T, d);
      kern::LinearSystem<double> acc;
      for (const auto& [p, u] : pairs)
        kern::linearizeNdt<double>(X.linear(), X.translation(), p, L.mean_d[u], L.icov[u], L.d1, L.d2, false, acc);
      return acc.e;
    };
    EXPECT_NEAR(cost(Vec6::Zero()), sys.e, 1e-9 * std::abs(sys.e));
    Vec6 g_fd;
    Mat6 H_fd;
    for (int i = 0; i < 6; ++i) {
      Vec6 d = Vec6::Zero();
      d(i) = kFdStep;
      g_fd(i) = (cost(d) - cost(-d)) / (2 * kFdStep);
      // Hessian of g(d) = f(T (+) d): second-order central differences of the cost
      for (int j = 0; j < 6; ++j) {
        Vec6 a = Vec6::Zero(), b = Vec6::Zero();
        a(i) = kFdHessStep;
        b(j) = kFdHessStep;
        H_fd(i, j) = (cost(a + b) - cost(a - b) - cost(b - a) + cost(-a - b)) / (4 * kFdHessStep * kFdHessStep);
      }
    }
    EXPECT_LT((g_fd - sys.b).norm(), kFdRelTol * std::max(1.0, sys.b.norm())) << "mode " << mode << "\n"
                                                                           << g_fd.transpose() << "\n"
                                                                           << sys.b.transpose();
    EXPECT_LT((H_fd - sys.H).norm(), kFdRelTol * std::max(1.0, sys.H.norm())) << "mode " << mode << "\n"
                                                                           << H_fd << "\n\n"
                                                                           << sys.H;
  }
}

TEST(RegistrationDirect, GradientAndGaussNewtonHessianMatchFiniteDifferences) {
  const BoxDistanceField box(test::roomCenter(), {5, 4, 1.5f});
  const SphereDistanceField sphere({0.5f, -0.3f, 1.0f}, 2.0f);
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(-3.f, 3.f);
  std::vector<Eigen::Vector3d> pts;
  for (int i = 0; i < 200; ++i) pts.emplace_back(u(rng), u(rng), 1.0 + 0.5 * u(rng));
  const Pose3 T = poseFromXYZRPY(0.2, 0.1, -0.05, 0.02, 0.03, -0.1);
  for (const DistanceField* f : {static_cast<const DistanceField*>(&box), static_cast<const DistanceField*>(&sphere)}) {
    auto residuals = [&](const Pose3& X) {
      Eigen::VectorXd r(static_cast<Eigen::Index>(pts.size()));
      for (std::size_t i = 0; i < pts.size(); ++i) {
        float d;
        Eigen::Vector3f g;
        f->sample((X * pts[i]).cast<float>(), d, g);
        r(static_cast<Eigen::Index>(i)) = d;
      }
      return r;
    };
    kern::LinearSystem<double> sys;
    for (const auto& p : pts) {
      float d;
      Eigen::Vector3f g;
      ASSERT_TRUE(f->sample((T * p).cast<float>(), d, g));
      kern::linearizeDistance<double>(T.linear(), p, double(d), g.cast<double>(), kern::kRobustNone, 1.0, sys);
    }
    // the field is float: a larger step keeps rounding (1e-7 m) small against the differences
    const double h = 1e-3;
    Eigen::MatrixXd J(static_cast<Eigen::Index>(pts.size()), 6);
    for (int i = 0; i < 6; ++i) {
      Vec6 d = Vec6::Zero();
      d(i) = h;
      J.col(i) = (residuals(retractTest(T, d)) - residuals(retractTest(T, -d))) / (2 * h);
    }
    const Eigen::VectorXd r0 = residuals(T);
    const Vec6 g_fd = J.transpose() * r0;
    const Mat6 H_fd = J.transpose() * J;
    // tolerance: float field values and points crossing the box's medial planes (gradient kinks)
    EXPECT_LT((g_fd - sys.b).norm(), 2e-2 * std::max(1.0, sys.b.norm()));
    EXPECT_LT((H_fd - sys.H).norm(), 2e-2 * std::max(1.0, sys.H.norm()));
  }
}

TEST(RegistrationRobust, WeightIsDerivativeOfCostOverResidual) {
  for (int kind : {kern::kRobustNone, kern::kRobustHuber, kern::kRobustCauchy, kern::kRobustTukey}) {
    for (double r : {0.05, 0.3, 0.7, 1.5}) {
      const double c = 0.5, h = 1e-6;
      const double drho = (kern::robustCost<double>(kind, (r + h) * (r + h), c) -
                           kern::robustCost<double>(kind, (r - h) * (r - h), c)) / (2 * h);
      EXPECT_NEAR(kern::robustWeight<double>(kind, r * r, c) * r, drho, 1e-6) << "kernel " << kind << " r " << r;
    }
  }
}

// ---- convergence in a synthetic room -----------------------------------------------------------

class SyntheticRoomMethods : public ::testing::TestWithParam<RegistrationMethod> {};

TEST_P(SyntheticRoomMethods, RecoversKnownOffset) {
  const PointCloud target = test::syntheticRoom(1, 0.1);
  const Pose3 T_true = poseFromXYZRPY(0.3, -0.2, 0.05, 0.01, -0.015, 0.08);
  // the source is the room seen from T_true: p_source = T_true^-1 p_target (fresh samples + noise)
  const PointCloud src = transformCloud(test::syntheticRoom(2, 0.15, 0.005), T_true.inverse());
  RegistrationSettings s;
  s.method = GetParam();
  Registration reg(s);
  if (s.method == RegistrationMethod::Direct)
    reg.setTarget(std::make_shared<BoxDistanceField>(test::roomCenter(), Eigen::Vector3f(5, 4, 1.5f)));
  else
    reg.setTarget(target);
  PointCloud source = src;
  if (s.method == RegistrationMethod::Direct) {  // direct against the box field: room walls only
    std::vector<std::size_t> keep;
    const BoxDistanceField box(test::roomCenter(), {5, 4, 1.5f});
    for (std::size_t i = 0; i < src.size(); ++i) {
      float d;
      Eigen::Vector3f g;
      box.sample((T_true * src.point(i).cast<double>()).cast<float>(), d, g);
      if (std::abs(d) < 0.05f) keep.push_back(i);
    }
    source = src.select(keep);
  }
  const RegistrationResult r = reg.align(source);
  const auto [et, er] = poseError(r.T_target_source, T_true);
  EXPECT_TRUE(r.converged) << toString(s.method);
  EXPECT_LT(et, 0.02) << toString(s.method);
  EXPECT_LT(er, 0.2) << toString(s.method);
  EXPECT_FALSE(r.degeneracy.degenerate) << toString(s.method);
  EXPECT_GT(r.inlier_ratio, 0.8) << toString(s.method);
  EXPECT_EQ(r.method, s.method);
  EXPECT_EQ(r.backend, Backend::Cpu);
  EXPECT_GT(r.milliseconds.at("total"), 0.0);
}

INSTANTIATE_TEST_SUITE_P(All, SyntheticRoomMethods,
                         ::testing::Values(RegistrationMethod::Icp, RegistrationMethod::IcpPlane,
                                           RegistrationMethod::Gicp, RegistrationMethod::Ndt,
                                           RegistrationMethod::Direct),
                         [](const auto& info) {
                           std::string n = toString(info.param);
                           for (auto& c : n)
                             if (c == '-') c = '_';
                           return n;
                         });

TEST(RegistrationSynthetic, RobustKernelsConvergeWithOutliers) {
  const PointCloud target = test::syntheticRoom(1, 0.1);
  const Pose3 T_true = poseFromXYZRPY(0.2, 0.1, 0.0, 0.0, 0.0, 0.05);
  PointCloud src = transformCloud(test::syntheticRoom(2, 0.15, 0.005), T_true.inverse());
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-4.f, 4.f);
  for (int i = 0; i < 1500; ++i) src.push_back({u(rng), u(rng), 1.5f + 0.3f * u(rng)});  // clutter
  for (RobustKernel k : {RobustKernel::Huber, RobustKernel::Cauchy, RobustKernel::Tukey}) {
    RegistrationSettings s;
    s.method = RegistrationMethod::IcpPlane;
    s.robust_kernel = k;
    s.robust_scale = 0.1;
    const auto r = registerPointClouds(src, target, s);
    const auto [et, er] = poseError(r.T_target_source, T_true);
    EXPECT_LT(et, 0.02) << toString(k);
    EXPECT_LT(er, 0.2) << toString(k);
  }
}

TEST(RegistrationSynthetic, PlanarDofMaskKeepsLockedComponents) {
  const PointCloud target = test::syntheticRoom(1, 0.1);
  const Pose3 T_true = poseFromXYZRPY(0.3, -0.2, 0.0, 0.0, 0.0, 0.08);
  const PointCloud src = transformCloud(test::syntheticRoom(2, 0.15, 0.005), T_true.inverse());
  for (RegistrationMethod m : {RegistrationMethod::Gicp, RegistrationMethod::Ndt}) {
    RegistrationSettings s;
    s.method = m;
    s.dof = DofMask::planar();
    const Pose3 init = poseFromXYZRPY(0.0, 0.0, 0.1, 0.0, 0.0, 0.0);  // z offset must survive
    const auto r = registerPointClouds(src, target, s, init);
    const auto xyzrpy = poseToXYZRPY(r.T_target_source);
    EXPECT_NEAR(xyzrpy(2), 0.1, 1e-9) << toString(m);
    EXPECT_NEAR(xyzrpy(3), 0.0, 1e-9) << toString(m);
    EXPECT_NEAR(xyzrpy(4), 0.0, 1e-9) << toString(m);
    EXPECT_NEAR(xyzrpy(0), 0.3, 0.03) << toString(m);
    EXPECT_NEAR(xyzrpy(1), -0.2, 0.03) << toString(m);
    EXPECT_NEAR(xyzrpy(5), 0.08, 0.005) << toString(m);
    EXPECT_EQ(r.degeneracy.num_free, 3);
    for (int i : {2, 3, 4}) {
      EXPECT_EQ(r.covariance.row(i).norm(), 0.0);
      EXPECT_EQ(r.covariance.col(i).norm(), 0.0);
    }
  }
}

TEST(RegistrationSynthetic, TargetIsReusedAcrossSources) {
  const PointCloud target = test::syntheticRoom(1, 0.1);
  RegistrationSettings s;
  s.method = RegistrationMethod::Ndt;
  Registration reg(s);
  reg.setTarget(target);
  for (int k = 0; k < 3; ++k) {
    const Pose3 T_true = poseFromXYZRPY(0.1 * k, -0.05 * k, 0.0, 0.0, 0.0, 0.03 * k);
    const PointCloud src = transformCloud(test::syntheticRoom(10 + k, 0.3, 0.005), T_true.inverse());
    const auto r1 = reg.align(src);
    const auto r2 = registerPointClouds(src, target, s);
    EXPECT_TRUE(r1.T_target_source.isApprox(r2.T_target_source, 1e-9));
    EXPECT_LT(poseError(r1.T_target_source, T_true).first, 0.02);
  }
}

// Covariance: sigma^2 (J^T J)^-1 of point-to-plane ICP against the spread of the estimates over
// repeated noisy scans (clean planar target, noise 1 cm). 40 repeats estimate a variance to about
// +-22 % (1 sigma), hence a factor-2 band on the trace.
TEST(RegistrationSynthetic, CovarianceMatchesSpreadOfNoisyRepeats) {
  const PointCloud target = test::syntheticRoom(1, 0.05);
  const Pose3 T_true = poseFromXYZRPY(0.1, -0.1, 0.02, 0.0, 0.0, 0.03);
  RegistrationSettings s;
  s.method = RegistrationMethod::IcpPlane;
  s.max_correspondence_distance_m = 0.3;
  Registration reg(s);
  reg.setTarget(target);
  std::vector<Vec6> errs;
  Mat6 pred = Mat6::Zero();
  const int kRepeats = 40;
  for (int k = 0; k < kRepeats; ++k) {
    const PointCloud clean = test::syntheticRoom(100 + k, 0.3, 0.0);
    PointCloud noisy = clean;
    std::mt19937 rng(1000 + k);
    std::normal_distribution<float> nz(0.f, 0.01f);
    for (auto& p : noisy.points) p.head<3>() += Eigen::Vector3f(nz(rng), nz(rng), nz(rng));
    const auto r = reg.align(transformCloud(noisy, T_true.inverse()));
    const Pose3 D = T_true.inverse() * r.T_target_source;  // = exp of the error in our parameterisation
    Vec6 e;
    e.head<3>() = D.translation();
    e.tail<3>() = logSO3(D.rotation());
    errs.push_back(e);
    pred += r.covariance / kRepeats;
  }
  Vec6 mean = Vec6::Zero();
  for (const auto& e : errs) mean += e / kRepeats;
  Mat6 emp = Mat6::Zero();
  for (const auto& e : errs) emp += (e - mean) * (e - mean).transpose() / (kRepeats - 1);
  const double ratio_t = emp.topLeftCorner<3, 3>().trace() / pred.topLeftCorner<3, 3>().trace();
  const double ratio_r = emp.bottomRightCorner<3, 3>().trace() / pred.bottomRightCorner<3, 3>().trace();
  std::printf("[covariance] empirical/predicted trace: translation %.2f rotation %.2f\n", ratio_t, ratio_r);
  EXPECT_GT(ratio_t, 0.5);
  EXPECT_LT(ratio_t, 2.0);
  EXPECT_GT(ratio_r, 0.5);
  EXPECT_LT(ratio_r, 2.0);
}

// ---- degeneracy ----------------------------------------------------------------------------

TEST(RegistrationDegeneracy, CollinearCloudIsReported) {
  PointCloud line;
  for (int i = 0; i < 200; ++i) line.push_back({0.05f * i, 0.f, 0.f});
  for (RegistrationMethod m : {RegistrationMethod::Icp, RegistrationMethod::Gicp, RegistrationMethod::IcpPlane}) {
    RegistrationSettings s;
    s.method = m;
    const auto r = registerPointClouds(transformCloud(line, poseFromXYZRPY(0.02, 0.01, 0, 0, 0, 0)), line, s);
    EXPECT_TRUE(r.degeneracy.degenerate) << toString(m);
    ASSERT_FALSE(r.degeneracy.weak_directions.empty()) << toString(m);
    // the rotation about the line (rx) lies in the weak subspace
    double rx = 0.0;
    for (const auto& v : r.degeneracy.weak_directions) rx += v(3) * v(3);
    EXPECT_GT(rx, 0.9) << toString(m);
  }
}

TEST(RegistrationDegeneracy, PlanarSceneIsReported) {
  PointCloud plane;
  std::mt19937 rng(2);
  std::uniform_real_distribution<float> u(-5.f, 5.f);
  for (int i = 0; i < 3000; ++i) plane.push_back({u(rng), u(rng), 0.f});
  for (RegistrationMethod m : {RegistrationMethod::IcpPlane, RegistrationMethod::Gicp, RegistrationMethod::Ndt}) {
    RegistrationSettings s;
    s.method = m;
    const auto r = registerPointClouds(transformCloud(plane, poseFromXYZRPY(0, 0, 0.05, 0, 0, 0)), plane, s);
    EXPECT_TRUE(r.degeneracy.degenerate) << toString(m);
    // x, y translation and yaw are unobservable: three weak directions
    EXPECT_EQ(r.degeneracy.weak_directions.size(), 3u) << toString(m) << " eigenvalues "
                                                       << r.degeneracy.eigenvalues.transpose();
    EXPECT_NEAR(r.T_target_source.translation().z(), -0.05, 0.01) << toString(m);  // z is observable
  }
}

TEST(RegistrationDegeneracy, SphereFieldLeavesRotationsFree) {
  auto sphere = std::make_shared<SphereDistanceField>(Eigen::Vector3f(0, 0, 0), 3.0f);
  PointCloud pts;
  std::mt19937 rng(4);
  std::normal_distribution<float> nz(0.f, 1.f);
  for (int i = 0; i < 500; ++i) {
    Eigen::Vector3f v(nz(rng), nz(rng), nz(rng));
    pts.push_back(3.0f * v.normalized());
  }
  RegistrationSettings s;
  s.method = RegistrationMethod::Direct;
  Registration reg(s);
  reg.setTarget(sphere);
  const auto r = reg.align(pts, poseFromXYZRPY(0.1, -0.1, 0.05, 0, 0, 0));
  EXPECT_TRUE(r.converged);
  EXPECT_LT(r.T_target_source.translation().norm(), 1e-3);
  EXPECT_TRUE(r.degeneracy.degenerate);
  EXPECT_EQ(r.degeneracy.weak_directions.size(), 3u);
}

// ---- bad input -----------------------------------------------------------------------------

TEST(RegistrationBadInput, EmptyTinyNanAndMissingTarget) {
  const PointCloud room = test::syntheticRoom(1, 0.2);
  PointCloud empty, tiny, nan = room;
  tiny.push_back({0, 0, 0});
  tiny.push_back({1, 0, 0});
  nan.points[5].x() = std::numeric_limits<float>::quiet_NaN();
  for (RegistrationMethod m : {RegistrationMethod::Icp, RegistrationMethod::IcpPlane, RegistrationMethod::Gicp,
                               RegistrationMethod::Ndt}) {
    RegistrationSettings s;
    s.method = m;
    Registration reg(s);
    EXPECT_THROW(reg.align(room), InvalidInput) << "no target";
    EXPECT_THROW(reg.setTarget(empty), InvalidInput);
    EXPECT_THROW(reg.setTarget(tiny), InvalidInput);
    EXPECT_THROW(reg.setTarget(nan), InvalidInput);
    reg.setTarget(room);
    EXPECT_THROW(reg.align(empty), InvalidInput);
    EXPECT_THROW(reg.align(tiny), InvalidInput);
    EXPECT_THROW(reg.align(nan), InvalidInput);
    Pose3 bad = Pose3::Identity();
    bad.translation().x() = std::numeric_limits<double>::infinity();
    EXPECT_THROW(reg.align(room, bad), InvalidInput);
    EXPECT_NO_THROW(reg.align(room));
  }
  RegistrationSettings s;
  s.method = RegistrationMethod::Direct;
  Registration reg(s);
  EXPECT_THROW(reg.align(room), InvalidInput) << "direct without a field";
  EXPECT_THROW(reg.setTarget(std::shared_ptr<const DistanceField>()), InvalidInput);
}

TEST(RegistrationBadInput, NdtTargetWithoutEnoughVoxels) {
  PointCloud blob;  // 40 points in one 1 m voxel
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> u(0.1f, 0.9f);
  for (int i = 0; i < 40; ++i) blob.push_back({u(rng), u(rng), u(rng)});
  RegistrationSettings s;
  s.method = RegistrationMethod::Ndt;
  Registration reg(s);
  EXPECT_THROW(reg.setTarget(blob), InvalidInput);
}

TEST(RegistrationBadInput, NonConvergenceIsData) {
  const PointCloud room = test::syntheticRoom(1, 0.1);
  RegistrationSettings s;
  s.method = RegistrationMethod::Icp;
  s.max_iterations = 1;
  const auto r = registerPointClouds(transformCloud(room, poseFromXYZRPY(0.5, 0.3, 0, 0, 0, 0.2)), room, s);
  EXPECT_FALSE(r.converged);
  EXPECT_EQ(r.iterations, 1);
  // a source far from the target: no correspondences, no exception
  s.max_iterations = 10;
  const auto far = registerPointClouds(transformCloud(room, poseFromXYZRPY(100, 0, 0, 0, 0, 0)), room, s);
  EXPECT_FALSE(far.converged);
  EXPECT_EQ(far.num_inliers, 0u);
}

TEST(RegistrationNames, ParseAndPrint) {
  for (auto m : {RegistrationMethod::Icp, RegistrationMethod::IcpPlane, RegistrationMethod::Gicp,
                 RegistrationMethod::Ndt, RegistrationMethod::Direct})
    EXPECT_EQ(parseRegistrationMethod(toString(m)), m);
  EXPECT_THROW(parseRegistrationMethod("sift"), InvalidInput);
  for (auto k : {RobustKernel::None, RobustKernel::Huber, RobustKernel::Cauchy, RobustKernel::Tukey})
    EXPECT_EQ(parseRobustKernel(toString(k)), k);
  EXPECT_THROW(parseRobustKernel("l7"), InvalidInput);
}

TEST(RegistrationSettingsYaml, KeysAreFieldNamesAndUnknownKeysFail) {
  const auto dir = test::scratchDir("reg_yaml");
  {
    std::ofstream f(dir / "ok.yaml");
    f << "method: ndt\nndt_resolution_m: 2.0\nndt_resolutions_m: [4, 2]\ndof: planar\nrobust_kernel: huber\n"
         "ndt_neighbors: direct27\nmax_iterations: 12\nndt_direct1_warm_start: false\n";
  }
  const auto s = loadRegistrationSettings((dir / "ok.yaml").string());
  EXPECT_EQ(s.method, RegistrationMethod::Ndt);
  EXPECT_DOUBLE_EQ(s.ndt_resolution_m, 2.0);
  EXPECT_EQ(s.ndt_resolutions_m.size(), 2u);
  EXPECT_EQ(s.dof.count(), 3);
  EXPECT_EQ(s.robust_kernel, RobustKernel::Huber);
  EXPECT_EQ(s.ndt_neighbors, NdtNeighbors::Direct27);
  EXPECT_EQ(s.max_iterations, 12);
  EXPECT_FALSE(s.ndt_direct1_warm_start);
  {
    std::ofstream f(dir / "bad.yaml");
    f << "method: ndt\nresolution: 2.0\n";
  }
  EXPECT_THROW(loadRegistrationSettings((dir / "bad.yaml").string()), ConfigError);
  EXPECT_THROW(loadRegistrationSettings((dir / "missing.yaml").string()), IoError);
  // NaN / negative values were accepted and registration then reported "NOT converged"
  for (const char* v : {"max_correspondence_distance_m: .nan", "max_correspondence_distance_m: -1", "robust_scale: 0",
                        "ndt_outlier_ratio: 1.5", "direct_max_distance_m: .nan", "ndt_resolutions_m: [2, -1]",
                        "num_neighbors: 0", "translation_eps_m: .nan"}) {
    std::ofstream(dir / "nan.yaml") << v << "\n";
    EXPECT_THROW(loadRegistrationSettings((dir / "nan.yaml").string()), ConfigError) << v;
  }
  std::filesystem::remove_all(dir);
}
