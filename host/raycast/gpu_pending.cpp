// Temporary: the Vulkan raycast backend lands next (host/vulkan/raycast_vk.cpp).
#include "raycast/raycast_backends.hpp"
#include "vdbloc/core/errors.hpp"
namespace vdbloc::detail {
#if VDBLOC_WITH_VULKAN
std::unique_ptr<RaycastDevice> makeVulkanRaycast(const void*, std::size_t, const void*, std::size_t, std::size_t) {
  throw BackendUnavailable("VirtualScanner: the Vulkan raycast path is not in this build yet");
}
#endif
}  // namespace vdbloc::detail
