// CUDA hot paths of the registration module, on one stream per target:
// - NDT scoring and the fused ICP / point-to-plane / GICP evaluation: one launch per evaluation
//   that ends in a deterministic device-side reduction (every block writes its record in double,
//   the last block to finish sums the records in a fixed order), then one ~250 B copy into pinned
//   memory. Correspondences stay on the device.
// - GICP source covariances: exact k nearest neighbours in a uniform grid built on the device
//   (hash of occupied cells, atomics), searched in growing shells (kern::gridKnn), points with a
//   sparse neighbourhood by a block-wide scan of all points; kern::neighborCovariance in double.
// - the report stage: NDT Gauss-Newton system + geometric information, or the geometric
//   information of the ICP-like correspondences, in double.
// The per-point math is kernels/registration_math.hpp, the same code as the CPU path. Parity:
// tests/gpu/test_registration_cuda.cpp.
#include <cuda_runtime.h>

#include <algorithm>
#include <climits>
#include <cstdlib>
#include <cstring>
#include <string>

#include "cuda_buffers.cuh"
#include "registration/knn_grid.hpp"
#include "registration/reg_gpu.hpp"
#include "vdbloc/core/errors.hpp"

namespace vdbloc::reg {

namespace {
void check(cudaError_t e, const char* what) {
  if (e != cudaSuccess) {
    cudaGetLastError();
    throw BackendUnavailable(std::string("registration (cuda): ") + what + ": " + cudaGetErrorName(e) + ": " +
                             cudaGetErrorString(e));
  }
}

constexpr int kBlock = 256;  // 79 blocks for 20k points: 10 block records per thread in the final sum
constexpr int kWarps = kBlock / 32;
constexpr int kMaxRecord = 64;  // doubles of one reduced record
constexpr int kSysValues = 31;  // H upper triangle (21), b (6), e, inliers, r2, r2_euclid
constexpr int kKnnMax = 32;     // largest k of the device covariances
constexpr int kFallbackBlock = 256;
constexpr int kFallbackGrid = 264;  // 2 per H100 SM; blocks beyond the fallback count exit at once
constexpr int kScanThreads = 1024;
constexpr int kCovThreads = 128;  // knnCovKernel block

struct Rigid {
  float m[12];
};
struct RigidD {
  double m[12];
};

// ---- deterministic reduction over the grid ---------------------------------------------------

/// Sums NV values per thread over the whole grid into out[0..NV) (double): warp shuffles (fixed
/// order), the block's warps in double into partial[block], then the last block to arrive sums
/// the block records in block order (split kSplit ways, then joined in order). Deterministic for
/// a given grid size, whichever block finishes last. Resets *counter for the next launch. Every
/// thread of the block must call it (blockDim.x == kBlock).
template <typename T, int NV>
__device__ __forceinline__ void gridReduce(T (&v)[NV], double* partial, unsigned* counter, double* out) {
  constexpr int kSplit = kBlock / NV > 0 ? kBlock / NV : 1;
  __shared__ double ws[kWarps][NV];
  __shared__ double acc[kSplit][NV];
  __shared__ bool last;
  const int lane = threadIdx.x & 31, warp = threadIdx.x >> 5;
#pragma unroll
  for (int k = 0; k < NV; ++k) {
    T x = v[k];
#pragma unroll
    for (int o = 16; o > 0; o >>= 1) x += __shfl_down_sync(0xffffffffu, x, o);
    if (lane == 0) ws[warp][k] = static_cast<double>(x);
  }
  __syncthreads();
  for (int k = threadIdx.x; k < NV; k += kBlock) {
    double s = 0.0;
    for (int w = 0; w < kWarps; ++w) s += ws[w][k];
    partial[blockIdx.x * NV + k] = s;
  }
  __threadfence();
  __syncthreads();
  if (threadIdx.x == 0) last = atomicAdd(counter, 1u) == gridDim.x - 1;
  __syncthreads();
  if (!last) return;
  __threadfence();
  for (int t = threadIdx.x; t < kSplit * NV; t += kBlock) {
    const int k = t % NV, s = t / NV;
    double sum = 0.0;
#pragma unroll 4
    for (unsigned b = static_cast<unsigned>(s); b < gridDim.x; b += kSplit) sum += __ldcg(partial + b * NV + k);
    acc[s][k] = sum;
  }
  __syncthreads();
  for (int k = threadIdx.x; k < NV; k += kBlock) {
    double sum = 0.0;
    for (int s = 0; s < kSplit; ++s) sum += acc[s][k];
    out[k] = sum;
  }
  if (threadIdx.x == 0) *counter = 0u;
}

/// H upper triangle (21) + b (6) of a system into v[0..27).
template <typename S, typename T, int NV>
__device__ __forceinline__ void packSystem(const Eigen::Matrix<S, 6, 6>& H, const Eigen::Matrix<S, 6, 1>& b,
                                           T (&v)[NV]) {
  static_assert(NV >= 27, "record too small");
  int u = 0;
#pragma unroll
  for (int r = 0; r < 6; ++r)
#pragma unroll
    for (int c = r; c < 6; ++c) v[u++] = static_cast<T>(H(r, c));
#pragma unroll
  for (int r = 0; r < 6; ++r) v[21 + r] = static_cast<T>(b(r));
}

/// Upper triangle of a symmetric 6x6 into v[off .. off + 21).
template <typename T, int NV>
__device__ __forceinline__ void packUpper(const Eigen::Matrix<double, 6, 6>& H, int off, T (&v)[NV]) {
  int u = off;
#pragma unroll
  for (int r = 0; r < 6; ++r)
#pragma unroll
    for (int c = r; c < 6; ++c) v[u++] = static_cast<T>(H(r, c));
}

/// One thread's source point p, the pose (R, t) and the transformed point q = R p + t.
template <typename S, typename RT>
struct ThreadPoint {
  Eigen::Matrix<S, 3, 1> p, t, q;
  Eigen::Matrix<S, 3, 3> R;
  __device__ ThreadPoint(const float4* src, int i, const RT& T) {
    const float4 s = src[i];
    p = Eigen::Matrix<S, 3, 1>(s.x, s.y, s.z);
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) R(r, c) = T.m[r * 4 + c];
      t(r) = T.m[r * 4 + 3];
    }
    q = R * p + t;
  }
};

/// Exact nearest target point within sqrt(max_d2) of q in the 27 grid cells around it (cell edge
/// >= the correspondence distance; cells farther than the best so far are skipped); ties go to
/// the lower index, as on the CPU. -1 if none.
__device__ inline int gridNearest(float qx, float qy, float qz, const float4* tgt, const kern::VoxelTableView& cells,
                                  const int* start, const int* pts, float cell, float inv_cell, float max_d2) {
  int ci, cj, ck;
  kern::voxelCoord(qx, qy, qz, inv_cell, ci, cj, ck);
  // q's offsets to the low and high faces of its cell, per axis
  const float lo[3] = {qx - ci * cell, qy - cj * cell, qz - ck * cell};
  float best = max_d2;
  int best_i = -1;
  for (int n = 0; n < 27; ++n) {
    // centre cell first, then the 26 neighbours (the best distance so far prunes them)
    const int o = n == 0 ? 13 : (n <= 13 ? n - 1 : n);
    const int dx = o / 9 - 1, dy = (o / 3) % 3 - 1, dz = o % 3 - 1;
    const int d[3] = {dx, dy, dz};
    float bd = 0.f;
#pragma unroll
    for (int a = 0; a < 3; ++a) {
      const float f = d[a] < 0 ? lo[a] : (d[a] > 0 ? cell - lo[a] : 0.f);
      bd += f * f;
    }
    if (bd > best) continue;
    const int c = kern::voxelLookup(cells, ci + dx, cj + dy, ck + dz);
    if (c < 0) continue;
    for (int k = start[c]; k < start[c + 1]; ++k) {
      const int j = pts[k];
      const float4 t = tgt[j];
      const float ddx = t.x - qx, ddy = t.y - qy, ddz = t.z - qz;
      const float d2 = ddx * ddx + ddy * ddy + ddz * ddz;
      if (d2 < best || (d2 == best && best_i >= 0 && j < best_i)) {
        best = d2;
        best_i = j;
      }
    }
  }
  return best_i;
}

struct Reduce {
  double* partial;
  unsigned* counter;
  double* out;
};

// ---- NDT -----------------------------------------------------------------------------------

struct NdtArgs {
  const float4* src;
  int n;
  Rigid T;    // float: the voxel lookups (as the CPU: q in float)
  RigidD Td;  // the derivatives (double evaluations)
  const double* means;  // 3 per Gaussian (double, as the CPU: float copies cost 50 % more iterations)
  const double* icov;   // 9 per Gaussian
  kern::VoxelTableView cells;
  const int* start;
  const int* vox;
  kern::VoxelTableView table;  // containing voxel -> Gaussian (direct1)
  double d1, d2;
  float inv_res;
  int want_hessian, direct1;
  Reduce red;
};

constexpr int kNdtValues = kSysValues;  // H (21), b (6), e, inliers, r2, r2_euclid (rmse)

/// S = double: the CPU's arithmetic (ndtLinearizeCpu) on the Gaussians in double; S =
/// float: all-float per point (VDBLOC_CUDA_REG_PRECISION=float).
template <typename S>
__global__ void __launch_bounds__(kBlock) ndtKernel(NdtArgs a) {
  using V3 = Eigen::Matrix<S, 3, 1>;
  using M3 = Eigen::Matrix<S, 3, 3>;
  const int i = blockIdx.x * kBlock + threadIdx.x;
  S v[kNdtValues];
#pragma unroll
  for (int k = 0; k < kNdtValues; ++k) v[k] = S(0);
  if (i < a.n) {
    const ThreadPoint<float, Rigid> tf(a.src, i, a.T);
    int ci, cj, ck;
    kern::voxelCoord(tf.q.x(), tf.q.y(), tf.q.z(), a.inv_res, ci, cj, ck);
    // the Gaussians scoring q: the level's neighbourhood list of q's cell, or (direct1) the
    // Gaussian of the voxel containing q
    int begin = 0, end = 0, single = -1;
    if (a.direct1) {
      single = kern::voxelLookup(a.table, ci, cj, ck);
      end = single >= 0 ? 1 : 0;
    } else {
      const int cell = kern::voxelLookup(a.cells, ci, cj, ck);
      if (cell >= 0) {
        begin = a.start[cell];
        end = a.start[cell + 1];
      }
    }
    if (end > begin) {
      v[28] = S(1);  // scored
      const ThreadPoint<S, RigidD> tp(a.src, i, a.Td);
      V3 g3 = V3::Zero();
      M3 Mx = M3::Zero();
      S e = S(0), r2 = S(0), r2e = S(0);
      bool contributed = false;
      for (int k = begin; k < end; ++k) {
        const int g = a.direct1 ? single : a.vox[k];
        const double* mu = a.means + 3 * g;
        const double* si = a.icov + 9 * g;
        M3 Si;
        Si << S(si[0]), S(si[1]), S(si[2]), S(si[3]), S(si[4]), S(si[5]), S(si[6]), S(si[7]), S(si[8]);
        contributed |= kern::ndtAccumulateVoxel<S>(tp.q, V3(S(mu[0]), S(mu[1]), S(mu[2])), Si, S(a.d1), S(a.d2), e,
                                                    g3, Mx, r2, r2e);
      }
      v[27] = e;
      v[29] = r2;
      v[30] = r2e;
      if (contributed) {
        kern::LinearSystem<S> sys;
        kern::ndtPointToSystem<S>(tp.R, tp.p, g3, Mx, a.want_hessian != 0, sys);
        packSystem(sys.H, sys.b, v);
      }
    }
  }
  gridReduce<S, kNdtValues>(v, a.red.partial, a.red.counter, a.red.out);
}

/// NDT report: Gauss-Newton point-to-distribution system over the containing voxel (as
/// ndtGaussNewtonCpu, in double) and the geometric information of the voxel normals.
struct NdtReportArgs {
  const float4* src;
  int n;
  RigidD T;
  const double* means;  // as NdtArgs
  const double* icov;
  const float4* normals;
  kern::VoxelTableView table;
  float inv_res;
  Reduce red;
};

constexpr int kNdtReportValues = kSysValues + 21;  // GN system, geometric H upper triangle

__global__ void __launch_bounds__(kBlock) ndtReportKernel(NdtReportArgs a) {
  const int i = blockIdx.x * kBlock + threadIdx.x;
  double v[kNdtReportValues];
#pragma unroll
  for (int k = 0; k < kNdtReportValues; ++k) v[k] = 0.0;
  if (i < a.n) {
    const ThreadPoint<double, RigidD> tp(a.src, i, a.T);
    int vi, vj, vk;
    kern::voxelCoord(float(tp.q.x()), float(tp.q.y()), float(tp.q.z()), a.inv_res, vi, vj, vk);
    const int g = kern::voxelLookup(a.table, vi, vj, vk);
    if (g >= 0) {
      const double* mu = a.means + 3 * g;
      const double* si = a.icov + 9 * g;
      Eigen::Matrix3d S;
      S << si[0], si[1], si[2], si[3], si[4], si[5], si[6], si[7], si[8];
      const Eigen::Vector3d x = tp.q - Eigen::Vector3d(mu[0], mu[1], mu[2]);
      const Eigen::Matrix<double, 3, 6> J = kern::pointJacobian<double>(tp.R, tp.p);
      const Eigen::Matrix<double, 6, 6> H = J.transpose() * S * J;
      const Eigen::Matrix<double, 6, 1> b = J.transpose() * S * x;
      packSystem(H, b, v);
      const double m = x.dot(S * x);
      v[27] = 0.5 * m;
      v[28] = 1.0;
      v[29] = m;
      v[30] = x.squaredNorm();
      const float4 nn = a.normals[g];
      const Eigen::Matrix<double, 1, 6> Jg = Eigen::Vector3d(nn.x, nn.y, nn.z).transpose() * J;
      packUpper(Jg.transpose() * Jg, kSysValues, v);
    }
  }
  gridReduce<double, kNdtReportValues>(v, a.red.partial, a.red.counter, a.red.out);
}

// ---- correspondences -------------------------------------------------------------------------

struct TargetGrid {
  const float4* tgt;
  kern::VoxelTableView cells;
  const int* start;
  const int* pts;
  float cell, inv_cell, max_d2;
};

struct CorrArgs {
  const float4* src;
  int n;
  Rigid T;
  TargetGrid grid;
  int* corr;
};

__global__ void corrKernel(CorrArgs a) {
  const int i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= a.n) return;
  const float4 s = a.src[i];
  const float* m = a.T.m;
  const float qx = m[0] * s.x + m[1] * s.y + m[2] * s.z + m[3];
  const float qy = m[4] * s.x + m[5] * s.y + m[6] * s.z + m[7];
  const float qz = m[8] * s.x + m[9] * s.y + m[10] * s.z + m[11];
  const TargetGrid& g = a.grid;
  a.corr[i] = gridNearest(qx, qy, qz, g.tgt, g.cells, g.start, g.pts, g.cell, g.inv_cell, g.max_d2);
}

// ---- fused ICP / point-to-plane / GICP -----------------------------------------------------

struct IcpArgs {
  const float4* src;
  const float* src_cov;  // 6 per point (xx xy xz yy yz zz), GICP
  int n;
  Rigid T;    // float: the nearest-neighbour search (as the CPU: q in float)
  RigidD Td;  // the factors (double evaluations)
  TargetGrid grid;
  const float4* tgt_normal;  // point-to-plane
  const float* tgt_cov;      // 6 per point, GICP
  double scale;
  int mode, robust;
  int* corr;
  Reduce red;
};

template <typename S>
__device__ inline Eigen::Matrix<S, 3, 3> unpackCov(const float* c) {
  Eigen::Matrix<S, 3, 3> C;
  C << c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5];
  return C;
}

// Fused: nearest neighbour (float, as the CPU kd-tree) + ICP / point-to-plane / GICP factor
// (kern::, the CPU code; S = double by default, float with VDBLOC_CUDA_REG_PRECISION=float) +
// grid reduction (31 values). The correspondences stay on the device (report, tests).
template <typename S>
__global__ void __launch_bounds__(kBlock) icpKernel(IcpArgs a) {
  using V3 = Eigen::Matrix<S, 3, 1>;
  const int i = blockIdx.x * kBlock + threadIdx.x;
  S v[kSysValues];
#pragma unroll
  for (int k = 0; k < kSysValues; ++k) v[k] = S(0);
  if (i < a.n) {
    const TargetGrid& g = a.grid;
    int best_i;
    {
      const ThreadPoint<float, Rigid> tf(a.src, i, a.T);
      best_i = gridNearest(tf.q.x(), tf.q.y(), tf.q.z(), g.tgt, g.cells, g.start, g.pts, g.cell, g.inv_cell, g.max_d2);
    }
    a.corr[i] = best_i;
    if (best_i >= 0) {
      const ThreadPoint<S, RigidD> tp(a.src, i, a.Td);
      const float4 tq = g.tgt[best_i];
      const V3 target(tq.x, tq.y, tq.z);
      const S scale = S(a.scale);
      kern::LinearSystem<S> sys;
      if (a.mode == 0) {
        kern::linearizePointToPoint<S>(tp.R, tp.t, tp.p, target, a.robust, scale, sys);
      } else if (a.mode == 1) {
        const float4 nn = a.tgt_normal[best_i];
        kern::linearizePointToPlane<S>(tp.R, tp.t, tp.p, target, V3(nn.x, nn.y, nn.z), a.robust, scale, sys);
      } else {
        kern::linearizeGicp<S>(tp.R, tp.t, tp.p, unpackCov<S>(a.src_cov + 6 * i), target,
                               unpackCov<S>(a.tgt_cov + 6 * best_i), a.robust, scale, sys);
      }
      packSystem(sys.H, sys.b, v);
      v[27] = sys.e;
      v[28] = S(1);
      v[29] = sys.r2;
      v[30] = sys.r2_euclid;
    }
  }
  gridReduce<S, kSysValues>(v, a.red.partial, a.red.counter, a.red.out);
}

/// Geometric information J^T n n^T J over the correspondences (target normals), in double, as
/// the CPU report pass.
struct GeoArgs {
  const float4* src;
  int n;
  RigidD T;
  const int* corr;
  const float4* tgt_normal;
  Reduce red;
};

constexpr int kGeoValues = 22;  // H upper triangle, count

__global__ void __launch_bounds__(kBlock) icpGeoKernel(GeoArgs a) {
  const int i = blockIdx.x * kBlock + threadIdx.x;
  double v[kGeoValues];
#pragma unroll
  for (int k = 0; k < kGeoValues; ++k) v[k] = 0.0;
  if (i < a.n) {
    const int j = a.corr[i];
    if (j >= 0) {
      const ThreadPoint<double, RigidD> tp(a.src, i, a.T);
      const float4 nn = a.tgt_normal[j];
      const Eigen::Matrix<double, 1, 6> J =
          Eigen::Vector3d(nn.x, nn.y, nn.z).transpose() * kern::pointJacobian<double>(tp.R, tp.p);
      packUpper(J.transpose() * J, 0, v);
      v[21] = 1.0;
    }
  }
  gridReduce<double, kGeoValues>(v, a.red.partial, a.red.counter, a.red.out);
}

// ---- source covariances: device kNN grid ---------------------------------------------------

__global__ void knnGridInsertKernel(const float4* src, int n, kern::KnnGridView g, unsigned long long* keys,
                                    int* count, int* slot_of) {
  const int i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= n) return;
  const float4 p = src[i];
  int c[3];
  kern::gridCell(g, p.x, p.y, p.z, c);
  const unsigned long long key = kern::gridKey(c[0], c[1], c[2]);
  unsigned h = kern::voxelHash(c[0], c[1], c[2]) & g.mask;
  for (;;) {
    const unsigned long long old = atomicCAS(keys + h, kern::kGridEmptyKey, key);
    if (old == kern::kGridEmptyKey || old == key) break;
    h = (h + 1) & g.mask;
  }
  slot_of[i] = static_cast<int>(h);
  atomicAdd(count + h, 1);
}

/// Exclusive scan of count[0..cap) into start[0..cap] (one block of kScanThreads); zeroes count
/// (the scatter's fill counters).
__global__ void __launch_bounds__(kScanThreads) knnGridScanKernel(int* count, int* start, int cap) {
  __shared__ int sums[kScanThreads];
  const int t = threadIdx.x;
  const int chunk = (cap + kScanThreads - 1) / kScanThreads;
  const int b = min(cap, t * chunk), e = min(cap, b + chunk);
  int s = 0;
  for (int k = b; k < e; ++k) s += count[k];
  sums[t] = s;
  __syncthreads();
  for (int off = 1; off < kScanThreads; off <<= 1) {  // Hillis-Steele inclusive scan
    const int add = t >= off ? sums[t - off] : 0;
    __syncthreads();
    sums[t] += add;
    __syncthreads();
  }
  int run = sums[t] - s;  // exclusive prefix of this chunk
  for (int k = b; k < e; ++k) {
    start[k] = run;
    run += count[k];
    count[k] = 0;
  }
  if (t == kScanThreads - 1) start[cap] = sums[t];
}

__global__ void knnGridScatterKernel(const float4* src, int n, const int* slot_of, const int* start, int* fill,
                                     kern::GridPoint* pts) {
  const int i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= n) return;
  const int s = slot_of[i];
  const float4 p = src[i];
  pts[start[s] + atomicAdd(fill + s, 1)] = kern::GridPoint{p.x, p.y, p.z, i};
}

/// Covariance of source point i from its k nearest (idx), packed as 6 floats.
__device__ inline void writeCovariance(const float4* src, int i, const int* idx, int count, double eps, float* out) {
  const float4 o4 = src[i];
  const Eigen::Vector3d o(o4.x, o4.y, o4.z);
  kern::NeighborMoments mom;
  for (int j = 0; j < count; ++j) {
    const float4 p = src[idx[j]];
    mom.add(Eigen::Vector3d(p.x, p.y, p.z) - o);
  }
  Eigen::Matrix3d C;
  kern::neighborCovariance(mom, eps, &C, nullptr);
  float* d = out + 6 * i;
  d[0] = float(C(0, 0));
  d[1] = float(C(0, 1));
  d[2] = float(C(0, 2));
  d[3] = float(C(1, 1));
  d[4] = float(C(1, 2));
  d[5] = float(C(2, 2));
}

__global__ void knnCovKernel(const float4* src, int n, kern::KnnGridView g, int k, double eps, float* cov,
                             int* fallback, int* nfallback) {
  const int i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= n) return;
  int idx[kKnnMax];
  float d2[kKnnMax];
  int count = 0;
  const float4 q = src[i];
  if (!kern::gridKnn(g, q.x, q.y, q.z, k, kKnnMaxShell, idx, d2, count)) {
    fallback[atomicAdd(nfallback, 1)] = i;
    return;
  }
  writeCovariance(src, i, idx, count, eps, cov);
}

/// The points whose neighbourhood is too sparse for the shell search: one block per point scans
/// all points (each thread keeps its own k best), then k rounds of a block-wide (distance, index)
/// minimum over the threads' heads give the exact k nearest in gridKnn's order.
__global__ void __launch_bounds__(kFallbackBlock) knnFallbackKernel(const float4* src, int n, int k, double eps,
                                                                    float* cov, const int* fallback,
                                                                    const int* nfallback) {
  constexpr int kW = kFallbackBlock / 32;
  __shared__ float wd[kW];
  __shared__ int wi[kW];
  __shared__ int sel[kKnnMax];
  const int nf = *nfallback;
  const int lane = threadIdx.x & 31, warp = threadIdx.x >> 5;
  for (int f = blockIdx.x; f < nf; f += gridDim.x) {
    const int i = fallback[f];
    const float4 q = src[i];
    int idx[kKnnMax];
    float d2[kKnnMax];
    int count = 0;
    for (int j = threadIdx.x; j < n; j += kFallbackBlock) {
      const float4 p = src[j];
      const float ex = p.x - q.x, ey = p.y - q.y, ez = p.z - q.z;
      kern::knnInsert(k, count, idx, d2, ex * ex + ey * ey + ez * ez, j);
    }
    int head = 0;
    for (int r = 0; r < k; ++r) {
      float bd = head < count ? d2[head] : __int_as_float(0x7f800000);
      int bi = head < count ? idx[head] : INT_MAX;
#pragma unroll
      for (int o = 16; o > 0; o >>= 1) {
        const float od = __shfl_down_sync(0xffffffffu, bd, o);
        const int oi = __shfl_down_sync(0xffffffffu, bi, o);
        if (kern::knnBefore(od, oi, bd, bi)) {
          bd = od;
          bi = oi;
        }
      }
      if (lane == 0) {
        wd[warp] = bd;
        wi[warp] = bi;
      }
      __syncthreads();
      if (threadIdx.x == 0) {
        float md = wd[0];
        int mi = wi[0];
        for (int w = 1; w < kW; ++w)
          if (kern::knnBefore(wd[w], wi[w], md, mi)) {
            md = wd[w];
            mi = wi[w];
          }
        sel[r] = mi;
      }
      __syncthreads();
      if (head < count && idx[head] == sel[r]) ++head;
    }
    if (threadIdx.x == 0) writeCovariance(src, i, sel, min(k, n), eps, cov);
    __syncthreads();
  }
}

// ---- host side -------------------------------------------------------------------------------

/// Unit vectors as float4 (w = 0), the device layout of normals.
std::vector<Eigen::Vector4f> packNormals(const std::vector<Eigen::Vector3d>& n) {
  std::vector<Eigen::Vector4f> o(n.size());
  for (std::size_t i = 0; i < n.size(); ++i) o[i] << n[i].cast<float>(), 0.f;
  return o;
}

std::vector<float> packCovs(const std::vector<Eigen::Matrix3d>& c) {
  std::vector<float> o(6 * c.size());
  for (std::size_t i = 0; i < c.size(); ++i) {
    const auto& M = c[i];
    float* d = o.data() + 6 * i;
    d[0] = float(M(0, 0)); d[1] = float(M(0, 1)); d[2] = float(M(0, 2));
    d[3] = float(M(1, 1)); d[4] = float(M(1, 2)); d[5] = float(M(2, 2));
  }
  return o;
}

template <typename T>
using DevBuf = cudabuf::DeviceBuffer<T, check>;
template <typename T>
using PinnedBuf = cudabuf::PinnedBuffer<T, check>;

struct CudaLevel {
  DevBuf<double> means, icov;  // 3 / 9 doubles per Gaussian
  DevBuf<float4> normals;
  DevBuf<int> keys, vals, start, vox;  // neighbourhood lists (cell table -> Gaussians)
  DevBuf<int> tkeys, tvals;            // Gaussian table (containing voxel -> Gaussian)
  unsigned mask = 0, tmask = 0;
  double d1 = 0, d2 = 0;
  float inv_res = 1;
};

Rigid toRigid(const Pose3& T) {
  Rigid r;
  rigidRows(T, r.m);
  return r;
}
RigidD toRigidD(const Pose3& T) {
  RigidD r;
  const Eigen::Matrix4d M = T.matrix();
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 4; ++j) r.m[i * 4 + j] = M(i, j);
  return r;
}

kern::LinearSystem<double> unpackSystem(const double* r, int nv) {
  kern::LinearSystem<double> s;
  int t = 0;
  for (int a = 0; a < 6; ++a)
    for (int b = a; b < 6; ++b) {
      s.H(a, b) = r[t];
      s.H(b, a) = r[t];
      ++t;
    }
  for (int a = 0; a < 6; ++a) s.b(a) = r[21 + a];
  s.e = r[27];
  s.inliers = static_cast<long>(r[28] + 0.5);
  if (nv > 29) {
    s.r2 = r[29];
    s.r2_euclid = r[30];
  }
  return s;
}

Eigen::Matrix<double, 6, 6> unpackUpper(const double* r) {
  Eigen::Matrix<double, 6, 6> H;
  int t = 0;
  for (int a = 0; a < 6; ++a)
    for (int b = a; b < 6; ++b) {
      H(a, b) = r[t];
      H(b, a) = r[t];
      ++t;
    }
  return H;
}

class CudaTarget final : public GpuTarget {
public:
  explicit CudaTarget(const GpuTargetData& d) {
    int n = 0;
    check(cudaGetDeviceCount(&n), "cudaGetDeviceCount");
    if (n == 0) throw BackendUnavailable("registration (cuda): no CUDA device");
    check(cudaStreamCreateWithFlags(&stream_, cudaStreamNonBlocking), "cudaStreamCreate");
    out_.alloc(kMaxRecord);
    // The last block writes the reduced record straight into mapped pinned memory (no copy per
    // evaluation: NDT 20k / 100k 0.64 ms against 0.88 ms with the copy, H200, docs/benchmarks.md);
    // VDBLOC_CUDA_REG_RESULT=copy: cudaMemcpyAsync into pinned memory instead
    const char* rm = std::getenv("VDBLOC_CUDA_REG_RESULT");
    mapped_ = !(rm && std::string(rm) == "copy");
    host_out_.alloc(kMaxRecord, mapped_ ? cudaHostAllocMapped : cudaHostAllocDefault);
    // VDBLOC_CUDA_REG_PRECISION=float: all-float per-point evaluations (default double: the CPU's
    // arithmetic, so the optimiser takes the CPU's path; the points are few, latency dominates)
    // VDBLOC_CUDA_REG_REDUCE=host (diagnostics): copy the block records and sum them on the host
    // instead of using the last block's sum (isolates the device-side final reduction)
    const char* rr = std::getenv("VDBLOC_CUDA_REG_REDUCE");
    host_reduce_ = rr && std::string(rr) == "host";
    const char* pr = std::getenv("VDBLOC_CUDA_REG_PRECISION");
    double_ = !(pr && std::string(pr) == "float");
    if (mapped_)
      check(cudaHostGetDevicePointer(reinterpret_cast<void**>(&out_mapped_), host_out_.ptr, 0),
            "cudaHostGetDevicePointer");
    counter_.alloc(1);
    check(cudaMemsetAsync(counter_.ptr, 0, sizeof(unsigned), stream_), "cudaMemsetAsync");
    loadTarget(d);
  }
  ~CudaTarget() override {
    if (stream_) {
      cudaStreamSynchronize(stream_);
      cudaStreamDestroy(stream_);
    }
  }

  /// A new target in this object: the stream, the pinned record and every device buffer are kept
  /// (they only grow), so a localizer that re-targets at every submap refresh pays the uploads,
  /// not the set-up (stream, pinned and device allocations).
  bool retarget(const GpuTargetData& d) override {
    check(cudaStreamSynchronize(stream_), "retarget");
    loadTarget(d);
    return true;
  }

  Backend backend() const override { return Backend::Cuda; }
  bool hasFusedLinearize() const override { return true; }

  void setSource(const std::vector<Eigen::Vector4f>& src) override {
    n_ = src.size();
    blocks_ = (n_ + kBlock - 1) / kBlock;
    src_.alloc(n_);
    corr_.alloc(n_);
    partial_.alloc(std::max<std::size_t>(1, blocks_) * kMaxRecord);
    src_cov_ready_ = false;
    corr_valid_ = false;
    if (n_ == 0) return;
    // through pinned staging: an asynchronous DMA instead of the driver's pageable path (after
    // any earlier copy out of the staging buffer has finished)
    check(cudaStreamSynchronize(stream_), "setSource");
    staging_.alloc(n_);
    std::memcpy(staging_.ptr, src.data(), n_ * sizeof(float4));
    check(cudaMemcpyAsync(src_.ptr, staging_.ptr, n_ * sizeof(float4), cudaMemcpyHostToDevice, stream_),
          "cudaMemcpyAsync source");
  }

  void setSourceCovariances(const std::vector<Eigen::Matrix3d>& c) override {
    src_cov_.upload(packCovs(c), stream_);
    src_cov_ready_ = c.size() == n_;
  }

  bool computeSourceCovariances(int k, double eps) override {
    if (k < 1 || k > kKnnMax || n_ == 0) return false;
    k = std::min<int>(k, static_cast<int>(n_));
    // grid geometry from the bounding box of the host copy (the pinned staging of setSource)
    const KnnGridGeometry geo = knnGridGeometry(reinterpret_cast<const Eigen::Vector4f*>(staging_.ptr), n_, k);
    gkeys_knn_.alloc(geo.capacity);
    gcount_knn_.alloc(geo.capacity);
    gstart_knn_.alloc(geo.capacity + 1);
    slot_of_.alloc(n_);
    gpts_knn_.alloc(n_);
    fallback_.alloc(n_ + 1);  // the count is the last element
    src_cov_.alloc(6 * n_);
    const kern::KnnGridView g = knnGridView(geo, gkeys_knn_.ptr, gstart_knn_.ptr, gpts_knn_.ptr);
    const int n = static_cast<int>(n_);
    const unsigned grid = static_cast<unsigned>((n_ + 255) / 256);
    int* nfallback = fallback_.ptr + n_;
    check(cudaMemsetAsync(gkeys_knn_.ptr, 0xFF, geo.capacity * sizeof(unsigned long long), stream_), "memset");
    check(cudaMemsetAsync(gcount_knn_.ptr, 0, geo.capacity * sizeof(int), stream_), "memset");
    check(cudaMemsetAsync(nfallback, 0, sizeof(int), stream_), "memset");
    knnGridInsertKernel<<<grid, 256, 0, stream_>>>(src_.ptr, n, g, gkeys_knn_.ptr, gcount_knn_.ptr, slot_of_.ptr);
    check(cudaGetLastError(), "knnGridInsertKernel launch");
    knnGridScanKernel<<<1, kScanThreads, 0, stream_>>>(gcount_knn_.ptr, gstart_knn_.ptr, static_cast<int>(geo.capacity));
    check(cudaGetLastError(), "knnGridScanKernel launch");
    knnGridScatterKernel<<<grid, 256, 0, stream_>>>(src_.ptr, n, slot_of_.ptr, gstart_knn_.ptr, gcount_knn_.ptr,
                                                    gpts_knn_.ptr);
    check(cudaGetLastError(), "knnGridScatterKernel launch");
    // 128 threads per block (its local kNN arrays): its own grid, not the 256-thread one above
    // (with that one only the first half of the points got a covariance)
    const unsigned cov_grid = static_cast<unsigned>((n_ + kCovThreads - 1) / kCovThreads);
    knnCovKernel<<<cov_grid, kCovThreads, 0, stream_>>>(src_.ptr, n, g, k, eps, src_cov_.ptr, fallback_.ptr,
                                                       nfallback);
    check(cudaGetLastError(), "knnCovKernel launch");
    knnFallbackKernel<<<kFallbackGrid, kFallbackBlock, 0, stream_>>>(src_.ptr, n, k, eps, src_cov_.ptr, fallback_.ptr,
                                                                    nfallback);
    check(cudaGetLastError(), "knnFallbackKernel launch");
    check(cudaStreamSynchronize(stream_), "source covariances");
    src_cov_ready_ = true;
    return true;
  }

  void sourceCovariances(std::vector<Eigen::Matrix3d>& c) override {
    c.clear();
    if (!src_cov_ready_ || n_ == 0) return;
    std::vector<float> f(6 * n_);
    check(cudaMemcpyAsync(f.data(), src_cov_.ptr, f.size() * sizeof(float), cudaMemcpyDeviceToHost, stream_),
          "cudaMemcpyAsync D2H");
    check(cudaStreamSynchronize(stream_), "covariance download");
    c.resize(n_);
    for (std::size_t i = 0; i < n_; ++i) {
      const float* d = f.data() + 6 * i;
      c[i] << d[0], d[1], d[2], d[1], d[3], d[4], d[2], d[4], d[5];
    }
  }

  kern::LinearSystem<double> icpLinearize(int mode, const Pose3& T, double max_dist, int robust,
                                          double scale) override {
    if (!pts_host_) throw InvalidInput("registration (cuda): no target points");
    if (mode == 1 && !has_normals_) throw InvalidInput("registration (cuda): point-to-plane without target normals");
    if (mode == 2 && (!has_covs_ || !src_cov_ready_))
      throw InvalidInput("registration (cuda): GICP without covariances");
    if (max_dist != grid_cell_) buildGrid(max_dist);
    corr_valid_ = true;
    if (n_ == 0) return {};
    IcpArgs a{src_.ptr,     src_cov_.ptr, static_cast<int>(n_), toRigid(T), toRigidD(T), targetGrid(max_dist),
              tgt_normal_.ptr, tgt_cov_.ptr, scale, mode, robust, corr_.ptr, reduce()};
    if (double_)
      icpKernel<double><<<static_cast<unsigned>(blocks_), kBlock, 0, stream_>>>(a);
    else
      icpKernel<float><<<static_cast<unsigned>(blocks_), kBlock, 0, stream_>>>(a);
    check(cudaGetLastError(), "icpKernel launch");
    return unpackSystem(fetch(kSysValues), kSysValues);
  }

  void lastCorrespondences(std::vector<int>& corr) override {
    corr.assign(n_, -1);
    if (!corr_valid_ || n_ == 0) return;
    check(cudaMemcpyAsync(corr.data(), corr_.ptr, n_ * sizeof(int), cudaMemcpyDeviceToHost, stream_),
          "cudaMemcpyAsync D2H");
    check(cudaStreamSynchronize(stream_), "correspondence download");
  }

  bool icpGeometricInformation(const Pose3& T, Eigen::Matrix<double, 6, 6>& H_geo) override {
    if (!has_normals_ || !corr_valid_) return false;
    H_geo.setZero();
    if (n_ == 0) return true;
    GeoArgs a{src_.ptr, static_cast<int>(n_), toRigidD(T), corr_.ptr, tgt_normal_.ptr, reduce()};
    icpGeoKernel<<<static_cast<unsigned>(blocks_), kBlock, 0, stream_>>>(a);
    check(cudaGetLastError(), "icpGeoKernel launch");
    H_geo = unpackUpper(fetch(kGeoValues));
    return true;
  }

  void correspondences(const Pose3& T, double max_dist, std::vector<int>& corr) override {
    if (!pts_host_) throw InvalidInput("registration (cuda): no target points for correspondences");
    if (max_dist != grid_cell_) buildGrid(max_dist);
    corr.resize(n_);
    if (n_ == 0) return;
    CorrArgs a{src_.ptr, static_cast<int>(n_), toRigid(T), targetGrid(max_dist), corr_.ptr};
    corrKernel<<<static_cast<unsigned>((n_ + 255) / 256), 256, 0, stream_>>>(a);
    check(cudaGetLastError(), "corrKernel launch");
    corr_valid_ = true;
    check(cudaMemcpyAsync(corr.data(), corr_.ptr, n_ * sizeof(int), cudaMemcpyDeviceToHost, stream_),
          "cudaMemcpyAsync D2H");
    check(cudaStreamSynchronize(stream_), "correspondences");
  }

  kern::LinearSystem<double> ndtLinearize(int level, const Pose3& T, bool hessian) override {
    return ndtEval(level, T, hessian, false);
  }
  bool hasNdtDirect1() const override { return true; }
  kern::LinearSystem<double> ndtLinearizeDirect1(int level, const Pose3& T, bool hessian) override {
    return ndtEval(level, T, hessian, true);
  }

  kern::LinearSystem<double> ndtEval(int level, const Pose3& T, bool hessian, bool direct1) {
    CudaLevel& L = levelAt(level);
    if (n_ == 0) return {};
    NdtArgs a{src_.ptr,    static_cast<int>(n_), toRigid(T), toRigidD(T), L.means.ptr, L.icov.ptr,
              kern::VoxelTableView{L.keys.ptr, L.vals.ptr, L.mask}, L.start.ptr, L.vox.ptr,
              kern::VoxelTableView{L.tkeys.ptr, L.tvals.ptr, L.tmask}, L.d1, L.d2, L.inv_res,
              hessian ? 1 : 0, direct1 ? 1 : 0, reduce()};
    if (double_)
      ndtKernel<double><<<static_cast<unsigned>(blocks_), kBlock, 0, stream_>>>(a);
    else
      ndtKernel<float><<<static_cast<unsigned>(blocks_), kBlock, 0, stream_>>>(a);
    check(cudaGetLastError(), "ndtKernel launch");
    return unpackSystem(fetch(kNdtValues), kNdtValues);
  }

  bool ndtReport(int level, const Pose3& T, kern::LinearSystem<double>& gn, Eigen::Matrix<double, 6, 6>& H_geo) override {
    CudaLevel& L = levelAt(level);
    gn = {};
    H_geo.setZero();
    if (n_ == 0) return true;
    NdtReportArgs a{src_.ptr, static_cast<int>(n_), toRigidD(T), L.means.ptr, L.icov.ptr, L.normals.ptr,
                    kern::VoxelTableView{L.tkeys.ptr, L.tvals.ptr, L.tmask}, L.inv_res, reduce()};
    ndtReportKernel<<<static_cast<unsigned>(blocks_), kBlock, 0, stream_>>>(a);
    check(cudaGetLastError(), "ndtReportKernel launch");
    const double* r = fetch(kNdtReportValues);
    gn = unpackSystem(r, kSysValues);
    H_geo = unpackUpper(r + kSysValues);
    return true;
  }

private:
  /// Uploads d's target (NDT levels, points with their correspondence grid, normals, GICP
  /// covariances) into the resident buffers, replacing any earlier one.
  void loadTarget(const GpuTargetData& d) {
    levels_.resize(d.ndt ? d.ndt->size() : 0);
    corr_valid_ = false;
    if (d.ndt) {
      for (std::size_t li = 0; li < d.ndt->size(); ++li) {
        const NdtLevel& L = (*d.ndt)[li];
        CudaLevel& c = levels_[li];
        std::vector<double> md(3 * L.mean_d.size()), id(9 * L.icov.size());
        for (std::size_t g = 0; g < L.mean_d.size(); ++g)
          for (int r = 0; r < 3; ++r) md[3 * g + r] = L.mean_d[g](r);
        for (std::size_t g = 0; g < L.icov.size(); ++g)
          for (int r = 0; r < 3; ++r)
            for (int q = 0; q < 3; ++q) id[9 * g + 3 * r + q] = L.icov[g](r, q);
        c.means.upload(md, stream_);
        c.icov.upload(id, stream_);
        c.normals.upload(packNormals(L.normal), stream_);
        c.keys.upload(L.cell_table.keys, stream_);
        c.vals.upload(L.cell_table.values, stream_);
        c.start.upload(L.cell_start, stream_);
        c.vox.upload(L.cell_voxels, stream_);
        c.tkeys.upload(L.table.keys, stream_);
        c.tvals.upload(L.table.values, stream_);
        c.mask = L.cell_table.mask;
        c.tmask = L.table.mask;
        c.d1 = L.d1;
        c.d2 = L.d2;
        c.inv_res = static_cast<float>(1.0 / L.resolution);
      }
    }
    pts_host_ = nullptr;
    has_normals_ = has_covs_ = false;
    if (d.points && !d.points->empty()) {
      pts_host_ = d.points;
      tgt_.upload(*d.points, stream_);
      buildGrid(d.max_correspondence_distance_m);
      if (d.normals) {
        tgt_normal_.upload(packNormals(*d.normals), stream_);
        has_normals_ = true;
      }
      if (d.covs) {
        tgt_cov_.upload(packCovs(*d.covs), stream_);
        has_covs_ = true;
      }
    }
    check(cudaStreamSynchronize(stream_), "target upload");
  }

  CudaLevel& levelAt(int level) {
    if (level < 0 || static_cast<std::size_t>(level) >= levels_.size())
      throw InvalidInput("registration (cuda): NDT level out of range");
    return levels_[static_cast<std::size_t>(level)];
  }
  Reduce reduce() { return Reduce{partial_.ptr, counter_.ptr, mapped_ ? out_mapped_ : out_.ptr}; }
  /// Waits for the reduced record (nv doubles) in pinned memory (copied there unless mapped); every
  /// reducing launch has blocks_ blocks (the host-reduce diagnostics sum their records).
  const double* fetch(int nv) {
    if (host_reduce_) {  // diagnostics: the block records summed here in block order
      host_partial_.resize(blocks_ * static_cast<std::size_t>(nv));
      check(cudaMemcpyAsync(host_partial_.data(), partial_.ptr, host_partial_.size() * sizeof(double),
                            cudaMemcpyDeviceToHost, stream_),
            "cudaMemcpyAsync D2H");
      check(cudaStreamSynchronize(stream_), "evaluation");
      host_sum_.assign(static_cast<std::size_t>(nv), 0.0);
      for (std::size_t b = 0; b < blocks_; ++b)
        for (int k = 0; k < nv; ++k) host_sum_[static_cast<std::size_t>(k)] += host_partial_[b * nv + k];
      return host_sum_.data();
    }
    if (mapped_) {
      check(cudaStreamSynchronize(stream_), "evaluation");
      return host_out_.ptr;
    }
    check(cudaMemcpyAsync(host_out_.ptr, out_.ptr, static_cast<std::size_t>(nv) * sizeof(double),
                          cudaMemcpyDeviceToHost, stream_),
          "cudaMemcpyAsync D2H");
    check(cudaStreamSynchronize(stream_), "evaluation");
    return host_out_.ptr;
  }
  TargetGrid targetGrid(double max_dist) const {
    return TargetGrid{tgt_.ptr,
                      kern::VoxelTableView{gkeys_.ptr, gvals_.ptr, grid_mask_},
                      gstart_.ptr,
                      gpts_.ptr,
                      static_cast<float>(grid_cell_),
                      static_cast<float>(1.0 / grid_cell_),
                      static_cast<float>(max_dist * max_dist)};
  }
  void buildGrid(double cell) {
    const PointGrid G = buildPointGrid(*pts_host_, cell);
    grid_cell_ = cell;
    grid_mask_ = G.table.mask;
    gkeys_.upload(G.table.keys, stream_);
    gvals_.upload(G.table.values, stream_);
    gstart_.upload(G.start, stream_);
    gpts_.upload(G.points, stream_);
    // G is freed on return: the pageable copies are staged by then, but wait to be safe
    check(cudaStreamSynchronize(stream_), "grid upload");
  }

  cudaStream_t stream_ = nullptr;
  std::vector<CudaLevel> levels_;
  const std::vector<Eigen::Vector4f>* pts_host_ = nullptr;
  DevBuf<float4> tgt_, src_, tgt_normal_;
  DevBuf<float> tgt_cov_, src_cov_;
  bool has_normals_ = false, has_covs_ = false, src_cov_ready_ = false, corr_valid_ = false;
  DevBuf<int> gkeys_, gvals_, gstart_, gpts_, corr_;
  // device kNN grid of the source (covariances)
  DevBuf<unsigned long long> gkeys_knn_;
  DevBuf<int> gcount_knn_, gstart_knn_, slot_of_, fallback_;
  DevBuf<kern::GridPoint> gpts_knn_;
  // reduction
  DevBuf<double> partial_, out_;
  DevBuf<unsigned> counter_;
  PinnedBuf<double> host_out_;
  bool mapped_ = false, double_ = true, host_reduce_ = false;
  std::vector<double> host_partial_, host_sum_;
  double* out_mapped_ = nullptr;  // device address of host_out_ when mapped_
  PinnedBuf<float4> staging_;
  double grid_cell_ = 0.0;
  unsigned grid_mask_ = 0;
  std::size_t n_ = 0, blocks_ = 0;
};
}  // namespace

std::shared_ptr<GpuTarget> makeCudaTarget(const GpuTargetData& data) { return std::make_shared<CudaTarget>(data); }

}  // namespace vdbloc::reg
