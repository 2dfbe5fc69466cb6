// Grow-only device and pinned host buffers of the CUDA translation units (raycast, registration,
// preprocessing). Check is the including file's error check, so each keeps its message prefix
// and exception type.
#pragma once

#include <cuda_runtime.h>

#include <algorithm>
#include <cstddef>
#include <utility>
#include <vector>

namespace vdbloc::cudabuf {

using CheckFn = void (*)(cudaError_t, const char*);

/// Where a buffer lives: device memory (cudaMalloc) or pinned host memory (cudaHostAlloc with flags).
struct DeviceMemory {
  static cudaError_t allocate(void** p, std::size_t bytes, unsigned) { return cudaMalloc(p, bytes); }
  static void release(void* p) { cudaFree(p); }
  static constexpr const char* what = "cudaMalloc";
};
struct PinnedMemory {
  static cudaError_t allocate(void** p, std::size_t bytes, unsigned flags) { return cudaHostAlloc(p, bytes, flags); }
  static void release(void* p) { cudaFreeHost(p); }
  static constexpr const char* what = "cudaHostAlloc";
};

/// An allocation of T in Mem, freed on destruction; it only grows (a grown buffer does not keep
/// its contents).
template <typename T, CheckFn Check, typename Mem>
struct GrowBuffer {
  T* ptr = nullptr;
  std::size_t count = 0;  ///< elements allocated
  GrowBuffer() = default;
  GrowBuffer(const GrowBuffer&) = delete;
  GrowBuffer& operator=(const GrowBuffer&) = delete;
  GrowBuffer(GrowBuffer&& o) noexcept : ptr(o.ptr), count(o.count) {
    o.ptr = nullptr;
    o.count = 0;
  }
  GrowBuffer& operator=(GrowBuffer&& o) noexcept {
    std::swap(ptr, o.ptr);
    std::swap(count, o.count);
    return *this;
  }
  ~GrowBuffer() {
    if (ptr) Mem::release(ptr);
  }
  /// At least n elements; grows to exactly max(n, 1) (pinned memory: allocated with the
  /// cudaHostAlloc flags).
  void alloc(std::size_t n, unsigned flags = 0) { grow(n, n, flags); }
  /// At least n elements; grows with 25 % headroom (sizes that vary from call to call).
  void reserve(std::size_t n) { grow(n, n + n / 4, 0); }
  template <typename U>
  U* as() const {
    return reinterpret_cast<U*>(ptr);
  }

protected:
  void grow(std::size_t need, std::size_t want, unsigned flags) {
    if (ptr && need <= count) return;
    if (ptr) Mem::release(ptr);
    ptr = nullptr;
    count = 0;
    want = std::max<std::size_t>(want, 1);
    Check(Mem::allocate(reinterpret_cast<void**>(&ptr), want * sizeof(T), flags), Mem::what);
    count = want;
  }
};

/// Device allocation of T (grow-only), with a stream-ordered upload.
template <typename T, CheckFn Check>
struct DeviceBuffer : GrowBuffer<T, Check, DeviceMemory> {
  using GrowBuffer<T, Check, DeviceMemory>::ptr;
  /// Stream-ordered upload (pageable source: staged by the driver before this returns).
  template <typename U>
  void upload(const std::vector<U>& v, cudaStream_t s) {
    static_assert(sizeof(U) % sizeof(T) == 0 || sizeof(T) % sizeof(U) == 0, "element size");
    const std::size_t bytes = v.size() * sizeof(U);
    this->alloc((bytes + sizeof(T) - 1) / sizeof(T));
    if (bytes) Check(cudaMemcpyAsync(ptr, v.data(), bytes, cudaMemcpyHostToDevice, s), "cudaMemcpyAsync H2D");
  }
};

/// Pinned host allocation of T (grow-only); alloc(n, cudaHostAllocMapped) for mapped memory.
template <typename T, CheckFn Check>
using PinnedBuffer = GrowBuffer<T, Check, PinnedMemory>;

}  // namespace vdbloc::cudabuf
