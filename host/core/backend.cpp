#include "vdbloc/core/backend.hpp"

#include <algorithm>
#include <cctype>
#include <mutex>
#include <sstream>
#include <string>

#include "vdbloc/core/errors.hpp"
#if VDBLOC_WITH_CUDA
#include "cuda/cuda_api.hpp"
#endif
#if VDBLOC_WITH_VULKAN
#include "vulkan/context.hpp"
#endif

namespace vdbloc {

Backend parseBackend(std::string_view name) {
  std::string s(name);
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (s == "cpu") return Backend::Cpu;
  if (s == "cuda") return Backend::Cuda;
  if (s == "vulkan") return Backend::Vulkan;
  if (s == "auto") return Backend::Auto;
  throw InvalidInput("unknown backend '" + std::string(name) + "' (expected cpu, cuda, vulkan or auto)");
}

const char* toString(Backend b) noexcept {
  switch (b) {
    case Backend::Cpu: return "cpu";
    case Backend::Cuda: return "cuda";
    case Backend::Vulkan: return "vulkan";
    case Backend::Auto: return "auto";
  }
  return "?";
}

BackendStatus cudaStatus() {
  static std::once_flag once;
  static BackendStatus st;
  std::call_once(once, [] {
#if VDBLOC_WITH_CUDA
    st.compiled = true;
    std::string name, err;
    const int n = cuda::deviceCount(&name, &err);
    st.available = n > 0;
    st.device = name;
    st.reason = n > 0 ? "" : "no CUDA device answers: " + err;
#else
    st.compiled = false;
    st.reason = "this vdbloc was built without CUDA (configure with -DVDBLOC_CUDA=ON and nvcc in /usr/local/cuda)";
#endif
  });
  return st;
}

BackendStatus vulkanStatus(bool allow_cpu_device) {
  BackendStatus st;
#if VDBLOC_WITH_VULKAN
  st.compiled = true;
  const vk::DeviceProbe p = vk::probeDevice();
  if (!p.ok) {
    st.reason = "no Vulkan device answers: " + p.error;
    return st;
  }
  st.device = p.name;
  st.cpu_device = p.cpu_device;
  if (p.cpu_device && !allow_cpu_device && !p.has_gpu) {
    st.reason = "only a CPU Vulkan implementation (" + p.name + ") is present; auto does not pick it";
    return st;
  }
  if (!allow_cpu_device && p.has_gpu) {
    st.device = p.gpu_name;
    st.cpu_device = false;
  }
  st.available = true;
#else
  (void)allow_cpu_device;
  st.compiled = false;
  st.reason = "this vdbloc was built without Vulkan (configure with -DVDBLOC_VULKAN=ON; needs libvulkan-dev glslang-tools)";
#endif
  return st;
}

Backend resolveBackend(Backend requested) {
  switch (requested) {
    case Backend::Cpu: return Backend::Cpu;
    case Backend::Cuda: {
      const BackendStatus s = cudaStatus();
      if (!s.available) throw BackendUnavailable("backend 'cuda' unavailable: " + s.reason);
      return Backend::Cuda;
    }
    case Backend::Vulkan: {
      const BackendStatus s = vulkanStatus(true);
      if (!s.available) throw BackendUnavailable("backend 'vulkan' unavailable: " + s.reason);
      return Backend::Vulkan;
    }
    case Backend::Auto:
      if (cudaStatus().available) return Backend::Cuda;
      if (vulkanStatus(false).available) return Backend::Vulkan;
      return Backend::Cpu;
  }
  return Backend::Cpu;
}

std::string describeBackends() {
  std::ostringstream os;
  os << "cpu: available\n";
  const BackendStatus c = cudaStatus();
  os << "cuda: " << (c.available ? "available (" + c.device + ")" : (c.compiled ? "compiled, " : "") + c.reason) << "\n";
  const BackendStatus v = vulkanStatus(true);
  os << "vulkan: "
     << (v.available ? "available (" + v.device + (v.cpu_device ? ", CPU implementation" : "") + ")" : v.reason) << "\n";
  os << "auto -> " << toString(resolveBackend(Backend::Auto)) << "\n";
  return os.str();
}

}  // namespace vdbloc
