// AMCL measurement batch on CUDA: one thread per particle, math shared with the CPU path
// (vdbloc/twod/kernels/amcl_math.hpp).
#include <cuda_runtime.h>

#include <mutex>
#include <stdexcept>
#include <string>

#include "twod/amcl_cuda.hpp"

namespace vdbloc::cuda {
namespace {
void check(cudaError_t e, const char* what) {
  if (e != cudaSuccess) throw std::runtime_error(std::string("cuda (twod amcl): ") + what + ": " + cudaGetErrorString(e));
}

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

struct Cache {
  const void* cells_host = nullptr;
  const void* table_host = nullptr;
  std::size_t ncells = 0;
  std::uint8_t* cells = nullptr;
  float* table = nullptr;
};
Cache g_cache;
std::mutex g_mutex;
}  // namespace

void twodLogLikelihoods(const twod::kern::GridView& g, std::size_t ncells, const twod::kern::BeamParams& p, int model,
                        const float* poses3, std::size_t n, const float* a, const float* b, const std::uint8_t* is_max,
                        int nbeams, float* out) {
  std::lock_guard<std::mutex> lock(g_mutex);
  if (g_cache.cells_host != g.cells || g_cache.table_host != g.lf_logp || g_cache.ncells != ncells) {
    cudaFree(g_cache.cells);
    cudaFree(g_cache.table);
    g_cache = Cache{};
    check(cudaMalloc(&g_cache.cells, ncells), "cudaMalloc cells");
    check(cudaMalloc(&g_cache.table, ncells * sizeof(float)), "cudaMalloc table");
    check(cudaMemcpy(g_cache.cells, g.cells, ncells, cudaMemcpyHostToDevice), "upload cells");
    check(cudaMemcpy(g_cache.table, g.lf_logp, ncells * sizeof(float), cudaMemcpyHostToDevice), "upload table");
    g_cache.cells_host = g.cells;
    g_cache.table_host = g.lf_logp;
    g_cache.ncells = ncells;
  }
  twod::kern::GridView dg = g;
  dg.cells = g_cache.cells;
  dg.lf_logp = g_cache.table;
  float *d_poses = nullptr, *d_a = nullptr, *d_b = nullptr, *d_out = nullptr;
  std::uint8_t* d_max = nullptr;
  const std::size_t nbs = static_cast<std::size_t>(nbeams);
  check(cudaMalloc(&d_poses, 3 * n * sizeof(float)), "cudaMalloc poses");
  check(cudaMalloc(&d_a, nbs * sizeof(float)), "cudaMalloc beams");
  check(cudaMalloc(&d_b, nbs * sizeof(float)), "cudaMalloc beams");
  check(cudaMalloc(&d_max, nbs), "cudaMalloc beams");
  check(cudaMalloc(&d_out, n * sizeof(float)), "cudaMalloc out");
  check(cudaMemcpy(d_poses, poses3, 3 * n * sizeof(float), cudaMemcpyHostToDevice), "upload poses");
  check(cudaMemcpy(d_a, a, nbs * sizeof(float), cudaMemcpyHostToDevice), "upload beams");
  check(cudaMemcpy(d_b, b, nbs * sizeof(float), cudaMemcpyHostToDevice), "upload beams");
  check(cudaMemcpy(d_max, is_max, nbs, cudaMemcpyHostToDevice), "upload beams");
  const unsigned blocks = static_cast<unsigned>((n + 127) / 128);
  if (model == 0) lfKernel<<<blocks, 128>>>(dg, d_poses, n, d_a, d_b, nbeams, d_out);
  else beamKernel<<<blocks, 128>>>(dg, p, d_poses, n, d_a, d_b, d_max, nbeams, d_out);
  check(cudaGetLastError(), "kernel launch");
  check(cudaMemcpy(out, d_out, n * sizeof(float), cudaMemcpyDeviceToHost), "download");
  cudaFree(d_poses);
  cudaFree(d_a);
  cudaFree(d_b);
  cudaFree(d_max);
  cudaFree(d_out);
}

}  // namespace vdbloc::cuda
