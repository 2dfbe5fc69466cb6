#include "vdbloc/registration/registration.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <mutex>
#include <cstdio>
#include <cstdlib>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/task_arena.h>

#include "registration/reg_gpu.hpp"
#include "registration/reg_internal.hpp"
#include "vdbloc/core/errors.hpp"

namespace vdbloc {

// ---------------------------------------------------------------------------------------------
// names

namespace {
std::string lower(std::string_view s) {
  std::string o(s);
  for (auto& c : o) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return o;
}
using Clock = std::chrono::steady_clock;
double msSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}
}  // namespace

RegistrationMethod parseRegistrationMethod(std::string_view name) {
  const std::string n = lower(name);
  if (n == "icp" || n == "icp-point" || n == "point-to-point") return RegistrationMethod::Icp;
  if (n == "icp-plane" || n == "point-to-plane" || n == "icp_plane") return RegistrationMethod::IcpPlane;
  if (n == "gicp") return RegistrationMethod::Gicp;
  if (n == "ndt") return RegistrationMethod::Ndt;
  if (n == "direct") return RegistrationMethod::Direct;
  throw InvalidInput("unknown registration method '" + std::string(name) +
                     "' (expected icp|icp-plane|gicp|ndt|direct)");
}

const char* toString(RegistrationMethod m) noexcept {
  switch (m) {
    case RegistrationMethod::Icp: return "icp";
    case RegistrationMethod::IcpPlane: return "icp-plane";
    case RegistrationMethod::Gicp: return "gicp";
    case RegistrationMethod::Ndt: return "ndt";
    case RegistrationMethod::Direct: return "direct";
  }
  return "?";
}

RobustKernel parseRobustKernel(std::string_view name) {
  const std::string n = lower(name);
  if (n == "none") return RobustKernel::None;
  if (n == "huber") return RobustKernel::Huber;
  if (n == "cauchy") return RobustKernel::Cauchy;
  if (n == "tukey") return RobustKernel::Tukey;
  throw InvalidInput("unknown robust kernel '" + std::string(name) + "' (expected none|huber|cauchy|tukey)");
}

const char* toString(RobustKernel k) noexcept {
  switch (k) {
    case RobustKernel::None: return "none";
    case RobustKernel::Huber: return "huber";
    case RobustKernel::Cauchy: return "cauchy";
    case RobustKernel::Tukey: return "tukey";
  }
  return "?";
}

// ---------------------------------------------------------------------------------------------
// implementation

namespace reg {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using Sys = kern::LinearSystem<double>;

/// T (+) delta = (R Exp(phi), t + R rho): the parameterisation of kernels/registration_math.hpp.
Pose3 retract(const Pose3& T, const Vec6& d) {
  Pose3 out = T;
  const Vec3 phi = d.tail<3>();
  const double th = phi.norm();
  Mat3 dR = Mat3::Identity();
  if (th > 1e-15) dR = Eigen::AngleAxisd(th, phi / th).toRotationMatrix();
  out.translation() = T.translation() + T.linear() * d.head<3>();
  out.linear() = T.linear() * dR;
  // keep the rotation orthonormal over many updates
  const Eigen::Quaterniond q(out.linear());
  out.linear() = q.normalized().toRotationMatrix();
  return out;
}

void checkCloud(const PointCloud& c, const char* what, std::size_t min_points) {
  if (c.empty()) throw InvalidInput(std::string("registration: ") + what + " cloud is empty");
  const std::size_t bad = c.firstNonFinite();
  if (bad != c.size())
    throw InvalidInput(std::string("registration: ") + what + " point " + std::to_string(bad) + " is not finite");
  if (c.size() < min_points)
    throw InvalidInput(std::string("registration: ") + what + " cloud has " + std::to_string(c.size()) +
                       " points, need at least " + std::to_string(min_points));
}

template <typename F>
Sys reduce(std::size_t n, const F& per_point) {
  return reduceSystems(n, per_point);
}

}  // namespace reg

struct Registration::Impl {
  RegistrationSettings s;
  // target
  bool has_cloud = false;
  std::vector<Eigen::Vector4f> tgt;
  reg::KdTree tree;
  std::vector<Eigen::Matrix3d> tgt_cov;
  std::vector<Eigen::Vector3d> tgt_normal;
  std::vector<reg::NdtLevel> ndt;
  std::shared_ptr<const DistanceField> field;
  double target_ms = 0.0;
  // what the target structures were built for
  RegistrationMethod built_for = RegistrationMethod::Gicp;
  bool built = false;
  std::vector<double> built_res;
  mutable std::shared_ptr<reg::GpuTarget> gpu;  // lazily uploaded target (GPU backends)
  mutable bool gpu_stale = false;                // gpu holds an earlier target: retarget before use
  mutable std::mutex gpu_mutex;

  std::vector<double> resolutions() const {
    if (!s.ndt_resolutions_m.empty()) return s.ndt_resolutions_m;
    return {s.ndt_resolution_m};
  }
  void buildTarget();
  RegistrationResult alignImpl(const PointCloud& source, const Pose3& T_init) const;
};

void Registration::Impl::buildTarget() {
  const auto t0 = Clock::now();
  gpu_stale = true;  // the device object is re-targeted (or made anew) at the next alignment
  tgt_cov.clear();
  tgt_normal.clear();
  ndt.clear();
  const auto m = s.method;
  if (m == RegistrationMethod::Icp || m == RegistrationMethod::IcpPlane || m == RegistrationMethod::Gicp) {
    tree.build(tgt.data(), tgt.size());
    // normals for every ICP-like method: point-to-plane uses them, all use them for the degeneracy report
    reg::estimateCovariances(tgt, tree, s.num_neighbors, s.gicp_plane_epsilon,
                             m == RegistrationMethod::Gicp ? &tgt_cov : nullptr, &tgt_normal);
  } else if (m == RegistrationMethod::Ndt) {
    for (double res : resolutions()) {
      if (!(res > 0.0)) throw InvalidInput("registration: NDT resolution must be > 0");
      ndt.push_back(reg::buildNdtLevel(tgt, res, std::max(3, s.ndt_min_points_per_voxel),
                                       s.ndt_covariance_min_eigen_ratio, s.ndt_outlier_ratio,
                                       static_cast<int>(s.ndt_neighbors)));
      if (ndt.back().coords.size() < 3)
        throw InvalidInput("registration: NDT target has " + std::to_string(ndt.back().coords.size()) +
                           " voxels with >= " + std::to_string(s.ndt_min_points_per_voxel) +
                           " points at resolution " + std::to_string(res) + " m (need at least 3)");
    }
  }
  built = true;
  built_for = m;
  built_res = resolutions();
  target_ms = msSince(t0);
}

Registration::Registration(const RegistrationSettings& settings) : impl_(std::make_unique<Impl>()) {
  impl_->s = settings;
}
Registration::~Registration() = default;
Registration::Registration(Registration&&) noexcept = default;
Registration& Registration::operator=(Registration&&) noexcept = default;

const RegistrationSettings& Registration::settings() const noexcept { return impl_->s; }

void Registration::setSettings(const RegistrationSettings& settings) {
  const RegistrationSettings old = impl_->s;
  impl_->s = settings;
  const bool target_changed = old.method != settings.method || old.num_neighbors != settings.num_neighbors ||
                              old.gicp_plane_epsilon != settings.gicp_plane_epsilon ||
                              impl_->resolutions() != impl_->built_res ||
                              old.ndt_min_points_per_voxel != settings.ndt_min_points_per_voxel ||
                              old.ndt_covariance_min_eigen_ratio != settings.ndt_covariance_min_eigen_ratio ||
                              old.ndt_outlier_ratio != settings.ndt_outlier_ratio ||
                              old.ndt_neighbors != settings.ndt_neighbors;
  if (target_changed && impl_->has_cloud) impl_->buildTarget();
  if (old.backend != settings.backend) impl_->gpu.reset();
}

void Registration::setTarget(const PointCloud& target) {
  const auto m = impl_->s.method;
  std::size_t need = 5;
  if (m == RegistrationMethod::Gicp || m == RegistrationMethod::IcpPlane)
    need = static_cast<std::size_t>(std::max(5, impl_->s.num_neighbors + 1));
  reg::checkCloud(target, "target", need);
  impl_->tgt = target.points;
  impl_->has_cloud = true;
  impl_->buildTarget();
}

void Registration::setTarget(std::shared_ptr<const DistanceField> field) {
  if (!field) throw InvalidInput("registration: null distance field");
  impl_->field = std::move(field);
}

bool Registration::hasTarget() const noexcept {
  return impl_->s.method == RegistrationMethod::Direct ? static_cast<bool>(impl_->field) : impl_->has_cloud;
}

double Registration::targetBuildMilliseconds() const noexcept { return impl_->target_ms; }

RegistrationResult Registration::align(const PointCloud& source, const Pose3& T_init) const {
  return impl_->alignImpl(source, T_init);
}

RegistrationResult registerPointClouds(const PointCloud& source, const PointCloud& target,
                                       const RegistrationSettings& settings, const Pose3& T_init) {
  Registration r(settings);
  r.setTarget(target);
  RegistrationResult res = r.align(source, T_init);
  res.milliseconds["target"] = r.targetBuildMilliseconds();
  res.milliseconds["total"] += r.targetBuildMilliseconds();
  return res;
}

// ---------------------------------------------------------------------------------------------
// the optimiser

namespace {
using namespace reg;

struct Problem {
  const RegistrationSettings* s = nullptr;
  /// Evaluates cost, gradient and Hessian at T (fresh correspondences for ICP-like methods).
  std::function<Sys(const Pose3&, bool)> eval;
};

/// Solves for the step restricted to the free DOFs: (H + damping) delta = -b, with damping
/// lambda_rel * diag(H) (marquardt) or lambda_rel * max(diag H) * I.
bool solveStep(const Mat6& H, const Vec6& b, const DofMask& dof, double lambda_rel, Vec6& delta,
               bool marquardt = false) {
  int idx[6], n = 0;
  for (int i = 0; i < 6; ++i)
    if (dof.free[static_cast<std::size_t>(i)]) idx[n++] = i;
  Eigen::MatrixXd Hr(n, n);
  Eigen::VectorXd br(n);
  double dmax = 0.0;
  for (int i = 0; i < n; ++i) dmax = std::max(dmax, std::abs(H(idx[i], idx[i])));
  for (int i = 0; i < n; ++i) {
    br(i) = b(idx[i]);
    for (int j = 0; j < n; ++j) Hr(i, j) = H(idx[i], idx[j]);
  }
  // Newton on the NDT score may see an indefinite Hessian: use |eigenvalues| (saddle-free
  // Newton), floored relative to the largest, plus the LM damping
  if (marquardt) Hr.diagonal() *= 1.0 + lambda_rel;
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(Hr);
  if (es.info() != Eigen::Success) return false;
  Eigen::VectorXd ev = es.eigenvalues().cwiseAbs();
  const double emax = std::max(ev.maxCoeff(), 1e-300);
  const double damp = marquardt ? 0.0 : lambda_rel * std::max(dmax, 1e-12);
  for (int i = 0; i < n; ++i) ev(i) = std::max(ev(i), 1e-9 * emax) + damp;
  const Eigen::VectorXd d = es.eigenvectors() * (ev.cwiseInverse().asDiagonal() * (es.eigenvectors().transpose() * -br));
  if (!d.allFinite()) return false;
  delta.setZero();
  for (int i = 0; i < n; ++i) delta(idx[i]) = d(i);
  return true;
}

bool smallStep(const Vec6& d, const RegistrationSettings& s) {
  return d.head<3>().norm() < s.translation_eps_m && d.tail<3>().norm() < s.rotation_eps_rad;
}

/// Gauss-Newton with fresh correspondences every iteration (ICP, point-to-plane, GICP).
Pose3 gaussNewton(const Problem& P, Pose3 T, int& iterations, bool& converged, Sys& last) {
  const auto& s = *P.s;
  for (int it = 0; it < s.max_iterations; ++it) {
    const Sys sys = P.eval(T, true);
    last = sys;
    iterations = it + 1;
    if (sys.inliers < 6) break;
    Vec6 d;
    // Marquardt scaling (H + lambda diag(H)): an isotropic lambda * max(diag H) would damp the
    // translation (diag ~ n) relative to the rotation (diag ~ n r^2, r ~ 10-20 m on LiDAR scans)
    // by a few percent per step and cost ICP-like methods two extra iterations to converge
    if (!solveStep(sys.H, sys.b, s.dof, s.lm_initial_lambda, d, /*marquardt=*/true)) break;
    T = retract(T, d);
    if (std::getenv("VDBLOC_REG_DEBUG"))
      std::fprintf(stderr, "gn %d e %.6f inl %ld |dt| %.6f |dr| %.6f\n", it, sys.e, sys.inliers, d.head<3>().norm(), d.tail<3>().norm());
    if (smallStep(d, s)) {
      converged = true;
      break;
    }
  }
  return T;
}

/// Convergence test of the NDT DIRECT1 warm stage, relative to the final one.
constexpr double kWarmStartTranslationEpsScale = 10.0;
constexpr double kWarmStartRotationEpsScale = 3.0;

/// Largest rotation of one NDT step (like PCL's step-length bound, a trust region).
constexpr double kMaxRotationStepRad = 0.1;

/// Levenberg-Marquardt on a fixed cost (NDT, direct): a step is taken only when the cost drops.
Pose3 levenbergMarquardt(const Problem& P, Pose3 T, int& iterations, bool& converged, double max_step_m, Sys& sys) {
  const auto& s = *P.s;
  sys = P.eval(T, true);
  double lambda = s.lm_initial_lambda;
  for (int it = 0; it < s.max_iterations; ++it) {
    iterations += 1;
    if (sys.inliers < 6) return T;
    // converged when the Newton step itself (minimal damping) is below the eps: robust to the
    // damping shrinking steps and to float noise in GPU-evaluated costs
    Vec6 d0;
    if (solveStep(sys.H, sys.b, s.dof, s.lm_initial_lambda, d0) && smallStep(d0, s)) {
      T = retract(T, d0);
      converged = true;
      return T;
    }
    bool accepted = false;
    Vec6 d = Vec6::Zero();
    double used_lambda = lambda;
    for (int inner = 0; inner < std::max(1, s.lm_max_inner_iterations); ++inner) {
      used_lambda = lambda;
      if (!solveStep(sys.H, sys.b, s.dof, lambda, d)) {
        lambda *= 10.0;
        continue;
      }
      const double tn = d.head<3>().norm(), rn = d.tail<3>().norm();
      if (max_step_m > 0.0 && tn > max_step_m) d *= max_step_m / tn;
      if (max_step_m > 0.0 && rn > kMaxRotationStepRad) d *= kMaxRotationStepRad / rn;
      const Pose3 T2 = retract(T, d);
      const Sys sys2 = P.eval(T2, true);
      if (std::getenv("VDBLOC_REG_DEBUG"))
        std::fprintf(stderr, "it %d inner %d e %.6f -> %.6f |b| %.3e lambda %.1e |dt| %.4f |dr| %.5f inl %ld\n", it, inner,
                     sys.e, sys2.e, sys.b.norm(), lambda, d.head<3>().norm(), d.tail<3>().norm(), sys2.inliers);
      // strict decrease only: an (almost) zero step under heavy damping leaves the cost equal and
      // would otherwise be "accepted" forever without progress
      if (sys2.inliers >= 6 && sys2.e < sys.e) {
        T = T2;
        sys = sys2;
        lambda = std::max(lambda * 0.1, s.lm_initial_lambda);
        accepted = true;
        break;
      }
      lambda *= 10.0;
    }
    // no decrease even with heavy damping: a (local) minimum
    if (!accepted) {
      converged = true;
      return T;
    }
    // the accepted (damped) step is below the eps: no further progress at this damping
    if (smallStep(d, s)) {
      converged = true;
      return T;
    }
    (void)used_lambda;
  }
  return T;
}

void fillReport(RegistrationResult& res, const Sys& sys, const Mat6& H_gn, double r2_gn, long m_gn,
                const Mat6& H_geo, const RegistrationSettings& s, double rot_scale) {
  res.H = sys.H;
  res.b = sys.b;
  res.fitness = sys.e;
  res.num_inliers = static_cast<std::size_t>(std::max<long>(0, sys.inliers));
  res.inlier_ratio = res.num_source_points ? double(res.num_inliers) / double(res.num_source_points) : 0.0;
  res.rmse = sys.inliers > 0 ? std::sqrt(sys.r2_euclid / double(sys.inliers)) : 0.0;
  // covariance and degeneracy over the free DOFs
  int idx[6], n = 0;
  for (int i = 0; i < 6; ++i)
    if (s.dof.free[static_cast<std::size_t>(i)]) idx[n++] = i;
  Eigen::MatrixXd Hr(n, n), Hs(n, n);
  Eigen::VectorXd scale(n);
  for (int i = 0; i < n; ++i) scale(i) = idx[i] < 3 ? 1.0 : 1.0 / rot_scale;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      Hr(i, j) = H_gn(idx[i], idx[j]);
      Hs(i, j) = H_geo(idx[i], idx[j]) * scale(i) * scale(j);
    }
  // degeneracy: eigen-decomposition of the scaled geometric information
  DegeneracyReport& D = res.degeneracy;
  D.rotation_scale_m = rot_scale;
  D.num_free = n;
  D.eigenvalues.setZero();
  D.eigenvectors.setZero();
  D.weak_directions.clear();
  D.degenerate = true;
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(Hs);
  if (es.info() == Eigen::Success && n > 0) {
    const double lmax = std::max(es.eigenvalues()(n - 1), 0.0);
    D.condition_ratio = lmax > 0 ? std::max(es.eigenvalues()(0), 0.0) / lmax : 0.0;
    for (int i = 0; i < n; ++i) {
      D.eigenvalues(i) = es.eigenvalues()(i);
      Vec6 v = Vec6::Zero();
      for (int j = 0; j < n; ++j) v(idx[j]) = es.eigenvectors()(j, i);
      D.eigenvectors.col(i) = v;
      if (!(es.eigenvalues()(i) > s.degeneracy_ratio * lmax)) D.weak_directions.push_back(v);
    }
    D.degenerate = !D.weak_directions.empty();
  }
  // covariance = sigma^2 H^-1 over the free DOFs (pseudo-inverse of the numerically flat part)
  const double dof_left = double(m_gn - n);
  const double sigma2 = dof_left > 0 ? r2_gn / dof_left : 0.0;
  res.covariance.setZero();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> ec(Hr);
  if (ec.info() == Eigen::Success && n > 0) {
    const double lmax = std::max(ec.eigenvalues()(n - 1), 0.0);
    Eigen::MatrixXd Ci = Eigen::MatrixXd::Zero(n, n);
    for (int i = 0; i < n; ++i) {
      const double l = ec.eigenvalues()(i);
      if (l > 1e-12 * std::max(lmax, 1e-300)) Ci += ec.eigenvectors().col(i) * ec.eigenvectors().col(i).transpose() / l;
    }
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < n; ++j) res.covariance(idx[i], idx[j]) = sigma2 * Ci(i, j);
  }
}

}  // namespace

RegistrationResult Registration::Impl::alignImpl(const PointCloud& source, const Pose3& T_init) const {
  const auto t_total = Clock::now();
  RegistrationResult res;
  res.method = s.method;
  res.T_target_source = T_init;
  if (!T_init.matrix().allFinite()) throw InvalidInput("registration: initial guess is not finite");
  reg::checkCloud(source, "source", s.method == RegistrationMethod::Gicp ? 5 : 3);
  const auto m = s.method;
  if (m == RegistrationMethod::Direct) {
    if (!field) throw InvalidInput("registration: method 'direct' needs a distance-field target (level set)");
  } else if (!has_cloud) {
    throw InvalidInput(std::string("registration: method '") + toString(m) + "' needs a point-cloud target");
  }
  if (!built || built_for != m) {
    // settings changed the method after the target was set: rebuild (mutable use of a const object)
    const_cast<Impl*>(this)->buildTarget();
  }
  res.num_source_points = source.size();
  const Backend backend = (m == RegistrationMethod::Ndt || m == RegistrationMethod::Icp ||
                           m == RegistrationMethod::Gicp || m == RegistrationMethod::IcpPlane)
                              ? resolveBackend(s.backend)
                              : Backend::Cpu;
  res.backend = backend;

  // An arena only to cap the threads: constructing one per call costs 10-250 us (its workers have
  // to join) on the 2-core VM, a few percent of a localization step; the default arena otherwise.
  auto run = [&](const auto& f) {
    if (s.num_threads > 0) {
      tbb::task_arena arena(s.num_threads);
      arena.execute(f);
    } else {
      f();
    }
  };
  run([&] {
    const std::size_t n = source.size();
    const auto& src = source.points;
    // rotation scale for the degeneracy report: RMS distance of the source from its origin
    double rr = 0.0;
    for (const auto& p : src) rr += p.head<3>().cast<double>().squaredNorm();
    const double rot_scale = std::max(std::sqrt(rr / double(n)), 1e-3);

    const int robust = static_cast<int>(s.robust_kernel);
    const double scale = s.robust_scale;
    std::shared_ptr<GpuTarget> g;
    std::vector<int> corr(n, -1);
    double corr_ms = 0.0, lin_ms = 0.0;
    if (backend != Backend::Cpu) {
      std::lock_guard<std::mutex> lk(gpu_mutex);
      const GpuTargetData data{&tgt, &ndt, s.max_correspondence_distance_m, tgt_normal.empty() ? nullptr : &tgt_normal,
                               tgt_cov.empty() ? nullptr : &tgt_cov};
      if (gpu && gpu_stale && !gpu->retarget(data)) gpu.reset();
      if (!gpu) gpu = makeGpuTarget(backend, data);
      gpu_stale = false;
      g = gpu;
    }
    std::unique_lock<std::mutex> gpu_lock(gpu_mutex, std::defer_lock);  // one alignment at a time per device target
    const bool fused = g && g->hasFusedLinearize() &&
                       (m == RegistrationMethod::Icp || m == RegistrationMethod::IcpPlane || m == RegistrationMethod::Gicp);

    // ---- source-side structures (GPU: the source upload; GICP covariances on the device when the
    // backend has them, else on the CPU)
    const auto t_src = Clock::now();
    if (g) {
      gpu_lock.lock();
      g->setSource(src);
    }
    std::vector<Eigen::Matrix3d> src_cov;
    if (m == RegistrationMethod::Gicp) {
      const int k = std::min<int>(s.num_neighbors, static_cast<int>(n));
      const bool on_device = fused && g->computeSourceCovariances(k, s.gicp_plane_epsilon);
      if (!on_device) {
        KdTree st;
        st.build(src.data(), n);
        estimateCovariances(src, st, k, s.gicp_plane_epsilon, &src_cov, nullptr);
        if (fused) g->setSourceCovariances(src_cov);
      }
    }
    res.milliseconds["source"] = msSince(t_src);

    auto fusedEval = [&](const Pose3& T, int mode) {
      const auto t0 = Clock::now();
      Sys sys = g->icpLinearize(mode, T, s.max_correspondence_distance_m, robust, scale);
      lin_ms += msSince(t0);
      return sys;
    };

    Problem P;
    P.s = &s;
    const NdtLevel* level = nullptr;
    int ndt_mode = static_cast<int>(s.ndt_neighbors);  // neighbourhood of the NDT stage being optimised
    auto correspondences = [&](const Pose3& T) {
      const auto t0 = Clock::now();
      g->correspondences(T, s.max_correspondence_distance_m, corr);
      corr_ms += msSince(t0);
    };
    // ICP-like evaluation (fresh correspondences at T, then the per-point factor): fused on the
    // GPU when the backend has it; else GPU (or CPU) correspondences and a CPU reduction. On the
    // CPU the nearest-neighbour search runs inside the reduction through a per-point candidate
    // cache that stays exact while the point moves less than its margin (reg::KdTree::nearestCached).
    std::vector<KdTree::Cache> nn_cache(g ? 0 : n);
    const float max_d = static_cast<float>(s.max_correspondence_distance_m);
    auto icpLike = [&](const Pose3& T, int mode, const auto& factor) {
      if (fused) return fusedEval(T, mode);
      if (g) correspondences(T);
      const auto t0 = Clock::now();
      const Mat3 R = T.linear();
      const Vec3 t = T.translation();
      const Eigen::Matrix3f Rf = R.cast<float>();
      const Eigen::Vector3f tf = t.cast<float>();
      Sys sys = reduce(n, [&](std::size_t i, Sys& acc) {
        if (!g) corr[i] = tree.nearestCached(Rf * src[i].head<3>() + tf, max_d, nn_cache[i]);
        if (corr[i] < 0) return;
        factor(R, t, src[i].head<3>().cast<double>(), i, static_cast<std::size_t>(corr[i]), acc);
      });
      lin_ms += msSince(t0);
      return sys;
    };

    switch (m) {
      case RegistrationMethod::Icp:
        P.eval = [&](const Pose3& T, bool) {
          return icpLike(T, 0, [&](const Mat3& R, const Vec3& t, const Vec3& p, std::size_t, std::size_t j, Sys& acc) {
            kern::linearizePointToPoint<double>(R, t, p, tgt[j].head<3>().cast<double>(), robust, scale, acc);
          });
        };
        break;
      case RegistrationMethod::IcpPlane:
        P.eval = [&](const Pose3& T, bool) {
          return icpLike(T, 1, [&](const Mat3& R, const Vec3& t, const Vec3& p, std::size_t, std::size_t j, Sys& acc) {
            kern::linearizePointToPlane<double>(R, t, p, tgt[j].head<3>().cast<double>(), tgt_normal[j], robust, scale,
                                                acc);
          });
        };
        break;
      case RegistrationMethod::Gicp:
        P.eval = [&](const Pose3& T, bool) {
          return icpLike(T, 2, [&](const Mat3& R, const Vec3& t, const Vec3& p, std::size_t i, std::size_t j, Sys& acc) {
            kern::linearizeGicp<double>(R, t, p, src_cov[i], tgt[j].head<3>().cast<double>(), tgt_cov[j], robust,
                                        scale, acc);
          });
        };
        break;
      case RegistrationMethod::Ndt:
        P.eval = [&](const Pose3& T, bool hess) {
          const auto t0 = Clock::now();
          Sys sys;
          if (!g) {
            sys = ndtLinearizeCpu(*level, src, T, ndt_mode, hess);
          } else {
            const int li = static_cast<int>(level - ndt.data());
            // the DIRECT1 warm stage (GPU backends with hasNdtDirect1), else the level's neighbourhood
            sys = ndt_mode != level->neighbor_mode && ndt_mode == static_cast<int>(NdtNeighbors::Direct1)
                      ? g->ndtLinearizeDirect1(li, T, hess)
                      : g->ndtLinearize(li, T, hess);
          }
          lin_ms += msSince(t0);
          return sys;
        };
        break;
      case RegistrationMethod::Direct:
        P.eval = [&](const Pose3& T, bool) {
          const auto t0 = Clock::now();
          const Mat3 R = T.linear();
          const Eigen::Matrix3f Rf = R.cast<float>();
          const Eigen::Vector3f tf = T.translation().cast<float>();
          const float dmax = static_cast<float>(s.direct_max_distance_m);
          const double outlier_cost = kern::robustCost<double>(robust, double(dmax) * dmax, scale);
          Sys sys = reduce(n, [&](std::size_t i, Sys& acc) {
            const Eigen::Vector3f q = Rf * src[i].head<3>() + tf;
            float d;
            Eigen::Vector3f gr;
            if (!field->sample(q, d, gr) || !(std::abs(d) <= dmax) || !gr.allFinite()) {
              acc.e += outlier_cost;  // keeps costs comparable while the inlier set changes
              return;
            }
            kern::linearizeDistance<double>(R, src[i].head<3>().cast<double>(), double(d), gr.cast<double>(), robust,
                                            scale, acc);
          });
          lin_ms += msSince(t0);
          return sys;
        };
        break;
    }

    // ---- optimise
    const auto t_opt = Clock::now();
    Pose3 T = T_init;
    bool converged = false;
    int iterations = 0;
    Sys fin;
    if (m == RegistrationMethod::Ndt) {
      for (std::size_t li = 0; li < ndt.size(); ++li) {
        level = &ndt[li];
        if ((!g || g->hasNdtDirect1()) && s.ndt_direct1_warm_start && s.ndt_neighbors != NdtNeighbors::Direct1) {
          ndt_mode = static_cast<int>(NdtNeighbors::Direct1);
          converged = false;
          // the warm stage only has to reach the refinement's basin: it stops on a step below
          // 10x / 3x the translation / rotation eps (1 mm / 0.3 deg by default). Measured
          // (docs/registration.md): 1x / 1x was slower from every start, 100x / 10x and 30x / 5x
          // were 1.3-1.7x slower on room_scans; the final pose is the same in all cases.
          RegistrationSettings ws = s;
          ws.translation_eps_m *= kWarmStartTranslationEpsScale;
          ws.rotation_eps_rad *= kWarmStartRotationEpsScale;
          Problem Pw = P;
          Pw.s = &ws;
          T = levenbergMarquardt(Pw, T, iterations, converged, 0.5 * level->resolution, fin);
          ndt_mode = static_cast<int>(s.ndt_neighbors);
        }
        converged = false;
        T = levenbergMarquardt(P, T, iterations, converged, 0.5 * level->resolution, fin);
      }
    } else if (m == RegistrationMethod::Direct) {
      T = levenbergMarquardt(P, T, iterations, converged, 0.0, fin);
    } else {
      T = gaussNewton(P, T, iterations, converged, fin);
    }
    res.milliseconds["optimize"] = msSince(t_opt);

    // ---- final report at T (the LM system is at T; GN's last one is one sub-eps step before)
    const auto t_rep = Clock::now();
    if (m != RegistrationMethod::Ndt && m != RegistrationMethod::Direct && !converged) fin = P.eval(T, true);
    Mat6 H_gn = fin.H;
    double r2 = fin.r2;
    long mres = fin.inliers;
    if (m == RegistrationMethod::Icp || m == RegistrationMethod::Gicp) mres = 3 * fin.inliers;
    long ndt_gn_inliers = 0;
    double ndt_gn_r2_euclid = 0.0;
    // geometric (point-to-plane) information for the degeneracy report: independent of the
    // method's weighting (GICP/NDT regularisation would otherwise hide flat directions). On a GPU
    // backend that has them, the NDT Gauss-Newton system and this information come from the device.
    Mat6 H_geo = Mat6::Zero();
    bool geo_on_device = false;
    if (m == RegistrationMethod::Ndt) {
      Sys gn;
      geo_on_device = g && g->ndtReport(static_cast<int>(level - ndt.data()), T, gn, H_geo);
      if (!geo_on_device) gn = ndtGaussNewtonCpu(*level, src, T);
      ndt_gn_inliers = gn.inliers;
      ndt_gn_r2_euclid = gn.r2_euclid;
      H_gn = gn.H;
      r2 = gn.r2;
      mres = 3 * gn.inliers;
    } else if (fused) {
      geo_on_device = g->icpGeometricInformation(T, H_geo);
      if (!geo_on_device) g->lastCorrespondences(corr);
    }
    const Mat3 Rd = T.linear();
    const Eigen::Matrix3f Rf = Rd.cast<float>();
    const Eigen::Vector3f tf = T.translation().cast<float>();
    if (!geo_on_device) H_geo = reduce(n, [&](std::size_t i, Sys& acc) {
      Vec3 nrm;
      const Eigen::Vector3f q = Rf * src[i].head<3>() + tf;
      if (m == RegistrationMethod::Ndt) {
        int vi, vj, vk;
        kern::voxelCoord(q.x(), q.y(), q.z(), float(1.0 / level->resolution), vi, vj, vk);
        const int v = level->table.find(vi, vj, vk);
        if (v < 0) return;
        nrm = level->normal[static_cast<std::size_t>(v)];
      } else if (m == RegistrationMethod::Direct) {
        float d;
        Eigen::Vector3f gr;
        if (!field->sample(q, d, gr) || !(std::abs(d) <= s.direct_max_distance_m) || !gr.allFinite()) return;
        nrm = gr.cast<double>();
      } else {
        if (corr[i] < 0) return;
        nrm = tgt_normal[static_cast<std::size_t>(corr[i])];
      }
      const Eigen::Matrix<double, 1, 6> J = nrm.transpose() * kern::pointJacobian<double>(Rd, src[i].head<3>().cast<double>());
      acc.H += J.transpose() * J;
      acc.inliers += 1;
    }).H;
    res.T_target_source = T;
    res.converged = converged;
    res.iterations = iterations;
    fillReport(res, fin, H_gn, r2, mres, H_geo, s, rot_scale);
    if (m == RegistrationMethod::Ndt) {
      // inliers: points whose containing voxel holds a Gaussian
      res.num_inliers = static_cast<std::size_t>(std::max<long>(0, ndt_gn_inliers));
      res.inlier_ratio = double(res.num_inliers) / double(n);
      // rmse: each inlier's distance to the mean of the Gaussian of its containing voxel (one term
      // per point). The optimizer's system sums over the 7/27-voxel neighbourhood, which would
      // count every point several times and inflate the figure by the neighbour spacing.
      res.rmse = ndt_gn_inliers > 0 ? std::sqrt(ndt_gn_r2_euclid / double(ndt_gn_inliers)) : 0.0;
    }
    res.milliseconds["report"] = msSince(t_rep);
    if (g && m != RegistrationMethod::Ndt) res.milliseconds["correspondences"] = corr_ms;
    res.milliseconds["linearize"] = lin_ms;
  });
  res.milliseconds["total"] = msSince(t_total);
  return res;
}

}  // namespace vdbloc
