// Internal: CUDA entry point of the AMCL measurement batch (kernels/twod_amcl.cu, VDBLOC_WITH_CUDA only).
#pragma once
#include <cstddef>
#include <cstdint>

#include "vdbloc/twod/kernels/amcl_math.hpp"

namespace vdbloc::cuda {

/// Log-likelihood of every pose (x, y, theta triples, host memory) for one scan. `g` points to host
/// memory of `ncells` cells; the grid and table are uploaded once and cached while their host
/// pointers and size stay the same. model 0: likelihood field (a = ex, b = ey), 1: beam model
/// (a = range, b = angle, is_max). Throws std::runtime_error on CUDA errors.
void twodLogLikelihoods(const twod::kern::GridView& g, std::size_t ncells, const twod::kern::BeamParams& p, int model,
                        const float* poses3, std::size_t n, const float* a, const float* b, const std::uint8_t* is_max,
                        int nbeams, float* out);

}  // namespace vdbloc::cuda
