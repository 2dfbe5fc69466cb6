// Vulkan hot paths of the registration module (placeholder until the shaders land).
#include "registration/reg_gpu.hpp"
#include "vdbloc/core/errors.hpp"

namespace vdbloc::reg {
std::shared_ptr<GpuTarget> makeVulkanTarget(const GpuTargetData&) {
  throw BackendUnavailable("registration: Vulkan path not implemented yet");
}
}  // namespace vdbloc::reg
