#include "registration/reg_gpu.hpp"
#include "vdbloc/config.hpp"

#include "vdbloc/core/errors.hpp"

namespace vdbloc::reg {

#if VDBLOC_WITH_VULKAN
std::shared_ptr<GpuTarget> makeVulkanTarget(const GpuTargetData& data);
#endif
#if VDBLOC_WITH_CUDA
std::shared_ptr<GpuTarget> makeCudaTarget(const GpuTargetData& data);
#endif

std::shared_ptr<GpuTarget> makeGpuTarget(Backend b, const GpuTargetData& data) {
  switch (b) {
    case Backend::Vulkan:
#if VDBLOC_WITH_VULKAN
      return makeVulkanTarget(data);
#else
      throw BackendUnavailable("registration: built without Vulkan");
#endif
    case Backend::Cuda:
#if VDBLOC_WITH_CUDA
      return makeCudaTarget(data);
#else
      throw BackendUnavailable("registration: built without CUDA");
#endif
    default: break;
  }
  throw BackendUnavailable(std::string("registration: no GPU path for backend ") + toString(b));
}

}  // namespace vdbloc::reg
