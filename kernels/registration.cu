// CUDA hot paths of the registration module: NDT scoring with a block reduction (one launch +
// one small copy per evaluation, target resident) and exact nearest-neighbour correspondences in
// a voxel grid. The per-point math is kern::ndtAccumulateVoxel / kern::ndtPointToSystem
// (include/vdbloc/registration/kernels/registration_math.hpp), the same code as the CPU path, in
// float. Parity: tests/gpu/test_registration_cuda.cpp.
#include <cuda_runtime.h>

#include <algorithm>
#include <string>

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

constexpr int kBlock = 128;
constexpr int kRecord = 32;  // H upper triangle (21), b (6), e, inliers, padding

struct Rigid {
  float m[12];
};

// ---- per-thread pieces shared by the kernels -----------------------------------------------

/// One thread's source point p, the pose (R, t) and the transformed point q = R p + t.
struct ThreadPoint {
  Eigen::Vector3f p, t, q;
  Eigen::Matrix3f R;
  __device__ ThreadPoint(const float4* src, int i, const Rigid& T) {
    const float4 s = src[i];
    p = Eigen::Vector3f(s.x, s.y, s.z);
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) R(r, c) = T.m[r * 4 + c];
      t(r) = T.m[r * 4 + 3];
    }
    q = R * p + t;
  }
};

/// Per-thread record of NV floats, zeroed (threads past the end contribute nothing).
template <int NV>
struct Record {
  float v[NV];
  __device__ Record() {
#pragma unroll
    for (int k = 0; k < NV; ++k) v[k] = 0.f;
  }
};

/// Record layout of one point's system: H upper triangle (21), b (6), then per-kernel extras.
__device__ inline void packSystem(const kern::LinearSystem<float>& sys, float* v) {
  int u = 0;
  for (int r = 0; r < 6; ++r)
    for (int c = r; c < 6; ++c) v[u++] = sys.H(r, c);
  for (int r = 0; r < 6; ++r) v[21 + r] = sys.b(r);
}

/// Block tree reduction of NV values per thread (kBlock threads) into one kRecord-float record
/// per block (unused tail zeroed); the host sums the records in double (sumPartials).
template <int NV>
__device__ inline void blockReduceToRecord(float (*sh)[kBlock], const float* v, float* partial) {
  static_assert(NV <= kRecord, "record too small");
  const int lid = threadIdx.x;
#pragma unroll
  for (int k = 0; k < NV; ++k) sh[k][lid] = v[k];
  __syncthreads();
  for (int stride = kBlock / 2; stride > 0; stride >>= 1) {
    if (lid < stride)
      for (int k = 0; k < NV; ++k) sh[k][lid] += sh[k][lid + stride];
    __syncthreads();
  }
  if (lid < NV) partial[blockIdx.x * kRecord + lid] = sh[lid][0];
  if (lid >= NV && lid < kRecord) partial[blockIdx.x * kRecord + lid] = 0.f;
}

/// Exact nearest target point within sqrt(max_d2) of q in the 27 grid cells around it (cell edge
/// >= the correspondence distance); ties go to the lower index, as on the CPU. -1 if none.
__device__ inline int gridNearest(float qx, float qy, float qz, const float4* tgt, const kern::VoxelTableView& cells,
                                  const int* start, const int* pts, float inv_cell, float max_d2) {
  int ci, cj, ck;
  kern::voxelCoord(qx, qy, qz, inv_cell, ci, cj, ck);
  float best = max_d2;
  int best_i = -1;
  for (int dx = -1; dx <= 1; ++dx)
    for (int dy = -1; dy <= 1; ++dy)
      for (int dz = -1; dz <= 1; ++dz) {
        const int cell = kern::voxelLookup(cells, ci + dx, cj + dy, ck + dz);
        if (cell < 0) continue;
        for (int k = start[cell]; k < start[cell + 1]; ++k) {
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

// ---- NDT -----------------------------------------------------------------------------------

struct NdtArgs {
  const float4* src;
  int n;
  Rigid T;
  const float4* means;
  const float4* icov;
  kern::VoxelTableView cells;
  const int* start;
  const int* vox;
  float d1, d2, inv_res;
  int want_hessian;
  float* partial;
};

__global__ void ndtKernel(NdtArgs a) {
  constexpr int NV = 29;  // H (21), b (6), e, inliers
  __shared__ float sh[NV][kBlock];
  const int i = blockIdx.x * kBlock + threadIdx.x;
  Record<NV> rec;
  float* v = rec.v;
  if (i < a.n) {
    const ThreadPoint tp(a.src, i, a.T);
    const Eigen::Vector3f& p = tp.p;
    const Eigen::Matrix3f& R = tp.R;
    const Eigen::Vector3f& q = tp.q;
    int ci, cj, ck;
    kern::voxelCoord(q.x(), q.y(), q.z(), a.inv_res, ci, cj, ck);
    const int cell = kern::voxelLookup(a.cells, ci, cj, ck);
    if (cell >= 0) {
      Eigen::Vector3f g3 = Eigen::Vector3f::Zero();
      Eigen::Matrix3f M3 = Eigen::Matrix3f::Zero();
      float e = 0.f, r2 = 0.f, r2e = 0.f;
      bool hit = false, contributed = false;
      for (int k = a.start[cell]; k < a.start[cell + 1]; ++k) {
        const int g = a.vox[k];
        hit = true;
        const float4 mu = a.means[g];
        const float4 s0 = a.icov[3 * g], s1 = a.icov[3 * g + 1], s2 = a.icov[3 * g + 2];
        Eigen::Matrix3f S;
        S << s0.x, s0.y, s0.z, s1.x, s1.y, s1.z, s2.x, s2.y, s2.z;
        contributed |= kern::ndtAccumulateVoxel<float>(q, Eigen::Vector3f(mu.x, mu.y, mu.z), S, a.d1, a.d2, e, g3, M3,
                                                        r2, r2e);
      }
      v[27] = e;
      v[28] = hit ? 1.f : 0.f;
      if (contributed) {
        kern::LinearSystem<float> sys;
        kern::ndtPointToSystem<float>(R, p, g3, M3, a.want_hessian != 0, sys);
        packSystem(sys, v);
      }
    }
  }
  blockReduceToRecord<NV>(sh, v, a.partial);
}

// ---- correspondences -------------------------------------------------------------------------

struct CorrArgs {
  const float4* src;
  int n;
  Rigid T;
  const float4* tgt;
  kern::VoxelTableView cells;
  const int* start;
  const int* pts;
  float inv_cell, max_d2;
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
  a.corr[i] = gridNearest(qx, qy, qz, a.tgt, a.cells, a.start, a.pts, a.inv_cell, a.max_d2);
}

// ---- fused ICP / point-to-plane / GICP -----------------------------------------------------

struct IcpArgs {
  const float4* src;
  const float* src_cov;  // 6 per point (xx xy xz yy yz zz), GICP
  int n;
  Rigid T;
  const float4* tgt;
  const float4* tgt_normal;  // point-to-plane
  const float* tgt_cov;      // 6 per point, GICP
  kern::VoxelTableView cells;
  const int* start;
  const int* pts;
  float inv_cell, max_d2, scale;
  int mode, robust;
  int* corr;
  float* partial;
};

__device__ inline Eigen::Matrix3f unpackCov(const float* c) {
  Eigen::Matrix3f C;
  C << c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5];
  return C;
}

// Fused: nearest neighbour (as corrKernel) + ICP / point-to-plane / GICP factor (kern::, the CPU
// code in float) + block reduction (31 values per 128 points).
__global__ void icpKernel(IcpArgs a) {
  constexpr int NV = 31;  // H (21), b (6), e, inliers, r2, r2_euclid
  __shared__ float sh[NV][kBlock];
  const int i = blockIdx.x * kBlock + threadIdx.x;
  Record<NV> rec;
  float* v = rec.v;
  if (i < a.n) {
    const ThreadPoint tp(a.src, i, a.T);
    const Eigen::Vector3f& p = tp.p;
    const Eigen::Matrix3f& R = tp.R;
    const Eigen::Vector3f& t = tp.t;
    const Eigen::Vector3f& q = tp.q;
    const int best_i = gridNearest(q.x(), q.y(), q.z(), a.tgt, a.cells, a.start, a.pts, a.inv_cell, a.max_d2);
    a.corr[i] = best_i;
    if (best_i >= 0) {
      const float4 tq = a.tgt[best_i];
      const Eigen::Vector3f target(tq.x, tq.y, tq.z);
      kern::LinearSystem<float> sys;
      if (a.mode == 0) {
        kern::linearizePointToPoint<float>(R, t, p, target, a.robust, a.scale, sys);
      } else if (a.mode == 1) {
        const float4 nn = a.tgt_normal[best_i];
        kern::linearizePointToPlane<float>(R, t, p, target, Eigen::Vector3f(nn.x, nn.y, nn.z), a.robust, a.scale, sys);
      } else {
        kern::linearizeGicp<float>(R, t, p, unpackCov(a.src_cov + 6 * i), target, unpackCov(a.tgt_cov + 6 * best_i),
                                   a.robust, a.scale, sys);
      }
      packSystem(sys, v);
      v[27] = sys.e;
      v[28] = 1.f;
      v[29] = sys.r2;
      v[30] = sys.r2_euclid;
    }
  }
  blockReduceToRecord<NV>(sh, v, a.partial);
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

/// A device allocation freed on destruction.
template <typename T>
struct DevBuf {
  T* ptr = nullptr;
  std::size_t count = 0;
  DevBuf() = default;
  DevBuf(const DevBuf&) = delete;
  DevBuf& operator=(const DevBuf&) = delete;
  DevBuf(DevBuf&& o) noexcept : ptr(o.ptr), count(o.count) { o.ptr = nullptr; }
  DevBuf& operator=(DevBuf&& o) noexcept {
    std::swap(ptr, o.ptr);
    std::swap(count, o.count);
    return *this;
  }
  ~DevBuf() {
    if (ptr) cudaFree(ptr);
  }
  void alloc(std::size_t n) {
    if (n <= count && ptr) return;
    if (ptr) cudaFree(ptr);
    ptr = nullptr;
    check(cudaMalloc(&ptr, std::max<std::size_t>(1, n) * sizeof(T)), "cudaMalloc");
    count = n;
  }
  template <typename U>
  void upload(const std::vector<U>& v) {
    static_assert(sizeof(U) % sizeof(T) == 0 || sizeof(T) % sizeof(U) == 0, "element size");
    const std::size_t bytes = v.size() * sizeof(U);
    alloc((bytes + sizeof(T) - 1) / sizeof(T));
    if (bytes) check(cudaMemcpy(ptr, v.data(), bytes, cudaMemcpyHostToDevice), "cudaMemcpy H2D");
  }
};

struct CudaLevel {
  DevBuf<float4> means, icov;
  DevBuf<int> keys, vals, start, vox;
  unsigned mask = 0;
  float d1 = 0, d2 = 0, inv_res = 1;
};

Rigid toRigid(const Pose3& T) {
  Rigid r;
  rigidRows(T, r.m);
  return r;
}

class CudaTarget final : public GpuTarget {
public:
  explicit CudaTarget(const GpuTargetData& d) {
    int n = 0;
    check(cudaGetDeviceCount(&n), "cudaGetDeviceCount");
    if (n == 0) throw BackendUnavailable("registration (cuda): no CUDA device");
    if (d.ndt) {
      for (const NdtLevel& L : *d.ndt) {
        CudaLevel c;
        c.means.upload(L.means);
        c.icov.upload(L.icov_rows);
        c.keys.upload(L.cell_table.keys);
        c.vals.upload(L.cell_table.values);
        c.start.upload(L.cell_start);
        c.vox.upload(L.cell_voxels);
        c.mask = L.cell_table.mask;
        c.d1 = static_cast<float>(L.d1);
        c.d2 = static_cast<float>(L.d2);
        c.inv_res = static_cast<float>(1.0 / L.resolution);
        levels_.push_back(std::move(c));
      }
    }
    if (d.points && !d.points->empty()) {
      pts_host_ = d.points;
      tgt_.upload(*d.points);
      buildGrid(d.max_correspondence_distance_m);
      if (d.normals) {
        std::vector<Eigen::Vector4f> nn(d.normals->size());
        for (std::size_t i = 0; i < nn.size(); ++i) nn[i] << (*d.normals)[i].cast<float>(), 0.f;
        tgt_normal_.upload(nn);
        has_normals_ = true;
      }
      if (d.covs) {
        tgt_cov_.upload(packCovs(*d.covs));
        has_covs_ = true;
      }
    }
  }
  Backend backend() const override { return Backend::Cuda; }
  bool hasFusedLinearize() const override { return true; }
  void setSourceCovariances(const std::vector<Eigen::Matrix3d>& c) override { src_cov_.upload(packCovs(c)); }

  kern::LinearSystem<double> icpLinearize(int mode, const Pose3& T, double max_dist, int robust, double scale,
                                          std::vector<int>& corr) override {
    if (!pts_host_) throw InvalidInput("registration (cuda): no target points");
    if (mode == 1 && !has_normals_) throw InvalidInput("registration (cuda): point-to-plane without target normals");
    if (mode == 2 && (!has_covs_ || src_cov_.count < 6 * n_))
      throw InvalidInput("registration (cuda): GICP without covariances");
    if (max_dist != grid_cell_) buildGrid(max_dist);
    corr.resize(n_);
    if (n_ == 0) return {};
    IcpArgs a{src_.ptr, src_cov_.ptr, static_cast<int>(n_), toRigid(T), tgt_.ptr, tgt_normal_.ptr, tgt_cov_.ptr,
              kern::VoxelTableView{gkeys_.ptr, gvals_.ptr, grid_mask_}, gstart_.ptr, gpts_.ptr,
              static_cast<float>(1.0 / grid_cell_), static_cast<float>(max_dist * max_dist),
              static_cast<float>(scale), mode, robust, corr_.ptr, partial_.ptr};
    icpKernel<<<static_cast<unsigned>(blocks_), kBlock>>>(a);
    check(cudaGetLastError(), "icpKernel launch");
    check(cudaMemcpy(host_partial_.data(), partial_.ptr, blocks_ * kRecord * sizeof(float), cudaMemcpyDeviceToHost),
          "cudaMemcpy D2H");
    check(cudaMemcpy(corr.data(), corr_.ptr, n_ * sizeof(int), cudaMemcpyDeviceToHost), "cudaMemcpy D2H");
    return sumPartials(host_partial_, blocks_);
  }

  void setSource(const std::vector<Eigen::Vector4f>& src) override {
    n_ = src.size();
    src_.upload(src);
    corr_.alloc(n_);
    blocks_ = (n_ + kBlock - 1) / kBlock;
    partial_.alloc(blocks_ * kRecord);
    host_partial_.resize(blocks_ * kRecord);
  }

  void correspondences(const Pose3& T, double max_dist, std::vector<int>& corr) override {
    if (!pts_host_) throw InvalidInput("registration (cuda): no target points for correspondences");
    if (max_dist != grid_cell_) buildGrid(max_dist);
    CorrArgs a{src_.ptr, static_cast<int>(n_), toRigid(T), tgt_.ptr,
               kern::VoxelTableView{gkeys_.ptr, gvals_.ptr, grid_mask_}, gstart_.ptr, gpts_.ptr,
               static_cast<float>(1.0 / grid_cell_), static_cast<float>(max_dist * max_dist), corr_.ptr};
    corr.resize(n_);
    if (n_ == 0) return;
    corrKernel<<<static_cast<unsigned>((n_ + 255) / 256), 256>>>(a);
    check(cudaGetLastError(), "corrKernel launch");
    check(cudaMemcpy(corr.data(), corr_.ptr, n_ * sizeof(int), cudaMemcpyDeviceToHost), "cudaMemcpy D2H");
  }

  kern::LinearSystem<double> ndtLinearize(int level, const Pose3& T, bool hessian) override {
    if (level < 0 || static_cast<std::size_t>(level) >= levels_.size())
      throw InvalidInput("registration (cuda): NDT level out of range");
    CudaLevel& L = levels_[static_cast<std::size_t>(level)];
    if (n_ == 0) return {};
    NdtArgs a{src_.ptr, static_cast<int>(n_), toRigid(T), L.means.ptr, L.icov.ptr,
              kern::VoxelTableView{L.keys.ptr, L.vals.ptr, L.mask}, L.start.ptr, L.vox.ptr, L.d1, L.d2, L.inv_res,
              hessian ? 1 : 0, partial_.ptr};
    ndtKernel<<<static_cast<unsigned>(blocks_), kBlock>>>(a);
    check(cudaGetLastError(), "ndtKernel launch");
    check(cudaMemcpy(host_partial_.data(), partial_.ptr, blocks_ * kRecord * sizeof(float), cudaMemcpyDeviceToHost),
          "cudaMemcpy D2H");
    return sumPartials(host_partial_, blocks_);
  }

private:
  void buildGrid(double cell) {
    const PointGrid G = buildPointGrid(*pts_host_, cell);
    grid_cell_ = cell;
    grid_mask_ = G.table.mask;
    gkeys_.upload(G.table.keys);
    gvals_.upload(G.table.values);
    gstart_.upload(G.start);
    gpts_.upload(G.points);
  }

  std::vector<CudaLevel> levels_;
  const std::vector<Eigen::Vector4f>* pts_host_ = nullptr;
  DevBuf<float4> tgt_, src_, tgt_normal_;
  DevBuf<float> tgt_cov_, src_cov_;
  bool has_normals_ = false, has_covs_ = false;
  DevBuf<int> gkeys_, gvals_, gstart_, gpts_, corr_;
  DevBuf<float> partial_;
  std::vector<float> host_partial_;
  double grid_cell_ = 0.0;
  unsigned grid_mask_ = 0;
  std::size_t n_ = 0, blocks_ = 0;
};
}  // namespace

std::shared_ptr<GpuTarget> makeCudaTarget(const GpuTargetData& data) { return std::make_shared<CudaTarget>(data); }

}  // namespace vdbloc::reg
