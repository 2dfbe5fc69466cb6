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

/// Device allocation of T, freed on destruction; it only grows.
template <typename T, CheckFn Check>
struct DeviceBuffer {
  T* ptr = nullptr;
  std::size_t count = 0;  ///< elements allocated
  DeviceBuffer() = default;
  DeviceBuffer(const DeviceBuffer&) = delete;
  DeviceBuffer& operator=(const DeviceBuffer&) = delete;
  DeviceBuffer(DeviceBuffer&& o) noexcept : ptr(o.ptr), count(o.count) {
    o.ptr = nullptr;
    o.count = 0;
  }
  DeviceBuffer& operator=(DeviceBuffer&& o) noexcept {
    std::swap(ptr, o.ptr);
    std::swap(count, o.count);
    return *this;
  }
  ~DeviceBuffer() {
    if (ptr) cudaFree(ptr);
  }
  /// At least n elements; grows to exactly max(n, 1).
  void alloc(std::size_t n) { grow(n, n); }
  /// At least n elements; grows with 25 % headroom (sizes that vary from call to call).
  void reserve(std::size_t n) { grow(n, n + n / 4); }
  template <typename U>
  U* as() const {
    return reinterpret_cast<U*>(ptr);
  }
  /// Stream-ordered upload (pageable source: staged by the driver before this returns).
  template <typename U>
  void upload(const std::vector<U>& v, cudaStream_t s) {
    static_assert(sizeof(U) % sizeof(T) == 0 || sizeof(T) % sizeof(U) == 0, "element size");
    const std::size_t bytes = v.size() * sizeof(U);
    alloc((bytes + sizeof(T) - 1) / sizeof(T));
    if (bytes) Check(cudaMemcpyAsync(ptr, v.data(), bytes, cudaMemcpyHostToDevice, s), "cudaMemcpyAsync H2D");
  }

private:
  void grow(std::size_t need, std::size_t want) {
    if (ptr && need <= count) return;
    if (ptr) cudaFree(ptr);
    ptr = nullptr;
    count = 0;
    want = std::max<std::size_t>(want, 1);
    Check(cudaMalloc(reinterpret_cast<void**>(&ptr), want * sizeof(T)), "cudaMalloc");
    count = want;
  }
};

/// Pinned host allocation of T, freed on destruction; it only grows.
template <typename T, CheckFn Check>
struct PinnedBuffer {
  T* ptr = nullptr;
  std::size_t count = 0;  ///< elements allocated
  PinnedBuffer() = default;
  PinnedBuffer(const PinnedBuffer&) = delete;
  PinnedBuffer& operator=(const PinnedBuffer&) = delete;
  ~PinnedBuffer() {
    if (ptr) cudaFreeHost(ptr);
  }
  /// At least n elements; grows to exactly max(n, 1), allocated with cudaHostAlloc flags.
  void alloc(std::size_t n, unsigned flags = cudaHostAllocDefault) { grow(n, n, flags); }
  /// At least n elements; grows with 25 % headroom.
  void reserve(std::size_t n) { grow(n, n + n / 4, cudaHostAllocDefault); }

private:
  void grow(std::size_t need, std::size_t want, unsigned flags) {
    if (ptr && need <= count) return;
    if (ptr) cudaFreeHost(ptr);
    ptr = nullptr;
    count = 0;
    want = std::max<std::size_t>(want, 1);
    Check(cudaHostAlloc(reinterpret_cast<void**>(&ptr), want * sizeof(T), flags), "cudaHostAlloc");
    count = want;
  }
};

}  // namespace vdbloc::cudabuf
