/// @file backend.hpp
/// @brief The one run-time backend switch: cpu | cuda | vulkan | auto.
///
/// Rule for `auto`: CUDA if a CUDA device answers, else Vulkan if a *non-CPU* Vulkan device answers,
/// else CPU. An explicitly requested backend that is not compiled in, or has no device, throws
/// BackendUnavailable with a message naming what is missing. Lavapipe (Mesa's CPU Vulkan driver)
/// counts as a Vulkan device only when Vulkan is asked for explicitly; that is how CI tests the
/// Vulkan path.
#pragma once

#include <string>
#include <string_view>

#include "vdbloc/config.hpp"

namespace vdbloc {

enum class Backend { Cpu, Cuda, Vulkan, Auto };

/// Parses "cpu", "cuda", "vulkan", "auto" (case-insensitive). Throws InvalidInput otherwise.
Backend parseBackend(std::string_view name);
const char* toString(Backend b) noexcept;

/// What a backend can do on this machine.
struct BackendStatus {
  bool compiled = false;   ///< built into this library
  bool available = false;  ///< a device answered
  bool cpu_device = false; ///< Vulkan: the device is a CPU implementation (lavapipe)
  std::string device;      ///< device name when available
  std::string reason;      ///< why not available
};

BackendStatus cudaStatus();
/// @param allow_cpu_device accept lavapipe/llvmpipe (explicit requests do, auto does not)
BackendStatus vulkanStatus(bool allow_cpu_device = true);

/// Resolves Auto and checks explicit requests. Never returns Auto.
Backend resolveBackend(Backend requested);

/// Human-readable summary of all backends (used by `vdbloc info --backends`).
std::string describeBackends();

}  // namespace vdbloc
