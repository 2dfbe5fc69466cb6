// CUDA scan preprocessing: range filter + voxel downsampling with the semantics of the CPU
// reference voxelDownsample(rangeFilter(...)) (host/core/filters.cpp), per-point math shared with
// it through vdbloc/core/kernels/voxel_math.hpp.
//
// One stream, buffers kept across scans (grow-only). Per scan:
//   1. staging copy into pinned memory, chunked so that the memcpy of one chunk overlaps the DMA of
//      the previous one; async upload of points (+ attributes);
//   2. keysKernel: range test, 64-bit packed voxel key (dropped points get the sentinel key, which
//      sorts last), index i as value;
//   3. cub::DeviceRadixSort::SortPairs (stable: ties keep the input order, as the CPU's LSD sort);
//   4. headsKernel + cub::DeviceSelect::Flagged: the first sorted position of each voxel run;
//   5. one small download (run count, error flags) and a sync;
//   6. reduceKernel: one thread per voxel, double sums in input order (kern::reduceVoxelRun);
//   7. async download into pinned memory, sync, copy into the output cloud.
// Range filter only (voxel <= 0): flags -> DeviceSelect::Flagged of the kept indices, download,
// PointCloud::select on the host (keeps every attribute exactly).
#include <cuda_runtime.h>

#include <cub/device/device_radix_sort.cuh>
#include <cub/device/device_select.cuh>

#include <algorithm>
#include <climits>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

#include "cuda/preprocess_cuda.hpp"
#include "cuda_buffers.cuh"
#include "vdbloc/core/errors.hpp"

namespace vdbloc::cuda {

namespace {

void check(cudaError_t e, const char* what) {
  if (e != cudaSuccess) throw std::runtime_error(std::string("cuda (preprocess): ") + what + ": " + cudaGetErrorString(e));
}

template <typename T>
using DevBuf = cudabuf::DeviceBuffer<T, check>;  // reserve(): 25 % headroom, scans vary in size
using PinBuf = cudabuf::PinnedBuffer<unsigned char, check>;

/// Scalars the host reads back after the run search (one download).
struct Status {
  unsigned int bad_w;     ///< lowest input index of a kept point with w != 1 (UINT_MAX: none)
  unsigned int outside;   ///< 1: a kept point's voxel index fell outside the key layout
  unsigned int num_valid; ///< kept points (sorted positions [0, num_valid) hold valid keys)
  int num_selected;       ///< voxel runs (downsampling) or kept points (range filter only)
};

constexpr unsigned kBlock = 256;
unsigned blocksFor(std::size_t n) { return static_cast<unsigned>((n + kBlock - 1) / kBlock); }
std::size_t align256(std::size_t b) { return (b + 255) & ~std::size_t(255); }

__global__ void keysKernel(const float4* __restrict__ pts, unsigned n, double lo2, double hi2, double inv_leaf,
                           kern::VoxelKeyLayout layout, bool downsample, std::uint64_t* __restrict__ keys,
                           std::uint32_t* __restrict__ idx, std::uint8_t* __restrict__ flag, Status* st) {
  const unsigned i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= n) return;
  const float4 p = pts[i];
  const bool keep = kern::keepInRange(p.x, p.y, p.z, lo2, hi2);
  idx[i] = i;
  if (!downsample) {
    flag[i] = keep ? 1 : 0;
    return;
  }
  std::uint64_t key = layout.sentinel();
  if (keep) {
    if (p.w != 1.f) atomicMin(&st->bad_w, i);
    std::uint64_t k = 0;
    if (kern::packVoxelKey(kern::voxelIndex(p.x, inv_leaf), kern::voxelIndex(p.y, inv_leaf), kern::voxelIndex(p.z, inv_leaf),
                           layout, &k))
      key = k;
    else
      st->outside = 1;
  }
  keys[i] = key;
}

__global__ void headsKernel(const std::uint64_t* __restrict__ keys, unsigned n, std::uint64_t sentinel,
                            std::uint8_t* __restrict__ flag, Status* st) {
  const unsigned k = blockIdx.x * blockDim.x + threadIdx.x;
  if (k >= n) return;
  const std::uint64_t key = keys[k];
  const bool valid = key != sentinel;
  flag[k] = (valid && (k == 0 || keys[k - 1] != key)) ? 1 : 0;
  if (valid && (k + 1 == n || keys[k + 1] == sentinel)) st->num_valid = k + 1;
}

__global__ void reduceKernel(kern::VoxelRunSource src, const std::uint32_t* __restrict__ order,
                             const std::uint32_t* __restrict__ starts, unsigned runs, const Status* st,
                             kern::VoxelRunSink sink) {
  const unsigned j = blockIdx.x * blockDim.x + threadIdx.x;
  if (j >= runs) return;
  const std::uint32_t b = starts[j];
  const std::uint32_t e = j + 1 < runs ? starts[j + 1] : st->num_valid;
  kern::reduceVoxelRun(src, order, b, e, sink, j);
}

}  // namespace

struct ScanPreprocessorCuda::Impl {
  cudaStream_t stream = nullptr;
  DevBuf<float4> pts, nrm, out_pts, out_nrm;
  DevBuf<float> inten, toff, out_inten, out_toff;
  DevBuf<std::uint16_t> ring, out_ring;
  DevBuf<std::uint64_t> keys, keys_sorted;
  DevBuf<std::uint32_t> idx, idx_sorted, starts;
  DevBuf<std::uint8_t> flag;
  DevBuf<unsigned char> temp;
  DevBuf<Status> status;
  PinBuf up, down;
  Status* h_status = nullptr;

  Impl() {
    check(cudaStreamCreateWithFlags(&stream, cudaStreamNonBlocking), "cudaStreamCreate");
    status.reserve(1);
    check(cudaMallocHost(&h_status, sizeof(Status)), "cudaMallocHost");
  }
  ~Impl() {
    if (stream) cudaStreamSynchronize(stream);
    if (h_status) cudaFreeHost(h_status);
    if (stream) cudaStreamDestroy(stream);
  }

  /// Chunked staging: the memcpy of chunk k + 1 runs while chunk k is in flight.
  void upload(void* dev, const void* host, std::size_t bytes, unsigned char* pinned) {
    constexpr std::size_t kChunk = 256 * 1024;
    auto* d = static_cast<unsigned char*>(dev);
    const auto* h = static_cast<const unsigned char*>(host);
    for (std::size_t off = 0; off < bytes; off += kChunk) {
      const std::size_t len = std::min(kChunk, bytes - off);
      std::memcpy(pinned + off, h + off, len);
      check(cudaMemcpyAsync(d + off, pinned + off, len, cudaMemcpyHostToDevice, stream), "cudaMemcpyAsync H2D");
    }
  }

  void sync() { check(cudaStreamSynchronize(stream), "cudaStreamSynchronize"); }

  bool run(const PointCloud& scan, const PreprocessParams& p, PointCloud& result) {
    const std::size_t n = scan.size();
    PointCloud out;
    out.stamp = scan.stamp;
    out.frame_id = scan.frame_id;
    if (n == 0) {
      result = std::move(out);
      return true;
    }
    const unsigned un = static_cast<unsigned>(n);
    const bool ds = p.downsample;
    const bool has_i = ds && scan.hasIntensity(), has_t = ds && scan.hasTimeOffset(), has_n = ds && scan.hasNormals(),
               has_r = ds && scan.hasRing();

    // 1. upload (attributes only when they are reduced on the device)
    pts.reserve(n);
    keys.reserve(n);
    idx.reserve(n);
    flag.reserve(n);
    std::size_t up_bytes = align256(n * sizeof(float4));
    if (has_i) up_bytes += align256(n * sizeof(float));
    if (has_t) up_bytes += align256(n * sizeof(float));
    if (has_n) up_bytes += align256(n * sizeof(float4));
    if (has_r) up_bytes += align256(n * sizeof(std::uint16_t));
    up.reserve(up_bytes);
    std::size_t off = 0;
    upload(pts.ptr, scan.points.data(), n * sizeof(float4), up.ptr + off);
    off += align256(n * sizeof(float4));
    if (has_i) {
      inten.reserve(n);
      upload(inten.ptr, scan.intensity.data(), n * sizeof(float), up.ptr + off);
      off += align256(n * sizeof(float));
    }
    if (has_t) {
      toff.reserve(n);
      upload(toff.ptr, scan.time_offset.data(), n * sizeof(float), up.ptr + off);
      off += align256(n * sizeof(float));
    }
    if (has_n) {
      nrm.reserve(n);
      upload(nrm.ptr, scan.normals.data(), n * sizeof(float4), up.ptr + off);
      off += align256(n * sizeof(float4));
    }
    if (has_r) {
      ring.reserve(n);
      upload(ring.ptr, scan.ring.data(), n * sizeof(std::uint16_t), up.ptr + off);
    }
    Status init{UINT_MAX, 0u, 0u, 0};
    *h_status = init;
    check(cudaMemcpyAsync(status.ptr, h_status, sizeof(Status), cudaMemcpyHostToDevice, stream), "cudaMemcpyAsync status");

    // 2. keys (or flags)
    keysKernel<<<blocksFor(n), kBlock, 0, stream>>>(pts.ptr, un, p.lo2, p.hi2, p.inv_leaf, p.layout, ds, keys.ptr, idx.ptr,
                                                    flag.ptr, status.ptr);
    check(cudaGetLastError(), "keysKernel launch");

    if (!ds) {
      // Range filter only: kept indices in input order.
      std::size_t bytes = 0;
      check(cub::DeviceSelect::Flagged(nullptr, bytes, idx.ptr, flag.ptr, idx_sorted.ptr, &status.ptr->num_selected,
                                       static_cast<int>(n), stream),
            "DeviceSelect size");
      temp.reserve(bytes);
      idx_sorted.reserve(n);
      check(cub::DeviceSelect::Flagged(temp.ptr, bytes, idx.ptr, flag.ptr, idx_sorted.ptr, &status.ptr->num_selected,
                                       static_cast<int>(n), stream),
            "DeviceSelect");
      check(cudaMemcpyAsync(h_status, status.ptr, sizeof(Status), cudaMemcpyDeviceToHost, stream), "cudaMemcpyAsync status");
      sync();
      const std::size_t m = static_cast<std::size_t>(h_status->num_selected);
      down.reserve(std::max<std::size_t>(m, 1) * sizeof(std::uint32_t));
      if (m) check(cudaMemcpyAsync(down.ptr, idx_sorted.ptr, m * sizeof(std::uint32_t), cudaMemcpyDeviceToHost, stream), "D2H");
      sync();
      std::vector<std::size_t> kept(m);
      const auto* k32 = reinterpret_cast<const std::uint32_t*>(down.ptr);
      for (std::size_t k = 0; k < m; ++k) kept[k] = k32[k];
      result = scan.select(kept);
      return true;
    }

    // 3. stable sort by voxel key
    keys_sorted.reserve(n);
    idx_sorted.reserve(n);
    starts.reserve(n);
    std::size_t sort_bytes = 0, sel_bytes = 0;
    const int end_bit = p.layout.sortBits();
    check(cub::DeviceRadixSort::SortPairs(nullptr, sort_bytes, keys.ptr, keys_sorted.ptr, idx.ptr, idx_sorted.ptr,
                                          static_cast<int>(n), 0, end_bit, stream),
          "SortPairs size");
    check(cub::DeviceSelect::Flagged(nullptr, sel_bytes, idx.ptr, flag.ptr, starts.ptr, &status.ptr->num_selected,
                                     static_cast<int>(n), stream),
          "DeviceSelect size");
    temp.reserve(std::max(sort_bytes, sel_bytes));
    check(cub::DeviceRadixSort::SortPairs(temp.ptr, sort_bytes, keys.ptr, keys_sorted.ptr, idx.ptr, idx_sorted.ptr,
                                          static_cast<int>(n), 0, end_bit, stream),
          "SortPairs");
    // 4. run heads -> first sorted position of each voxel (idx still holds 0..n-1: the sort
    //    leaves its input untouched)
    headsKernel<<<blocksFor(n), kBlock, 0, stream>>>(keys_sorted.ptr, un, p.layout.sentinel(), flag.ptr, status.ptr);
    check(cudaGetLastError(), "headsKernel launch");
    check(cub::DeviceSelect::Flagged(temp.ptr, sel_bytes, idx.ptr, flag.ptr, starts.ptr, &status.ptr->num_selected,
                                     static_cast<int>(n), stream),
          "DeviceSelect");
    // 5. how many voxels, and did anything go wrong
    check(cudaMemcpyAsync(h_status, status.ptr, sizeof(Status), cudaMemcpyDeviceToHost, stream), "cudaMemcpyAsync status");
    sync();
    const Status st = *h_status;
    if (st.bad_w != UINT_MAX)
      throw InvalidInput("point cloud: point " + std::to_string(st.bad_w) + " has w != 1 (use push_back or set w = 1)");
    if (st.outside) return false;
    const std::size_t runs = static_cast<std::size_t>(st.num_selected);
    if (runs == 0) {
      result = std::move(out);
      return true;
    }

    // 6. one output point per voxel
    out_pts.reserve(runs);
    kern::VoxelRunSource src;
    kern::VoxelRunSink sink;
    src.xyzw = reinterpret_cast<const float*>(pts.ptr);
    sink.xyzw = reinterpret_cast<float*>(out_pts.ptr);
    if (has_i) out_inten.reserve(runs), src.intensity = inten.ptr, sink.intensity = out_inten.ptr;
    if (has_t) out_toff.reserve(runs), src.time_offset = toff.ptr, sink.time_offset = out_toff.ptr;
    if (has_n) {
      out_nrm.reserve(runs);
      src.normals = reinterpret_cast<const float*>(nrm.ptr);
      sink.normals = reinterpret_cast<float*>(out_nrm.ptr);
    }
    if (has_r) out_ring.reserve(runs), src.ring = ring.ptr, sink.ring = out_ring.ptr;
    reduceKernel<<<blocksFor(runs), kBlock, 0, stream>>>(src, idx_sorted.ptr, starts.ptr, static_cast<unsigned>(runs),
                                                         status.ptr, sink);
    check(cudaGetLastError(), "reduceKernel launch");

    // 7. download
    const std::size_t b_pts = runs * sizeof(float4), b_f = runs * sizeof(float), b_r = runs * sizeof(std::uint16_t);
    std::size_t down_bytes = align256(b_pts);
    if (has_i) down_bytes += align256(b_f);
    if (has_t) down_bytes += align256(b_f);
    if (has_n) down_bytes += align256(b_pts);
    if (has_r) down_bytes += align256(b_r);
    down.reserve(down_bytes);
    std::size_t o_pts = 0, o = align256(b_pts), o_i = 0, o_t = 0, o_n = 0, o_r = 0;
    check(cudaMemcpyAsync(down.ptr + o_pts, out_pts.ptr, b_pts, cudaMemcpyDeviceToHost, stream), "D2H points");
    if (has_i) {
      o_i = o, o += align256(b_f);
      check(cudaMemcpyAsync(down.ptr + o_i, out_inten.ptr, b_f, cudaMemcpyDeviceToHost, stream), "D2H intensity");
    }
    if (has_t) {
      o_t = o, o += align256(b_f);
      check(cudaMemcpyAsync(down.ptr + o_t, out_toff.ptr, b_f, cudaMemcpyDeviceToHost, stream), "D2H time_offset");
    }
    if (has_n) {
      o_n = o, o += align256(b_pts);
      check(cudaMemcpyAsync(down.ptr + o_n, out_nrm.ptr, b_pts, cudaMemcpyDeviceToHost, stream), "D2H normals");
    }
    if (has_r) {
      o_r = o;
      check(cudaMemcpyAsync(down.ptr + o_r, out_ring.ptr, b_r, cudaMemcpyDeviceToHost, stream), "D2H ring");
    }
    sync();
    out.points.resize(runs);
    std::memcpy(static_cast<void*>(out.points.data()), down.ptr + o_pts, b_pts);
    if (has_i) out.intensity.resize(runs), std::memcpy(out.intensity.data(), down.ptr + o_i, b_f);
    if (has_t) out.time_offset.resize(runs), std::memcpy(out.time_offset.data(), down.ptr + o_t, b_f);
    if (has_n) out.normals.resize(runs), std::memcpy(static_cast<void*>(out.normals.data()), down.ptr + o_n, b_pts);
    if (has_r) out.ring.resize(runs), std::memcpy(out.ring.data(), down.ptr + o_r, b_r);
    result = std::move(out);
    return true;
  }
};

ScanPreprocessorCuda::ScanPreprocessorCuda() : impl_(std::make_unique<Impl>()) {}
ScanPreprocessorCuda::~ScanPreprocessorCuda() = default;

bool ScanPreprocessorCuda::run(const PointCloud& scan, const PreprocessParams& p, PointCloud& out) {
  return impl_->run(scan, p, out);
}

}  // namespace vdbloc::cuda
