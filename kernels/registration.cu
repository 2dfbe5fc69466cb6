// CUDA hot paths of the registration module (placeholder until the kernels land).
#include <stdexcept>
#include "registration/reg_gpu.hpp"
#include "vdbloc/core/errors.hpp"

namespace vdbloc::reg {
std::shared_ptr<GpuTarget> makeCudaTarget(const GpuTargetData&) {
  throw BackendUnavailable("registration: CUDA path not implemented yet");
}
}  // namespace vdbloc::reg
