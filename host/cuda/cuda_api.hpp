// Internal: host-callable entry points implemented in kernels/*.cu (only when VDBLOC_WITH_CUDA).
#pragma once
#include "vdbloc/config.hpp"
#include <cstddef>
#include <string>

namespace vdbloc::cuda {

/// Number of CUDA devices; on failure 0 and *error says why (e.g. no driver).
int deviceCount(std::string* name, std::string* error);

/// Throws BackendUnavailable-style std::runtime_error text on failure; see host wrappers.
void transformPoints(const float* in_xyzw, float* out_xyzw, std::size_t n, const float* rigid12);

}  // namespace vdbloc::cuda
