/// @file registration_math.hpp
/// @brief Per-point registration factors shared verbatim by the CPU (double) and CUDA (float)
/// paths: robust kernels, point Jacobians, ICP / point-to-plane / GICP / NDT / direct
/// linearisation. GLSL twins: shaders/ndt_score.comp, shaders/reg_corr.comp.
///
/// Parameterisation: T (+) delta = (R Exp(phi), t + R rho) with delta = (rho, phi) in the source
/// frame (right perturbation on SO(3) x R^3). For a source point p the transformed point is
/// q = R p + t and dq/d(rho, phi) = [R, -R [p]x]; the only second derivatives are
/// d2q/dphi_i dphi_j = R (E_i E_j + E_j E_i) p / 2 with E_i = [e_i]x.
#pragma once

#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <cmath>

#include "vdbloc/core/hostdev.hpp"

namespace vdbloc::kern {

/// Robust kernel ids (same values as vdbloc::RobustKernel).
enum RobustId : int { kRobustNone = 0, kRobustHuber = 1, kRobustCauchy = 2, kRobustTukey = 3 };

/// IRLS weight w(r) = rho'(r) / r for a residual of squared norm r2 and kernel width c.
template <typename S>
VDBLOC_HOSTDEV VDBLOC_INLINE S robustWeight(int kind, S r2, S c) {
  const S c2 = c * c;
  switch (kind) {
    case kRobustHuber: {
      const S r = sqrt(r2);
      return r <= c ? S(1) : c / r;
    }
    case kRobustCauchy: return S(1) / (S(1) + r2 / c2);
    case kRobustTukey: {
      if (r2 >= c2) return S(0);
      const S u = S(1) - r2 / c2;
      return u * u;
    }
    default: return S(1);
  }
}

/// Robust cost rho(r) (equals r^2/2 for kind None).
template <typename S>
VDBLOC_HOSTDEV VDBLOC_INLINE S robustCost(int kind, S r2, S c) {
  const S c2 = c * c;
  switch (kind) {
    case kRobustHuber: {
      const S r = sqrt(r2);
      return r <= c ? S(0.5) * r2 : c * (r - S(0.5) * c);
    }
    case kRobustCauchy: return S(0.5) * c2 * log(S(1) + r2 / c2);
    case kRobustTukey: {
      if (r2 >= c2) return c2 / S(6);
      const S u = S(1) - r2 / c2;
      return c2 / S(6) * (S(1) - u * u * u);
    }
    default: return S(0.5) * r2;
  }
}

template <typename S>
VDBLOC_HOSTDEV VDBLOC_INLINE Eigen::Matrix<S, 3, 3> hat3(const Eigen::Matrix<S, 3, 1>& v) {
  Eigen::Matrix<S, 3, 3> m;
  m << S(0), -v.z(), v.y(), v.z(), S(0), -v.x(), -v.y(), v.x(), S(0);
  return m;
}

/// dq/d(rho, phi) = [R, -R [p]x] (3x6).
template <typename S>
VDBLOC_HOSTDEV VDBLOC_INLINE Eigen::Matrix<S, 3, 6> pointJacobian(const Eigen::Matrix<S, 3, 3>& R,
                                                                  const Eigen::Matrix<S, 3, 1>& p) {
  Eigen::Matrix<S, 3, 6> J;
  J.template block<3, 3>(0, 0) = R;
  J.template block<3, 3>(0, 3) = -R * hat3<S>(p);
  return J;
}

/// Accumulated normal equations of a cost: H (6x6), b (gradient, 6), e (cost), inliers.
template <typename S>
struct LinearSystem {
  Eigen::Matrix<S, 6, 6> H = Eigen::Matrix<S, 6, 6>::Zero();
  Eigen::Matrix<S, 6, 1> b = Eigen::Matrix<S, 6, 1>::Zero();
  S e = S(0);         ///< cost
  S r2 = S(0);        ///< sum of squared (unweighted) residuals over inliers (covariance scale)
  S r2_euclid = S(0); ///< sum of squared Euclidean residuals [m^2] (rmse)
  long inliers = 0;
  VDBLOC_HOSTDEV void add(const LinearSystem& o) {
    H += o.H;
    b += o.b;
    e += o.e;
    r2 += o.r2;
    r2_euclid += o.r2_euclid;
    inliers += o.inliers;
  }
};

/// Adds J^T M J to H and J^T m to b for J = pointJacobian(R, p) without forming J: with
/// A = R^T M R (symmetric, source frame), g = R^T m and P = [p]x, J = R [I, -P] gives
/// J^T M J = [[A, -A P], [P A, -P A P]] and J^T m = [g; p x g] (a third of the flops of the
/// generic 6x3 * 3x3 * 3x6 product; the same numbers up to rounding).
template <typename S>
VDBLOC_HOSTDEV VDBLOC_INLINE void addPointJacobianSystem(const Eigen::Matrix<S, 3, 3>& A, const Eigen::Matrix<S, 3, 1>& g,
                                                         const Eigen::Matrix<S, 3, 1>& p, Eigen::Matrix<S, 6, 6>& H,
                                                         Eigen::Matrix<S, 6, 1>& b) {
  const Eigen::Matrix<S, 3, 3> P = hat3<S>(p);
  const Eigen::Matrix<S, 3, 3> AP = A * P;
  H.template block<3, 3>(0, 0) += A;
  H.template block<3, 3>(0, 3) -= AP;
  H.template block<3, 3>(3, 0) -= AP.transpose();  // P A = -(A P)^T
  H.template block<3, 3>(3, 3) -= P * AP;
  b.template head<3>() += g;
  b.template tail<3>() += p.cross(g);
}

/// Point-to-point ICP: residual r = q - target (3). Adds w J^T J, w J^T r, rho(|r|).
template <typename S>
VDBLOC_HOSTDEV VDBLOC_INLINE void linearizePointToPoint(const Eigen::Matrix<S, 3, 3>& R, const Eigen::Matrix<S, 3, 1>& t,
                                                        const Eigen::Matrix<S, 3, 1>& p,
                                                        const Eigen::Matrix<S, 3, 1>& target, int robust, S scale,
                                                        LinearSystem<S>& sys) {
  const Eigen::Matrix<S, 3, 1> r = R * p + t - target;
  const S r2 = r.squaredNorm();
  const S w = robustWeight<S>(robust, r2, scale);
  // J^T w I J with A = R^T (w I) R = w I
  addPointJacobianSystem<S>(w * Eigen::Matrix<S, 3, 3>::Identity(), w * (R.transpose() * r), p, sys.H, sys.b);
  sys.e += robustCost<S>(robust, r2, scale);
  sys.r2 += r2;
  sys.r2_euclid += r2;
  sys.inliers += 1;
}

/// Point-to-plane ICP: residual r = n^T (q - target) (1).
template <typename S>
VDBLOC_HOSTDEV VDBLOC_INLINE void linearizePointToPlane(const Eigen::Matrix<S, 3, 3>& R, const Eigen::Matrix<S, 3, 1>& t,
                                                        const Eigen::Matrix<S, 3, 1>& p,
                                                        const Eigen::Matrix<S, 3, 1>& target,
                                                        const Eigen::Matrix<S, 3, 1>& normal, int robust, S scale,
                                                        LinearSystem<S>& sys) {
  const Eigen::Matrix<S, 3, 1> d = R * p + t - target;
  const S r = normal.dot(d);
  const S w = robustWeight<S>(robust, r * r, scale);
  const Eigen::Matrix<S, 1, 6> J = normal.transpose() * pointJacobian<S>(R, p);
  sys.H += w * J.transpose() * J;
  sys.b += w * J.transpose() * r;
  sys.e += robustCost<S>(robust, r * r, scale);
  sys.r2 += r * r;
  sys.r2_euclid += d.squaredNorm();
  sys.inliers += 1;
}

/// GICP: residual r = q - target, weight M = (C_t + R C_s R^T)^-1; cost rho(r^T M r).
template <typename S>
VDBLOC_HOSTDEV VDBLOC_INLINE void linearizeGicp(const Eigen::Matrix<S, 3, 3>& R, const Eigen::Matrix<S, 3, 1>& t,
                                                const Eigen::Matrix<S, 3, 1>& p, const Eigen::Matrix<S, 3, 3>& cov_s,
                                                const Eigen::Matrix<S, 3, 1>& target,
                                                const Eigen::Matrix<S, 3, 3>& cov_t, int robust, S scale,
                                                LinearSystem<S>& sys) {
  const Eigen::Matrix<S, 3, 1> r = R * p + t - target;
  // in the source frame: A = R^T M R = (cov_s + R^T cov_t R)^-1 and r' = R^T r, m2 = r'^T A r'
  const Eigen::Matrix<S, 3, 1> rs = R.transpose() * r;
  const Eigen::Matrix<S, 3, 3> C = cov_s + R.transpose() * cov_t * R;
  const Eigen::Matrix<S, 3, 3> A = C.inverse();
  const Eigen::Matrix<S, 3, 1> Ar = A * rs;
  const S m2 = rs.dot(Ar);
  const S w = robustWeight<S>(robust, m2, scale);
  addPointJacobianSystem<S>(w * A, w * Ar, p, sys.H, sys.b);
  sys.e += robustCost<S>(robust, m2, scale);
  sys.r2 += m2;
  sys.r2_euclid += r.squaredNorm();
  sys.inliers += 1;
}

/// Magnusson's NDT constants for a voxel size and outlier ratio (as PCL computes them).
template <typename S>
VDBLOC_HOSTDEV VDBLOC_INLINE void ndtConstants(S resolution, S outlier_ratio, S& d1, S& d2) {
  const S c1 = S(10) * (S(1) - outlier_ratio);
  const S c2 = outlier_ratio / (resolution * resolution * resolution);
  const S d3 = -log(c2);
  d1 = -log(c1 + c2) - d3;
  d2 = S(-2) * log((-log(c1 * exp(S(-0.5)) + c2) - d3) / d1);
}

/// NDT, per (point, voxel) term f = d1 exp(-d2/2 x^T Si x), x = q - mean (d1 < 0: f is the
/// negative PCL score). The derivatives of every voxel term of one point share the point Jacobian
/// J, so they are gathered in 3D first: g3 += c s and M3 += c (Si - d2 s s^T) with s = Si x and
/// c = -d1 d2 exp(..) > 0; ndtPointToSystem() then adds J^T g3 and J^T M3 J + (second-order term)
/// once per point. Returns true when the term contributed to the derivatives.
template <typename S>
VDBLOC_HOSTDEV VDBLOC_INLINE bool ndtAccumulateVoxel(const Eigen::Matrix<S, 3, 1>& q, const Eigen::Matrix<S, 3, 1>& mean,
                                                     const Eigen::Matrix<S, 3, 3>& icov, S d1, S d2, S& e,
                                                     Eigen::Matrix<S, 3, 1>& g3, Eigen::Matrix<S, 3, 3>& M3, S& r2,
                                                     S& r2_euclid) {
  const Eigen::Matrix<S, 3, 1> x = q - mean;
  const Eigen::Matrix<S, 3, 1> Six = icov * x;
  const S m = x.dot(Six);
  r2 += m;
  r2_euclid += x.squaredNorm();
  // terms below e^-18 (1.5e-8) of the peak are dropped (score and derivatives): they change
  // nothing measurable, and skipping the exp makes the 7/27-voxel neighbourhoods cheap
  if (d2 * m * S(0.5) > S(18)) return false;
  const S ex = exp(-d2 * m * S(0.5));
  e += d1 * ex;
  const S c = -d1 * d2 * ex;  // > 0
  g3 += c * Six;
  M3 += c * (icov - d2 * Six * Six.transpose());
  return true;
}

/// Adds the gathered NDT derivatives of one point p (source frame) to the system:
/// b += J^T g3, H += J^T M3 J + x^T Si d2q/dphi_i dphi_j (with u = R^T g3).
template <typename S>
VDBLOC_HOSTDEV VDBLOC_INLINE void ndtPointToSystem(const Eigen::Matrix<S, 3, 3>& R, const Eigen::Matrix<S, 3, 1>& p,
                                                   const Eigen::Matrix<S, 3, 1>& g3, const Eigen::Matrix<S, 3, 3>& M3,
                                                   bool want_hessian, LinearSystem<S>& sys) {
  // gradient and Gauss-Newton part in the source frame: u = R^T g3, A = R^T M3 R
  const Eigen::Matrix<S, 3, 1> u = R.transpose() * g3;
  if (!want_hessian) {
    sys.b.template head<3>() += u;
    sys.b.template tail<3>() += p.cross(u);
    return;
  }
  const Eigen::Matrix<S, 3, 3> A = R.transpose() * M3 * R;
  addPointJacobianSystem<S>(A, u, p, sys.H, sys.b);
  // second-order term: d2q/dphi_i dphi_j = R (E_i E_j + E_j E_i) p / 2, E_i = [e_i]x, and
  // (E_i E_j + E_j E_i) p / 2 = (e_j p_i + e_i p_j) / 2 - delta_ij p, so with u = R^T g3:
  const S up = u.dot(p);
  for (int i = 0; i < 3; ++i) {
    for (int j = i; j < 3; ++j) {
      S v = S(0.5) * (u[j] * p[i] + u[i] * p[j]);
      if (i == j) v -= up;
      sys.H(3 + i, 3 + j) += v;
      if (i != j) sys.H(3 + j, 3 + i) += v;
    }
  }
}

/// One NDT (point, voxel) term with its exact gradient and (if want_hessian) Hessian w.r.t. delta.
template <typename S>
VDBLOC_HOSTDEV VDBLOC_INLINE void linearizeNdt(const Eigen::Matrix<S, 3, 3>& R, const Eigen::Matrix<S, 3, 1>& t,
                                               const Eigen::Matrix<S, 3, 1>& p, const Eigen::Matrix<S, 3, 1>& mean,
                                               const Eigen::Matrix<S, 3, 3>& icov, S d1, S d2, bool want_hessian,
                                               LinearSystem<S>& sys) {
  Eigen::Matrix<S, 3, 1> g3 = Eigen::Matrix<S, 3, 1>::Zero();
  Eigen::Matrix<S, 3, 3> M3 = Eigen::Matrix<S, 3, 3>::Zero();
  sys.inliers += 1;
  if (ndtAccumulateVoxel<S>(R * p + t, mean, icov, d1, d2, sys.e, g3, M3, sys.r2, sys.r2_euclid))
    ndtPointToSystem<S>(R, p, g3, M3, want_hessian, sys);
}

/// Direct method: residual r = d(q) from a distance field with gradient g at q.
template <typename S>
VDBLOC_HOSTDEV VDBLOC_INLINE void linearizeDistance(const Eigen::Matrix<S, 3, 3>& R, const Eigen::Matrix<S, 3, 1>& p,
                                                    S distance, const Eigen::Matrix<S, 3, 1>& gradient, int robust,
                                                    S scale, LinearSystem<S>& sys) {
  const S r2 = distance * distance;
  const S w = robustWeight<S>(robust, r2, scale);
  const Eigen::Matrix<S, 1, 6> J = gradient.transpose() * pointJacobian<S>(R, p);
  sys.H += w * J.transpose() * J;
  sys.b += w * J.transpose() * distance;
  sys.e += robustCost<S>(robust, r2, scale);
  sys.r2 += r2;
  sys.r2_euclid += r2;
  sys.inliers += 1;
}

/// Integer voxel coordinate of p for voxel size 1/inv_res.
VDBLOC_HOSTDEV VDBLOC_INLINE void voxelCoord(float x, float y, float z, float inv_res, int& i, int& j, int& k) {
  i = static_cast<int>(floorf(x * inv_res));
  j = static_cast<int>(floorf(y * inv_res));
  k = static_cast<int>(floorf(z * inv_res));
}

/// Spatial hash of a voxel coordinate (the Teschner et al. primes), same in GLSL.
VDBLOC_HOSTDEV VDBLOC_INLINE unsigned voxelHash(int i, int j, int k) {
  return (static_cast<unsigned>(i) * 73856093u) ^ (static_cast<unsigned>(j) * 19349669u) ^
         (static_cast<unsigned>(k) * 83492791u);
}

/// Open-addressing voxel table (linear probing): keys are (i, j, k, valid) int4, values int.
/// capacity is a power of two; empty slots have key.w == 0. Shared by CPU, CUDA and GLSL.
struct VoxelTableView {
  const int* keys;    ///< 4 ints per slot
  const int* values;  ///< 1 int per slot
  unsigned mask;      ///< capacity - 1
};

/// Index stored for voxel (i, j, k) or -1.
VDBLOC_HOSTDEV VDBLOC_INLINE int voxelLookup(const VoxelTableView& tab, int i, int j, int k) {
  unsigned h = voxelHash(i, j, k) & tab.mask;
  for (unsigned probe = 0; probe <= tab.mask; ++probe) {
    const int* key = tab.keys + 4 * h;
    if (key[3] == 0) return -1;
    if (key[0] == i && key[1] == j && key[2] == k) return tab.values[h];
    h = (h + 1) & tab.mask;
  }
  return -1;
}


// ---- per-point covariances (GICP, point-to-plane normals) ------------------------------------

/// Moments of a point's k neighbours about the query point o (small numbers: no cancellation for
/// far-away clouds). add() in neighbour order, then neighborCovariance(). The sums and the six
/// distinct entries of the symmetric scatter are kept as scalars: Eigen's 3x3 outer-product
/// expressions computed all nine entries and were a third of the CPU covariance loop.
struct NeighborMoments {
  double sx = 0.0, sy = 0.0, sz = 0.0;                              ///< sum of d
  double xx = 0.0, xy = 0.0, xz = 0.0, yy = 0.0, yz = 0.0, zz = 0.0;  ///< sum of d d^T (upper triangle)
  int count = 0;
  VDBLOC_HOSTDEV VDBLOC_INLINE void add(const Eigen::Vector3d& d) {
    const double x = d.x(), y = d.y(), z = d.z();
    sx += x, sy += y, sz += z;
    xx += x * x, xy += x * y, xz += x * z;
    yy += y * y, yz += y * z, zz += z * z;
    ++count;
  }
};

/// Normal (smallest-eigenvalue direction of the neighbours' covariance; of 1e-3 I below 3
/// neighbours) and the plane-regularised GICP covariance V diag(eps, 1, 1) V^T = I - (1 - eps) n n^T.
/// The CPU (reg::estimateCovariances) and the CUDA source covariances both call this, in double.
VDBLOC_HOSTDEV VDBLOC_INLINE void neighborCovariance(const NeighborMoments& m, double eps, Eigen::Matrix3d* cov,
                                                     Eigen::Vector3d* normal) {
  Eigen::Matrix3d C = Eigen::Matrix3d::Identity() * 1e-3;
  if (m.count >= 3) {
    const double g = m.count, mx = m.sx / g, my = m.sy / g, mz = m.sz / g;
    C(0, 0) = (m.xx - g * (mx * mx)) / g;
    C(1, 1) = (m.yy - g * (my * my)) / g;
    C(2, 2) = (m.zz - g * (mz * mz)) / g;
    C(0, 1) = C(1, 0) = (m.xy - g * (mx * my)) / g;
    C(0, 2) = C(2, 0) = (m.xz - g * (mx * mz)) / g;
    C(1, 2) = C(2, 1) = (m.yz - g * (my * mz)) / g;
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
  es.computeDirect(C);
  const Eigen::Vector3d nrm = es.eigenvectors().col(0).normalized();
  if (normal) *normal = nrm;
  if (cov) *cov = Eigen::Matrix3d::Identity() - (1.0 - eps) * nrm * nrm.transpose();
}

// ---- exact k nearest neighbours in a uniform grid (GPU source covariances) -------------------

/// A point of a kNN grid, grouped by cell: coordinates and original index (16 B).
struct alignas(16) GridPoint {
  float x, y, z;
  int idx;
};

/// Slot key of an empty kNN-grid hash slot.
constexpr unsigned long long kGridEmptyKey = ~0ull;

/// Uniform grid over a point set for exact kNN: cell (i, j, k) in [0, dims) of edge `cell` from
/// `origin`, open-addressing hash of the occupied cells (voxelHash, linear probing, 64-bit keys
/// gridKey()), points grouped by slot (CSR over the slots). Built on the host
/// (reg::buildKnnGrid, tests) or on the device (kernels/registration.cu), searched by gridKnn().
struct KnnGridView {
  const unsigned long long* keys;  ///< capacity slots
  const int* start;                ///< capacity + 1: slot s holds points[start[s] .. start[s + 1])
  const GridPoint* points;
  unsigned mask;                   ///< capacity - 1 (capacity a power of two)
  float origin[3];
  float cell, inv_cell;
  int dims[3];                     ///< cells per axis (each < 2^21)
};

VDBLOC_HOSTDEV VDBLOC_INLINE unsigned long long gridKey(int i, int j, int k) {
  return (static_cast<unsigned long long>(i) << 42) | (static_cast<unsigned long long>(j) << 21) |
         static_cast<unsigned long long>(k);
}

/// Cell of a point (clamped into the grid: rounding at the far faces).
VDBLOC_HOSTDEV VDBLOC_INLINE void gridCell(const KnnGridView& g, float x, float y, float z, int c[3]) {
  const float p[3] = {x, y, z};
  for (int a = 0; a < 3; ++a) {
    int v = static_cast<int>(floorf((p[a] - g.origin[a]) * g.inv_cell));
    v = v < 0 ? 0 : (v >= g.dims[a] ? g.dims[a] - 1 : v);
    c[a] = v;
  }
}

/// Hash slot of an occupied cell, or -1.
VDBLOC_HOSTDEV VDBLOC_INLINE int gridSlot(const KnnGridView& g, int i, int j, int k) {
  const unsigned long long key = gridKey(i, j, k);
  unsigned h = voxelHash(i, j, k) & g.mask;
  for (unsigned probe = 0; probe <= g.mask; ++probe) {
    const unsigned long long s = g.keys[h];
    if (s == key) return static_cast<int>(h);
    if (s == kGridEmptyKey) return -1;
    h = (h + 1) & g.mask;
  }
  return -1;
}

/// (d, i) before (d2, i2): distance, then index (the tie rule of the GPU kNN).
VDBLOC_HOSTDEV VDBLOC_INLINE bool knnBefore(float d, int i, float d2, int i2) { return d < d2 || (d == d2 && i < i2); }

/// Inserts (d, j) into the sorted list idx/d2 of at most k entries (count of them used).
VDBLOC_HOSTDEV VDBLOC_INLINE void knnInsert(int k, int& count, int* idx, float* d2, float d, int j) {
  if (count == k && !knnBefore(d, j, d2[k - 1], idx[k - 1])) return;
  int p = count < k ? count++ : k - 1;
  while (p > 0 && knnBefore(d, j, d2[p - 1], idx[p - 1])) {
    d2[p] = d2[p - 1];
    idx[p] = idx[p - 1];
    --p;
  }
  d2[p] = d;
  idx[p] = j;
}

/// Exact k nearest grid points of q (ascending by (distance, index); the query point itself is
/// one of them when it is in the grid). Visits shells of cells s = 0, 1, ... (Chebyshev distance s
/// from q's cell; cells farther than the current k-th distance skipped) and stops once the k-th
/// distance is within the radius the visited shells cover, s * cell + (q's distance to its cell's
/// faces), or the whole grid is visited. Returns false when that takes more than max_shell shells
/// (sparse neighbourhood: the caller searches all points instead); count = neighbours found.
VDBLOC_HOSTDEV VDBLOC_INLINE bool gridKnn(const KnnGridView& g, float qx, float qy, float qz, int k, int max_shell,
                                          int* idx, float* d2, int& count) {
  int c[3];
  gridCell(g, qx, qy, qz, c);
  const float q[3] = {qx, qy, qz};
  float m = g.cell;
  int smax = 0;
  for (int a = 0; a < 3; ++a) {
    const float lo = g.origin[a] + c[a] * g.cell;
    const float f = fminf(q[a] - lo, lo + g.cell - q[a]);
    m = fminf(m, f);
    const int far = c[a] > g.dims[a] - 1 - c[a] ? c[a] : g.dims[a] - 1 - c[a];
    smax = far > smax ? far : smax;
  }
  m = fmaxf(m, 0.f);
  count = 0;
  for (int s = 0; s <= smax; ++s) {
    if (s > max_shell) return false;
    for (int dx = -s; dx <= s; ++dx) {
      const int ci = c[0] + dx;
      if (ci < 0 || ci >= g.dims[0]) continue;
      for (int dy = -s; dy <= s; ++dy) {
        const int cj = c[1] + dy;
        if (cj < 0 || cj >= g.dims[1]) continue;
        const bool rim = dx == -s || dx == s || dy == -s || dy == s;
        const int step = rim || s == 0 ? 1 : 2 * s;
        for (int dz = -s; dz <= s; dz += step) {
          const int ck = c[2] + dz;
          if (ck < 0 || ck >= g.dims[2]) continue;
          if (count == k) {  // skip cells entirely beyond the current k-th distance
            const int cc[3] = {ci, cj, ck};
            float bd = 0.f;
            for (int a = 0; a < 3; ++a) {
              const float lo = g.origin[a] + cc[a] * g.cell;
              const float o = fmaxf(fmaxf(lo - q[a], q[a] - (lo + g.cell)), 0.f);
              bd += o * o;
            }
            if (bd > d2[k - 1]) continue;
          }
          const int slot = gridSlot(g, ci, cj, ck);
          if (slot < 0) continue;
          for (int e = g.start[slot]; e < g.start[slot + 1]; ++e) {
            const GridPoint p = g.points[e];
            const float ex = p.x - qx, ey = p.y - qy, ez = p.z - qz;
            knnInsert(k, count, idx, d2, ex * ex + ey * ey + ez * ez, p.idx);
          }
        }
      }
    }
    const float r = s * g.cell + m;
    if (count == k && d2[k - 1] <= r * r) return true;
  }
  return true;
}

}  // namespace vdbloc::kern
