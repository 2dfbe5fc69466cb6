// Internal: a small Vulkan compute runtime shared by every Vulkan kernel of vdbloc.
// One instance, one device, one compute queue; storage buffers, pipelines built from the SPIR-V
// embedded at build time, and synchronous dispatch sequences.
#pragma once

#include <vulkan/vulkan.h>

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

namespace vdbloc::vk {

struct DeviceProbe {
  bool ok = false;
  bool cpu_device = false;  ///< the chosen device (first by preference) is a CPU implementation
  bool has_gpu = false;     ///< some non-CPU device exists
  std::string name;         ///< chosen device for explicit requests
  std::string gpu_name;
  std::string error;
};
/// Enumerates devices once (cached). Never throws.
DeviceProbe probeDevice();

class Context;

/// A storage buffer. Device-local when the device has such memory; uploads and downloads go
/// through a staging copy when the memory is not host-visible.
class Buffer {
public:
  Buffer() = default;
  ~Buffer();
  Buffer(const Buffer&) = delete;
  Buffer& operator=(const Buffer&) = delete;
  Buffer(Buffer&& o) noexcept { *this = std::move(o); }
  Buffer& operator=(Buffer&& o) noexcept;

  std::size_t size() const noexcept { return size_; }
  VkBuffer handle() const noexcept { return buf_; }
  bool hostVisible() const noexcept { return mapped_ != nullptr; }
  void upload(const void* src, std::size_t bytes, std::size_t offset = 0);
  void download(void* dst, std::size_t bytes, std::size_t offset = 0) const;
  void fillZero();

private:
  friend class Context;
  Context* ctx_ = nullptr;
  VkBuffer buf_ = VK_NULL_HANDLE;
  VkDeviceMemory mem_ = VK_NULL_HANDLE;
  std::size_t size_ = 0;
  void* mapped_ = nullptr;
  void release();
};

/// A compute pipeline for one embedded shader: N storage buffers at set 0 bindings 0..N-1 and a
/// push-constant block.
struct Kernel {
  VkShaderModule module = VK_NULL_HANDLE;
  VkDescriptorSetLayout set_layout = VK_NULL_HANDLE;
  VkPipelineLayout layout = VK_NULL_HANDLE;
  VkPipeline pipeline = VK_NULL_HANDLE;
  std::uint32_t num_buffers = 0;
  std::uint32_t push_bytes = 0;
};

/// One dispatch of a sequence.
struct Dispatch {
  Kernel* kernel = nullptr;
  std::vector<const Buffer*> buffers;   ///< bound to bindings 0..N-1
  std::vector<std::uint8_t> push;       ///< push-constant bytes (<= kernel->push_bytes)
  std::uint32_t groups_x = 1, groups_y = 1, groups_z = 1;

  template <typename T>
  void setPush(const T& pc) {
    push.resize(sizeof(T));
    std::memcpy(push.data(), &pc, sizeof(T));
  }
};

class Context {
public:
  /// The process-wide context. Throws BackendUnavailable when no Vulkan device answers.
  static Context& get();

  const std::string& deviceName() const noexcept { return device_name_; }
  bool isCpuDevice() const noexcept { return cpu_device_; }
  std::size_t maxStorageBufferRange() const noexcept { return max_storage_range_; }
  std::uint32_t maxWorkgroupCountX() const noexcept { return max_groups_x_; }

  Buffer createBuffer(std::size_t bytes);
  /// Pipeline for the embedded shader `name` (file shaders/<name>.comp), cached. local_size_x > 0
  /// sets the workgroup width of a shader that declares it as specialization constant 0
  /// (`layout(local_size_x = N, local_size_x_id = 0) in;`); 0 keeps the shader's N. spec[i] is the
  /// value of the shader's specialization constant i + 1 (32-bit: uint, int or bool).
  Kernel& kernel(const std::string& name, std::uint32_t num_buffers, std::uint32_t push_bytes,
                 std::uint32_t local_size_x = 0, const std::vector<std::uint32_t>& spec = {});
  /// Records the dispatches into one command buffer with compute->compute barriers between them,
  /// submits, and waits. Thread-safe (serialised). Returns the device time of the sequence from
  /// timestamps written before the first and after the last dispatch [ms], or -1 where the queue
  /// has no timestamps.
  double run(const std::vector<Dispatch>& seq);

  ~Context();
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;

private:
  Context();
  friend class Buffer;
  /// First memory type in type_bits with all `want` flags and none of `avoid`; UINT32_MAX if none.
  std::uint32_t findMemory(std::uint32_t type_bits, VkMemoryPropertyFlags want, VkMemoryPropertyFlags* got,
                           VkMemoryPropertyFlags avoid = 0) const;
  void copyBuffer(VkBuffer src, VkBuffer dst, std::size_t bytes, std::size_t src_off, std::size_t dst_off);
  Buffer createRaw(std::size_t bytes, bool host_visible);
  /// The reusable staging buffer, at least `bytes` large (hold mutex_ while using it).
  Buffer& staging(std::size_t bytes);
  void submitAndWait(VkCommandBuffer cb);
  /// A primary command buffer from the pool, begun for one submission.
  VkCommandBuffer beginOneShot();
  /// Ends cb, submits it, waits for the fence and frees it (also when the submission fails).
  void endSubmitAndFree(VkCommandBuffer cb);

  VkInstance instance_ = VK_NULL_HANDLE;
  VkPhysicalDevice phys_ = VK_NULL_HANDLE;
  VkDevice device_ = VK_NULL_HANDLE;
  VkQueue queue_ = VK_NULL_HANDLE;
  std::uint32_t queue_family_ = 0;
  VkCommandPool pool_ = VK_NULL_HANDLE;
  VkDescriptorPool desc_pool_ = VK_NULL_HANDLE;
  VkFence fence_ = VK_NULL_HANDLE;
  VkQueryPool timestamps_ = VK_NULL_HANDLE;  ///< 2 timestamps per run(); null without support
  double timestamp_period_ns_ = 0.0;
  std::uint64_t timestamp_mask_ = 0;
  VkPhysicalDeviceMemoryProperties mem_props_{};
  std::string device_name_;
  bool cpu_device_ = false;
  std::size_t max_storage_range_ = 0;
  std::uint32_t max_groups_x_ = 65535;
  std::uint32_t max_local_x_ = 128;  ///< widest workgroup (min of maxComputeWorkGroupSize[0] and ...Invocations)
  std::map<std::string, std::unique_ptr<Kernel>> kernels_;
  Buffer staging_;  ///< reused by Buffer::upload/download (see staging())
  mutable std::recursive_mutex mutex_;
};

}  // namespace vdbloc::vk
