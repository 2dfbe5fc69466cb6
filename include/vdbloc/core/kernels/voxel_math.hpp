/// @file voxel_math.hpp
/// @brief Per-point range test, voxel keys and per-voxel reduction of the scan preprocessing,
/// shared verbatim by the CPU emulation in the tests and the CUDA path (kernels/preprocess.cu).
/// Each function reproduces one step of the CPU reference `voxelDownsample(rangeFilter(...))`
/// (host/core/filters.cpp) bit for bit; tests/test_preprocess.cpp holds them to it on the CPU.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>

#include "vdbloc/core/hostdev.hpp"

namespace vdbloc::kern {

/// True when v is neither NaN nor +-Inf.
VDBLOC_HOSTDEV VDBLOC_INLINE bool isFiniteF(float v) {
#if defined(__CUDA_ARCH__)
  return isfinite(v);
#else
  return std::isfinite(v);
#endif
}

/// floor and sqrt in double (IEEE: the same result on the host and the device).
VDBLOC_HOSTDEV VDBLOC_INLINE double floorD(double v) {
#if defined(__CUDA_ARCH__)
  return floor(v);
#else
  return std::floor(v);
#endif
}
VDBLOC_HOSTDEV VDBLOC_INLINE double sqrtD(double v) {
#if defined(__CUDA_ARCH__)
  return __dsqrt_rn(v);
#else
  return std::sqrt(v);
#endif
}

/// a * b and a + b in double, rounded once each: never contracted into an FMA (nvcc contracts
/// a * b + c by default; the CPU reference is built without FMA contraction).
VDBLOC_HOSTDEV VDBLOC_INLINE double mulRn(double a, double b) {
#if defined(__CUDA_ARCH__)
  return __dmul_rn(a, b);
#else
  return a * b;
#endif
}
VDBLOC_HOSTDEV VDBLOC_INLINE double addRn(double a, double b) {
#if defined(__CUDA_ARCH__)
  return __dadd_rn(a, b);
#else
  return a + b;
#endif
}

/// rangeFilter's test: finite x, y, z and lo2 <= |p|^2 <= hi2, with |p|^2 = (x^2 + y^2) + z^2 in
/// double (each square of a float is exact in double, so only the two additions round, in
/// Eigen's order).
VDBLOC_HOSTDEV VDBLOC_INLINE bool keepInRange(float x, float y, float z, double lo2, double hi2) {
  if (!(isFiniteF(x) && isFiniteF(y) && isFiniteF(z))) return false;
  const double dx = x, dy = y, dz = z;
  const double r2 = addRn(addRn(mulRn(dx, dx), mulRn(dy, dy)), mulRn(dz, dz));
  return r2 >= lo2 && r2 <= hi2;
}

/// voxelDownsample's voxel index of one coordinate: floor(v * (1 / leaf)) in double.
VDBLOC_HOSTDEV VDBLOC_INLINE std::int64_t voxelIndex(float v, double inv_leaf) {
  return static_cast<std::int64_t>(floorD(mulRn(static_cast<double>(v), inv_leaf)));
}

/// Packing of three voxel indices into one 64-bit sort key: (x + offset) in the high bits, then
/// y, then z, `bits` bits each, so numeric key order is voxelDownsample's (x, y, z) order.
/// `sentinel` (bit 3*bits set) is above every valid key: it marks dropped points, which sort last.
struct VoxelKeyLayout {
  std::int64_t offset = 0;  ///< added to each index (makes it non-negative)
  int bits = 0;             ///< bits per axis
  VDBLOC_HOSTDEV std::uint64_t sentinel() const { return std::uint64_t(1) << (3 * bits); }
  VDBLOC_HOSTDEV int sortBits() const { return 3 * bits + 1; }  ///< key bits a radix sort must look at
};

/// The layout for points of a range-filtered scan (|p| <= max_range_m) at voxel edge leaf_m.
/// Returns false when the range is not finite or three axes plus the sentinel bit do not fit in
/// 64 bits (the GPU path then runs the CPU reference instead).
inline bool voxelKeyLayoutFor(double max_range_m, double leaf_m, VoxelKeyLayout* out) {
  if (!(max_range_m >= 0.0) || !(leaf_m > 0.0)) return false;
  const double bound = std::floor(max_range_m * (1.0 / leaf_m));
  if (!(bound < double(1 << 20))) return false;  // 3 * 21 + 1 bits at most (catches Inf and NaN)
  // |index| <= bound + 1 for every point that passes the range test (one more for rounding).
  const std::int64_t off = static_cast<std::int64_t>(bound) + 2;
  const std::uint64_t span = std::uint64_t(2 * off);
  int b = 0;
  while ((span >> b) != 0) ++b;
  if (3 * b + 1 > 64) return false;
  out->offset = off;
  out->bits = b;
  return true;
}

/// The packed key of voxel (cx, cy, cz), or false when an index falls outside the layout.
VDBLOC_HOSTDEV VDBLOC_INLINE bool packVoxelKey(std::int64_t cx, std::int64_t cy, std::int64_t cz, const VoxelKeyLayout& L,
                                              std::uint64_t* key) {
  const std::uint64_t lim = std::uint64_t(1) << L.bits;
  const std::uint64_t ux = std::uint64_t(cx + L.offset), uy = std::uint64_t(cy + L.offset), uz = std::uint64_t(cz + L.offset);
  if (cx + L.offset < 0 || cy + L.offset < 0 || cz + L.offset < 0 || ux >= lim || uy >= lim || uz >= lim) return false;
  *key = (ux << (2 * L.bits)) | (uy << L.bits) | uz;
  return true;
}

/// Per-point attributes of the input (nullptr when absent). Points and normals are float4.
struct VoxelRunSource {
  const float* xyzw = nullptr;
  const float* intensity = nullptr;
  const float* time_offset = nullptr;
  const float* normals = nullptr;
  const std::uint16_t* ring = nullptr;
};
/// Per-voxel outputs (nullptr when the attribute is absent).
struct VoxelRunSink {
  float* xyzw = nullptr;
  float* intensity = nullptr;
  float* time_offset = nullptr;
  float* normals = nullptr;
  std::uint16_t* ring = nullptr;
};

#if defined(__CUDA_ARCH__)
#define VDBLOC_VOXEL_UNROLL _Pragma("unroll")
#else
#define VDBLOC_VOXEL_UNROLL
#endif

/// Points per batch of reduceVoxelRun: the batch's loads are issued together (memory-level
/// parallelism for one GPU thread walking a long run), the sums still add one point after the other.
constexpr std::uint32_t kVoxelRunBatch = 16;

/// Output point j from the points order[b..e) of one voxel (input indices ascending): centroid,
/// mean intensity and time offset (double sums in input order, like voxelDownsample), normal sum
/// re-normalised (zero when it cancels), ring of the first point.
VDBLOC_HOSTDEV VDBLOC_INLINE void reduceVoxelRun(const VoxelRunSource& in, const std::uint32_t* order, std::uint32_t b,
                                                 std::uint32_t e, const VoxelRunSink& out, std::uint32_t j) {
  constexpr std::uint32_t B = kVoxelRunBatch;
  double sx = 0, sy = 0, sz = 0, si = 0, st = 0, nx = 0, ny = 0, nz = 0;
  for (std::uint32_t k0 = b; k0 < e; k0 += B) {
    const std::uint32_t m = e - k0 < B ? e - k0 : B;  // points in this batch (1..B)
    std::uint32_t id[B];
    float px[B], py[B], pz[B];
    // Loads first (past the run's end: the last point again, never used), then the sums in order.
    VDBLOC_VOXEL_UNROLL
    for (std::uint32_t t = 0; t < B; ++t) id[t] = order[k0 + (t < m ? t : m - 1)];
    VDBLOC_VOXEL_UNROLL
    for (std::uint32_t t = 0; t < B; ++t) {
      const float* p = in.xyzw + 4 * std::size_t(id[t]);
#if defined(__CUDA_ARCH__)
      const float4 q = *reinterpret_cast<const float4*>(p);
      px[t] = q.x, py[t] = q.y, pz[t] = q.z;
#else
      px[t] = p[0], py[t] = p[1], pz[t] = p[2];
#endif
    }
    VDBLOC_VOXEL_UNROLL
    for (std::uint32_t t = 0; t < B; ++t) {
      if (t < m) {
        sx = addRn(sx, double(px[t]));
        sy = addRn(sy, double(py[t]));
        sz = addRn(sz, double(pz[t]));
      }
    }
    if (in.intensity) {
      float v[B];
      VDBLOC_VOXEL_UNROLL
      for (std::uint32_t t = 0; t < B; ++t) v[t] = in.intensity[id[t]];
      VDBLOC_VOXEL_UNROLL
      for (std::uint32_t t = 0; t < B; ++t)
        if (t < m) si = addRn(si, double(v[t]));
    }
    if (in.time_offset) {
      float v[B];
      VDBLOC_VOXEL_UNROLL
      for (std::uint32_t t = 0; t < B; ++t) v[t] = in.time_offset[id[t]];
      VDBLOC_VOXEL_UNROLL
      for (std::uint32_t t = 0; t < B; ++t)
        if (t < m) st = addRn(st, double(v[t]));
    }
    if (in.normals) {
      VDBLOC_VOXEL_UNROLL
      for (std::uint32_t t = 0; t < B; ++t) {
        const float* q = in.normals + 4 * std::size_t(id[t]);
        px[t] = q[0], py[t] = q[1], pz[t] = q[2];
      }
      VDBLOC_VOXEL_UNROLL
      for (std::uint32_t t = 0; t < B; ++t) {
        if (t < m) {
          nx = addRn(nx, double(px[t]));
          ny = addRn(ny, double(py[t]));
          nz = addRn(nz, double(pz[t]));
        }
      }
    }
  }
  const double cnt = double(e - b);
  float* o = out.xyzw + 4 * std::size_t(j);
  o[0] = float(sx / cnt);
  o[1] = float(sy / cnt);
  o[2] = float(sz / cnt);
  o[3] = 1.f;
  if (out.intensity) out.intensity[j] = float(si / cnt);
  if (out.time_offset) out.time_offset[j] = float(st / cnt);
  if (out.normals) {
    const double nn = sqrtD(addRn(addRn(mulRn(nx, nx), mulRn(ny, ny)), mulRn(nz, nz)));
    float* q = out.normals + 4 * std::size_t(j);
    if (nn > 1e-12) {
      q[0] = float(nx / nn);
      q[1] = float(ny / nn);
      q[2] = float(nz / nn);
    } else {
      q[0] = q[1] = q[2] = 0.f;
    }
    q[3] = 0.f;
  }
  if (out.ring) out.ring[j] = in.ring[order[b]];
}

}  // namespace vdbloc::kern
