// CUDA runtime helpers and the point-transform kernel (math shared with the CPU path).
#include <cuda_runtime.h>

#include <stdexcept>
#include <string>

#include "cuda/cuda_api.hpp"
#include "cuda_buffers.cuh"
#include "vdbloc/core/kernels/transform_math.hpp"

namespace vdbloc::cuda {

namespace {
void check(cudaError_t e, const char* what) {
  if (e != cudaSuccess) throw std::runtime_error(std::string("cuda: ") + what + ": " + cudaGetErrorString(e));
}

__global__ void transformKernel(const float4* in, float4* out, std::size_t n, kern::Rigid3f T) {
  const std::size_t i = blockIdx.x * static_cast<std::size_t>(blockDim.x) + threadIdx.x;
  if (i >= n) return;
  const float4 p = in[i];
  float4 q;
  kern::transformPoint(T, &p.x, &q.x);
  out[i] = q;
}
}  // namespace

int deviceCount(std::string* name, std::string* error) {
  int n = 0;
  const cudaError_t e = cudaGetDeviceCount(&n);
  if (e != cudaSuccess) {
    if (error) *error = std::string(cudaGetErrorName(e)) + ": " + cudaGetErrorString(e);
    cudaGetLastError();
    return 0;
  }
  if (n > 0 && name) {
    cudaDeviceProp p;
    if (cudaGetDeviceProperties(&p, 0) == cudaSuccess) *name = p.name;
  }
  if (n == 0 && error) *error = "cudaGetDeviceCount returned 0 devices";
  return n;
}

void transformPoints(const float* in, float* out, std::size_t n, const float* rigid12) {
  kern::Rigid3f T;
  for (int i = 0; i < 12; ++i) T.m[i] = rigid12[i];
  // RAII buffers: a failed copy or launch throws without leaking them
  cudabuf::DeviceBuffer<float4, check> d_in, d_out;
  d_in.alloc(n);
  d_out.alloc(n);
  check(cudaMemcpy(d_in.ptr, in, n * sizeof(float4), cudaMemcpyHostToDevice), "cudaMemcpy H2D");
  const unsigned blocks = static_cast<unsigned>((n + 255) / 256);
  if (n) transformKernel<<<blocks, 256>>>(d_in.ptr, d_out.ptr, n, T);
  check(cudaGetLastError(), "transformKernel launch");
  check(cudaMemcpy(out, d_out.ptr, n * sizeof(float4), cudaMemcpyDeviceToHost), "cudaMemcpy D2H");
}

}  // namespace vdbloc::cuda
