// AMCL measurement batch on CUDA: one thread per particle, math shared with the CPU path
// (vdbloc/twod/kernels/amcl_math.hpp).
#include <cuda_runtime.h>

#include <stdexcept>
#include <string>

#include "cuda_buffers.cuh"
#include "twod/amcl_cuda.hpp"

namespace vdbloc::cuda {
namespace {
void check(cudaError_t e, const char* what) {
  if (e != cudaSuccess) throw std::runtime_error(std::string("cuda (twod amcl): ") + what + ": " + cudaGetErrorString(e));
}
template <typename T>
using DevBuf = cudabuf::DeviceBuffer<T, check>;

__global__ void lfKernel(twod::kern::GridView g, const float* poses, std::size_t n, const float* ex, const float* ey,
                         int nb, float* out) {
  const std::size_t i = blockIdx.x * static_cast<std::size_t>(blockDim.x) + threadIdx.x;
  if (i >= n) return;
  out[i] = twod::kern::lfLogLik(g, poses[3 * i], poses[3 * i + 1], poses[3 * i + 2], ex, ey, nb);
}

__global__ void beamKernel(twod::kern::GridView g, twod::kern::BeamParams p, const float* poses, std::size_t n,
                           const float* r, const float* ang, const std::uint8_t* is_max, int nb, float* out) {
  const std::size_t i = blockIdx.x * static_cast<std::size_t>(blockDim.x) + threadIdx.x;
  if (i >= n) return;
  out[i] = twod::kern::beamLogLik(g, p, poses[3 * i], poses[3 * i + 1], poses[3 * i + 2], r, ang, is_max, nb);
}

/// A stream-ordered copy of `count` T from host memory (pageable: staged by the driver).
template <typename T>
void put(DevBuf<T>& d, const T* h, std::size_t count, cudaStream_t s) {
  d.reserve(count);
  if (count) check(cudaMemcpyAsync(d.ptr, h, count * sizeof(T), cudaMemcpyHostToDevice, s), "cudaMemcpyAsync H2D");
}
}  // namespace

struct AmclDevice::State {
  cudaStream_t stream = nullptr;
  twod::kern::GridView grid;  ///< device pointers
  DevBuf<std::uint8_t> cells, is_max;
  DevBuf<float> table, poses, a, b, out;
  ~State() {
    if (stream) cudaStreamDestroy(stream);
  }
};

AmclDevice::AmclDevice(const twod::kern::GridView& g, std::size_t ncells) : s_(new State) {
  check(cudaStreamCreateWithFlags(&s_->stream, cudaStreamNonBlocking), "cudaStreamCreate");
  s_->cells.alloc(ncells);
  s_->table.alloc(ncells);
  check(cudaMemcpyAsync(s_->cells.ptr, g.cells, ncells, cudaMemcpyHostToDevice, s_->stream), "upload cells");
  check(cudaMemcpyAsync(s_->table.ptr, g.lf_logp, ncells * sizeof(float), cudaMemcpyHostToDevice, s_->stream),
        "upload table");
  check(cudaStreamSynchronize(s_->stream), "upload map");
  s_->grid = g;
  s_->grid.cells = s_->cells.ptr;
  s_->grid.lf_logp = s_->table.ptr;
}

AmclDevice::~AmclDevice() = default;

void AmclDevice::logLikelihoods(const twod::kern::BeamParams& p, int model, const float* poses3, std::size_t n,
                                const float* a, const float* b, const std::uint8_t* is_max, int nbeams, float* out) {
  if (n == 0) return;
  State& S = *s_;
  const std::size_t nbs = static_cast<std::size_t>(nbeams);
  put(S.poses, poses3, 3 * n, S.stream);
  put(S.a, a, nbs, S.stream);
  put(S.b, b, nbs, S.stream);
  if (model != 0) put(S.is_max, is_max, nbs, S.stream);
  S.out.reserve(n);
  const unsigned blocks = static_cast<unsigned>((n + 127) / 128);
  if (model == 0) lfKernel<<<blocks, 128, 0, S.stream>>>(S.grid, S.poses.ptr, n, S.a.ptr, S.b.ptr, nbeams, S.out.ptr);
  else beamKernel<<<blocks, 128, 0, S.stream>>>(S.grid, p, S.poses.ptr, n, S.a.ptr, S.b.ptr, S.is_max.ptr, nbeams, S.out.ptr);
  check(cudaGetLastError(), "kernel launch");
  check(cudaMemcpyAsync(out, S.out.ptr, n * sizeof(float), cudaMemcpyDeviceToHost, S.stream), "download");
  check(cudaStreamSynchronize(S.stream), "cudaStreamSynchronize");
}

}  // namespace vdbloc::cuda
