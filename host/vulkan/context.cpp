#include "vulkan/context.hpp"

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <string>

#include "vdbloc/core/errors.hpp"

namespace vdbloc::vk {
namespace detail {
bool findEmbeddedShader(const char* name, const std::uint32_t** words, std::size_t* n);
}

namespace {

std::string vkErr(VkResult r) {
  switch (r) {
    case VK_ERROR_OUT_OF_HOST_MEMORY: return "VK_ERROR_OUT_OF_HOST_MEMORY";
    case VK_ERROR_OUT_OF_DEVICE_MEMORY: return "VK_ERROR_OUT_OF_DEVICE_MEMORY";
    case VK_ERROR_INITIALIZATION_FAILED: return "VK_ERROR_INITIALIZATION_FAILED";
    case VK_ERROR_DEVICE_LOST: return "VK_ERROR_DEVICE_LOST";
    case VK_ERROR_INCOMPATIBLE_DRIVER: return "VK_ERROR_INCOMPATIBLE_DRIVER (no Vulkan driver/ICD found)";
    case VK_ERROR_LAYER_NOT_PRESENT: return "VK_ERROR_LAYER_NOT_PRESENT";
    case VK_ERROR_EXTENSION_NOT_PRESENT: return "VK_ERROR_EXTENSION_NOT_PRESENT";
    default: return "VkResult " + std::to_string(static_cast<int>(r));
  }
}

void check(VkResult r, const char* what) {
  if (r != VK_SUCCESS) throw BackendUnavailable(std::string("vulkan: ") + what + " failed: " + vkErr(r));
}

VkInstance createInstance(std::string* error) {
  VkApplicationInfo app{VK_STRUCTURE_TYPE_APPLICATION_INFO};
  app.pApplicationName = "vdbloc";
  app.apiVersion = VK_API_VERSION_1_2;
  VkInstanceCreateInfo ci{VK_STRUCTURE_TYPE_INSTANCE_CREATE_INFO};
  ci.pApplicationInfo = &app;
  VkInstance inst = VK_NULL_HANDLE;
  const VkResult r = vkCreateInstance(&ci, nullptr, &inst);
  if (r != VK_SUCCESS) {
    *error = "vkCreateInstance: " + vkErr(r);
    return VK_NULL_HANDLE;
  }
  return inst;
}

int rank(VkPhysicalDeviceType t) {
  switch (t) {
    case VK_PHYSICAL_DEVICE_TYPE_DISCRETE_GPU: return 0;
    case VK_PHYSICAL_DEVICE_TYPE_INTEGRATED_GPU: return 1;
    case VK_PHYSICAL_DEVICE_TYPE_VIRTUAL_GPU: return 2;
    case VK_PHYSICAL_DEVICE_TYPE_CPU: return 3;
    default: return 4;
  }
}

bool hasComputeQueue(VkPhysicalDevice d, std::uint32_t* family) {
  std::uint32_t n = 0;
  vkGetPhysicalDeviceQueueFamilyProperties(d, &n, nullptr);
  std::vector<VkQueueFamilyProperties> q(n);
  vkGetPhysicalDeviceQueueFamilyProperties(d, &n, q.data());
  for (std::uint32_t i = 0; i < n; ++i)
    if (q[i].queueFlags & VK_QUEUE_COMPUTE_BIT) { *family = i; return true; }
  return false;
}

/// Devices with a compute queue, best first; VDBLOC_VULKAN_DEVICE=<substring> restricts by name.
std::vector<VkPhysicalDevice> rankedDevices(VkInstance inst) {
  std::uint32_t n = 0;
  vkEnumeratePhysicalDevices(inst, &n, nullptr);
  std::vector<VkPhysicalDevice> devs(n);
  if (n) vkEnumeratePhysicalDevices(inst, &n, devs.data());
  const char* want = std::getenv("VDBLOC_VULKAN_DEVICE");
  std::vector<VkPhysicalDevice> out;
  for (auto d : devs) {
    std::uint32_t fam;
    if (!hasComputeQueue(d, &fam)) continue;
    VkPhysicalDeviceProperties p;
    vkGetPhysicalDeviceProperties(d, &p);
    if (want && *want && std::string(p.deviceName).find(want) == std::string::npos) continue;
    out.push_back(d);
  }
  std::stable_sort(out.begin(), out.end(), [](VkPhysicalDevice a, VkPhysicalDevice b) {
    VkPhysicalDeviceProperties pa, pb;
    vkGetPhysicalDeviceProperties(a, &pa);
    vkGetPhysicalDeviceProperties(b, &pb);
    return rank(pa.deviceType) < rank(pb.deviceType);
  });
  return out;
}

}  // namespace

DeviceProbe probeDevice() {
  static std::once_flag once;
  static DeviceProbe probe;
  std::call_once(once, [] {
    std::string err;
    VkInstance inst = createInstance(&err);
    if (!inst) { probe.error = err; return; }
    const auto devs = rankedDevices(inst);
    if (devs.empty()) {
      probe.error = "no Vulkan physical device with a compute queue (install mesa-vulkan-drivers for lavapipe)";
    } else {
      VkPhysicalDeviceProperties p;
      vkGetPhysicalDeviceProperties(devs.front(), &p);
      probe.ok = true;
      probe.name = p.deviceName;
      probe.cpu_device = p.deviceType == VK_PHYSICAL_DEVICE_TYPE_CPU;
      probe.has_gpu = !probe.cpu_device;
      if (probe.has_gpu) probe.gpu_name = p.deviceName;
    }
    vkDestroyInstance(inst, nullptr);
  });
  return probe;
}

// ------------------------------------------------------------------------------------------------
namespace {
// The context lives from its first use until exit. It is destroyed by an atexit handler that is
// registered right after it was created, i.e. after the Vulkan driver was loaded: handlers run in
// reverse order, so ours runs before the driver's own teardown (a function-local static would be
// destroyed after it, which crashes the NVIDIA driver at exit). Buffers still alive after that
// (statics created before the context) are dropped without calls into the gone device.
std::mutex g_ctx_mutex;
Context* g_ctx = nullptr;
std::string g_ctx_failure;
std::atomic<bool> g_ctx_shut_down{false};

void destroyContextAtExit() {
  std::lock_guard<std::mutex> lock(g_ctx_mutex);
  delete g_ctx;  // releases its own staging buffer first
  g_ctx = nullptr;
  g_ctx_shut_down = true;
}
}  // namespace

Context& Context::get() {
  std::lock_guard<std::mutex> lock(g_ctx_mutex);
  if (!g_ctx) {
    if (g_ctx_shut_down) throw BackendUnavailable("vulkan: the process is exiting");
    if (!g_ctx_failure.empty()) throw BackendUnavailable(g_ctx_failure);
    try {
      g_ctx = new Context();
    } catch (const BackendUnavailable& e) {
      g_ctx_failure = e.what();
      throw;
    }
    std::atexit(destroyContextAtExit);
  }
  return *g_ctx;
}

Context::Context() {
  std::string err;
  instance_ = createInstance(&err);
  if (!instance_) throw BackendUnavailable("vulkan: " + err);
  const auto devs = rankedDevices(instance_);
  if (devs.empty()) {
    vkDestroyInstance(instance_, nullptr);
    throw BackendUnavailable("vulkan: no physical device with a compute queue");
  }
  phys_ = devs.front();
  hasComputeQueue(phys_, &queue_family_);
  VkPhysicalDeviceProperties props;
  vkGetPhysicalDeviceProperties(phys_, &props);
  device_name_ = props.deviceName;
  cpu_device_ = props.deviceType == VK_PHYSICAL_DEVICE_TYPE_CPU;
  max_storage_range_ = props.limits.maxStorageBufferRange;
  max_groups_x_ = props.limits.maxComputeWorkGroupCount[0];
  max_local_x_ = std::min(props.limits.maxComputeWorkGroupSize[0], props.limits.maxComputeWorkGroupInvocations);
  vkGetPhysicalDeviceMemoryProperties(phys_, &mem_props_);

  const float prio = 1.0f;
  VkDeviceQueueCreateInfo qci{VK_STRUCTURE_TYPE_DEVICE_QUEUE_CREATE_INFO};
  qci.queueFamilyIndex = queue_family_;
  qci.queueCount = 1;
  qci.pQueuePriorities = &prio;
  VkDeviceCreateInfo dci{VK_STRUCTURE_TYPE_DEVICE_CREATE_INFO};
  dci.queueCreateInfoCount = 1;
  dci.pQueueCreateInfos = &qci;
  check(vkCreateDevice(phys_, &dci, nullptr, &device_), "vkCreateDevice");
  vkGetDeviceQueue(device_, queue_family_, 0, &queue_);

  VkCommandPoolCreateInfo pci{VK_STRUCTURE_TYPE_COMMAND_POOL_CREATE_INFO};
  pci.flags = VK_COMMAND_POOL_CREATE_RESET_COMMAND_BUFFER_BIT;
  pci.queueFamilyIndex = queue_family_;
  check(vkCreateCommandPool(device_, &pci, nullptr, &pool_), "vkCreateCommandPool");

  VkDescriptorPoolSize ps{VK_DESCRIPTOR_TYPE_STORAGE_BUFFER, 4096};
  VkDescriptorPoolCreateInfo dpi{VK_STRUCTURE_TYPE_DESCRIPTOR_POOL_CREATE_INFO};
  dpi.flags = VK_DESCRIPTOR_POOL_CREATE_FREE_DESCRIPTOR_SET_BIT;
  dpi.maxSets = 512;
  dpi.poolSizeCount = 1;
  dpi.pPoolSizes = &ps;
  check(vkCreateDescriptorPool(device_, &dpi, nullptr, &desc_pool_), "vkCreateDescriptorPool");

  VkFenceCreateInfo fci{VK_STRUCTURE_TYPE_FENCE_CREATE_INFO};
  check(vkCreateFence(device_, &fci, nullptr, &fence_), "vkCreateFence");

  // device timers for run(): the queue family must have valid timestamp bits
  std::uint32_t nq = 0;
  vkGetPhysicalDeviceQueueFamilyProperties(phys_, &nq, nullptr);
  std::vector<VkQueueFamilyProperties> qf(nq);
  vkGetPhysicalDeviceQueueFamilyProperties(phys_, &nq, qf.data());
  const std::uint32_t bits = queue_family_ < nq ? qf[queue_family_].timestampValidBits : 0u;
  if (bits > 0 && props.limits.timestampPeriod > 0.f) {
    VkQueryPoolCreateInfo qpi{VK_STRUCTURE_TYPE_QUERY_POOL_CREATE_INFO};
    qpi.queryType = VK_QUERY_TYPE_TIMESTAMP;
    qpi.queryCount = 2;
    if (vkCreateQueryPool(device_, &qpi, nullptr, &timestamps_) != VK_SUCCESS) timestamps_ = VK_NULL_HANDLE;
    timestamp_period_ns_ = props.limits.timestampPeriod;
    timestamp_mask_ = bits >= 64 ? ~std::uint64_t(0) : ((std::uint64_t(1) << bits) - 1);
  }
}

Context::~Context() {
  if (device_) {
    vkDeviceWaitIdle(device_);
    staging_.release();
    for (auto& kv : kernels_) {
      Kernel& k = *kv.second;
      vkDestroyPipeline(device_, k.pipeline, nullptr);
      vkDestroyPipelineLayout(device_, k.layout, nullptr);
      vkDestroyDescriptorSetLayout(device_, k.set_layout, nullptr);
      vkDestroyShaderModule(device_, k.module, nullptr);
    }
    vkDestroyFence(device_, fence_, nullptr);
    if (timestamps_) vkDestroyQueryPool(device_, timestamps_, nullptr);
    vkDestroyDescriptorPool(device_, desc_pool_, nullptr);
    vkDestroyCommandPool(device_, pool_, nullptr);
    vkDestroyDevice(device_, nullptr);
  }
  if (instance_) vkDestroyInstance(instance_, nullptr);
}

std::uint32_t Context::findMemory(std::uint32_t bits, VkMemoryPropertyFlags want, VkMemoryPropertyFlags* got,
                                  VkMemoryPropertyFlags avoid) const {
  for (std::uint32_t i = 0; i < mem_props_.memoryTypeCount; ++i) {
    const VkMemoryPropertyFlags f = mem_props_.memoryTypes[i].propertyFlags;
    if ((bits & (1u << i)) && (f & want) == want && (f & avoid) == 0) {
      if (got) *got = f;
      return i;
    }
  }
  return UINT32_MAX;
}

Buffer Context::createRaw(std::size_t bytes, bool host_visible) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  Buffer b;
  b.ctx_ = this;
  b.size_ = bytes;
  VkBufferCreateInfo bci{VK_STRUCTURE_TYPE_BUFFER_CREATE_INFO};
  bci.size = std::max<std::size_t>(bytes, 16);
  bci.usage = VK_BUFFER_USAGE_STORAGE_BUFFER_BIT | VK_BUFFER_USAGE_TRANSFER_SRC_BIT | VK_BUFFER_USAGE_TRANSFER_DST_BIT;
  bci.sharingMode = VK_SHARING_MODE_EXCLUSIVE;
  check(vkCreateBuffer(device_, &bci, nullptr, &b.buf_), "vkCreateBuffer");
  VkMemoryRequirements req;
  vkGetBufferMemoryRequirements(device_, b.buf_, &req);
  VkMemoryPropertyFlags got = 0;
  std::uint32_t type = UINT32_MAX;
  const VkMemoryPropertyFlags hv = VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | VK_MEMORY_PROPERTY_HOST_COHERENT_BIT;
  if (host_visible) {
    type = findMemory(req.memoryTypeBits, hv | VK_MEMORY_PROPERTY_HOST_CACHED_BIT, &got);
    if (type == UINT32_MAX) type = findMemory(req.memoryTypeBits, hv, &got);
  } else {
    // Device-local. On a CPU device (lavapipe) it is host-visible too and maps directly. On a
    // discrete GPU take a type that is not host-visible: a mapped BAR (ReBAR) type would make every
    // download an uncached read over PCIe; staging copies through cached host memory are faster.
    if (cpu_device_) type = findMemory(req.memoryTypeBits, VK_MEMORY_PROPERTY_DEVICE_LOCAL_BIT | hv, &got);
    if (type == UINT32_MAX)
      type = findMemory(req.memoryTypeBits, VK_MEMORY_PROPERTY_DEVICE_LOCAL_BIT, &got, VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT);
    if (type == UINT32_MAX) type = findMemory(req.memoryTypeBits, VK_MEMORY_PROPERTY_DEVICE_LOCAL_BIT, &got);
    if (type == UINT32_MAX) type = findMemory(req.memoryTypeBits, hv, &got);
  }
  if (type == UINT32_MAX) throw BackendUnavailable("vulkan: no suitable memory type for a storage buffer");
  VkMemoryAllocateInfo mai{VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
  mai.allocationSize = req.size;
  mai.memoryTypeIndex = type;
  const VkResult r = vkAllocateMemory(device_, &mai, nullptr, &b.mem_);
  if (r != VK_SUCCESS) {
    vkDestroyBuffer(device_, b.buf_, nullptr);
    b.buf_ = VK_NULL_HANDLE;
    throw Error("vulkan: allocating " + std::to_string(bytes) + " bytes failed: " + vkErr(r));
  }
  check(vkBindBufferMemory(device_, b.buf_, b.mem_, 0), "vkBindBufferMemory");
  if ((got & hv) == hv) check(vkMapMemory(device_, b.mem_, 0, VK_WHOLE_SIZE, 0, &b.mapped_), "vkMapMemory");
  return b;
}

Buffer& Context::staging(std::size_t bytes) {
  // Grow-only host-visible buffer reused by every upload/download (callers hold mutex_): no
  // allocation per transfer.
  if (staging_.size() < bytes || staging_.handle() == VK_NULL_HANDLE)
    staging_ = createRaw(std::max<std::size_t>(bytes, std::size_t(1) << 20), true);
  return staging_;
}

Buffer Context::createBuffer(std::size_t bytes) {
  if (bytes > max_storage_range_)
    throw InvalidInput("vulkan: buffer of " + std::to_string(bytes) + " bytes exceeds the device's maxStorageBufferRange (" +
                       std::to_string(max_storage_range_) + " bytes) on " + device_name_ + "; split the data");
  return createRaw(bytes, false);
}

void Context::submitAndWait(VkCommandBuffer cb) {
  VkSubmitInfo si{VK_STRUCTURE_TYPE_SUBMIT_INFO};
  si.commandBufferCount = 1;
  si.pCommandBuffers = &cb;
  check(vkResetFences(device_, 1, &fence_), "vkResetFences");
  check(vkQueueSubmit(queue_, 1, &si, fence_), "vkQueueSubmit");
  check(vkWaitForFences(device_, 1, &fence_, VK_TRUE, UINT64_MAX), "vkWaitForFences");
}

VkCommandBuffer Context::beginOneShot() {
  VkCommandBufferAllocateInfo ai{VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO};
  ai.commandPool = pool_;
  ai.level = VK_COMMAND_BUFFER_LEVEL_PRIMARY;
  ai.commandBufferCount = 1;
  VkCommandBuffer cb;
  check(vkAllocateCommandBuffers(device_, &ai, &cb), "vkAllocateCommandBuffers");
  VkCommandBufferBeginInfo bi{VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
  bi.flags = VK_COMMAND_BUFFER_USAGE_ONE_TIME_SUBMIT_BIT;
  vkBeginCommandBuffer(cb, &bi);
  return cb;
}

void Context::endSubmitAndFree(VkCommandBuffer cb) {
  vkEndCommandBuffer(cb);
  try {
    submitAndWait(cb);
  } catch (...) {
    vkFreeCommandBuffers(device_, pool_, 1, &cb);
    throw;
  }
  vkFreeCommandBuffers(device_, pool_, 1, &cb);
}

void Context::copyBuffer(VkBuffer src, VkBuffer dst, std::size_t bytes, std::size_t src_off, std::size_t dst_off) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  VkCommandBuffer cb = beginOneShot();
  VkBufferCopy region{src_off, dst_off, bytes};
  vkCmdCopyBuffer(cb, src, dst, 1, &region);
  endSubmitAndFree(cb);
}

Kernel& Context::kernel(const std::string& name, std::uint32_t num_buffers, std::uint32_t push_bytes,
                        std::uint32_t local_size_x, const std::vector<std::uint32_t>& spec) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  if (local_size_x > max_local_x_)
    throw InvalidInput("vulkan: workgroup width " + std::to_string(local_size_x) + " for '" + name + "' exceeds " +
                       device_name_ + "'s limit of " + std::to_string(max_local_x_));
  std::string key = local_size_x ? name + "@" + std::to_string(local_size_x) : name;
  for (std::size_t i = 0; i < spec.size(); ++i) key += "#" + std::to_string(i + 1) + "=" + std::to_string(spec[i]);
  auto it = kernels_.find(key);
  if (it != kernels_.end()) {
    if (it->second->num_buffers != num_buffers || it->second->push_bytes != push_bytes)
      throw Error("vulkan: kernel '" + name + "' requested with a different layout");
    return *it->second;
  }
  const std::uint32_t* words = nullptr;
  std::size_t nwords = 0;
  if (!detail::findEmbeddedShader(name.c_str(), &words, &nwords))
    throw Error("vulkan: no embedded shader named '" + name + "' (is shaders/" + name + ".comp in the build?)");
  auto k = std::make_unique<Kernel>();
  k->num_buffers = num_buffers;
  k->push_bytes = push_bytes;
  VkShaderModuleCreateInfo smi{VK_STRUCTURE_TYPE_SHADER_MODULE_CREATE_INFO};
  smi.codeSize = nwords * 4;
  smi.pCode = words;
  check(vkCreateShaderModule(device_, &smi, nullptr, &k->module), "vkCreateShaderModule");
  std::vector<VkDescriptorSetLayoutBinding> binds(num_buffers);
  for (std::uint32_t i = 0; i < num_buffers; ++i) {
    binds[i] = {};
    binds[i].binding = i;
    binds[i].descriptorType = VK_DESCRIPTOR_TYPE_STORAGE_BUFFER;
    binds[i].descriptorCount = 1;
    binds[i].stageFlags = VK_SHADER_STAGE_COMPUTE_BIT;
  }
  VkDescriptorSetLayoutCreateInfo dli{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_LAYOUT_CREATE_INFO};
  dli.bindingCount = num_buffers;
  dli.pBindings = binds.data();
  check(vkCreateDescriptorSetLayout(device_, &dli, nullptr, &k->set_layout), "vkCreateDescriptorSetLayout");
  VkPushConstantRange pcr{VK_SHADER_STAGE_COMPUTE_BIT, 0, push_bytes};
  VkPipelineLayoutCreateInfo pli{VK_STRUCTURE_TYPE_PIPELINE_LAYOUT_CREATE_INFO};
  pli.setLayoutCount = 1;
  pli.pSetLayouts = &k->set_layout;
  pli.pushConstantRangeCount = push_bytes ? 1 : 0;
  pli.pPushConstantRanges = push_bytes ? &pcr : nullptr;
  check(vkCreatePipelineLayout(device_, &pli, nullptr, &k->layout), "vkCreatePipelineLayout");
  VkComputePipelineCreateInfo cpi{VK_STRUCTURE_TYPE_COMPUTE_PIPELINE_CREATE_INFO};
  cpi.stage = {VK_STRUCTURE_TYPE_PIPELINE_SHADER_STAGE_CREATE_INFO};
  cpi.stage.stage = VK_SHADER_STAGE_COMPUTE_BIT;
  cpi.stage.module = k->module;
  cpi.stage.pName = "main";
  // specialization constants: 0 = the workgroup width (when given), 1.. = spec
  std::vector<std::uint32_t> spec_data(1 + spec.size(), local_size_x);
  std::vector<VkSpecializationMapEntry> spec_entries;
  if (local_size_x) spec_entries.push_back({0u, 0u, sizeof(std::uint32_t)});
  for (std::size_t i = 0; i < spec.size(); ++i) {
    spec_data[i + 1] = spec[i];
    spec_entries.push_back({std::uint32_t(i + 1), std::uint32_t(4 * (i + 1)), sizeof(std::uint32_t)});
  }
  VkSpecializationInfo spec_info{std::uint32_t(spec_entries.size()), spec_entries.data(), spec_data.size() * 4,
                                 spec_data.data()};
  if (!spec_entries.empty()) cpi.stage.pSpecializationInfo = &spec_info;
  cpi.layout = k->layout;
  check(vkCreateComputePipelines(device_, VK_NULL_HANDLE, 1, &cpi, nullptr, &k->pipeline), "vkCreateComputePipelines");
  Kernel& ref = *k;
  kernels_[key] = std::move(k);
  return ref;
}

double Context::run(const std::vector<Dispatch>& seq) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  if (seq.empty()) return 0.0;
  std::vector<VkDescriptorSet> sets(seq.size(), VK_NULL_HANDLE);
  for (std::size_t s = 0; s < seq.size(); ++s) {
    const Dispatch& d = seq[s];
    if (!d.kernel || d.buffers.size() != d.kernel->num_buffers)
      throw Error("vulkan: dispatch has " + std::to_string(d.buffers.size()) + " buffers, kernel expects " +
                  std::to_string(d.kernel ? d.kernel->num_buffers : 0));
    VkDescriptorSetAllocateInfo dai{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_ALLOCATE_INFO};
    dai.descriptorPool = desc_pool_;
    dai.descriptorSetCount = 1;
    dai.pSetLayouts = &d.kernel->set_layout;
    check(vkAllocateDescriptorSets(device_, &dai, &sets[s]), "vkAllocateDescriptorSets");
    std::vector<VkDescriptorBufferInfo> infos(d.buffers.size());
    std::vector<VkWriteDescriptorSet> writes(d.buffers.size());
    for (std::size_t i = 0; i < d.buffers.size(); ++i) {
      infos[i] = {d.buffers[i]->handle(), 0, VK_WHOLE_SIZE};
      writes[i] = {VK_STRUCTURE_TYPE_WRITE_DESCRIPTOR_SET};
      writes[i].dstSet = sets[s];
      writes[i].dstBinding = static_cast<std::uint32_t>(i);
      writes[i].descriptorCount = 1;
      writes[i].descriptorType = VK_DESCRIPTOR_TYPE_STORAGE_BUFFER;
      writes[i].pBufferInfo = &infos[i];
    }
    vkUpdateDescriptorSets(device_, static_cast<std::uint32_t>(writes.size()), writes.data(), 0, nullptr);
  }
  VkCommandBuffer cb = beginOneShot();
  if (timestamps_) {
    vkCmdResetQueryPool(cb, timestamps_, 0, 2);
    vkCmdWriteTimestamp(cb, VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT, timestamps_, 0);
  }
  for (std::size_t s = 0; s < seq.size(); ++s) {
    const Dispatch& d = seq[s];
    if (s > 0) {
      VkMemoryBarrier mb{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
      mb.srcAccessMask = VK_ACCESS_SHADER_WRITE_BIT;
      mb.dstAccessMask = VK_ACCESS_SHADER_READ_BIT | VK_ACCESS_SHADER_WRITE_BIT;
      vkCmdPipelineBarrier(cb, VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT, VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT, 0, 1, &mb, 0,
                           nullptr, 0, nullptr);
    }
    vkCmdBindPipeline(cb, VK_PIPELINE_BIND_POINT_COMPUTE, d.kernel->pipeline);
    vkCmdBindDescriptorSets(cb, VK_PIPELINE_BIND_POINT_COMPUTE, d.kernel->layout, 0, 1, &sets[s], 0, nullptr);
    if (!d.push.empty())
      vkCmdPushConstants(cb, d.kernel->layout, VK_SHADER_STAGE_COMPUTE_BIT, 0,
                         static_cast<std::uint32_t>(d.push.size()), d.push.data());
    if (d.groups_x && d.groups_y && d.groups_z) vkCmdDispatch(cb, d.groups_x, d.groups_y, d.groups_z);
  }
  if (timestamps_) vkCmdWriteTimestamp(cb, VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT, timestamps_, 1);
  VkMemoryBarrier mb{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
  mb.srcAccessMask = VK_ACCESS_SHADER_WRITE_BIT;
  mb.dstAccessMask = VK_ACCESS_HOST_READ_BIT | VK_ACCESS_TRANSFER_READ_BIT;
  vkCmdPipelineBarrier(cb, VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT,
                       VK_PIPELINE_STAGE_HOST_BIT | VK_PIPELINE_STAGE_TRANSFER_BIT, 0, 1, &mb, 0, nullptr, 0, nullptr);
  endSubmitAndFree(cb);
  vkFreeDescriptorSets(device_, desc_pool_, static_cast<std::uint32_t>(sets.size()), sets.data());
  if (!timestamps_) return -1.0;
  std::uint64_t ts[2] = {0, 0};
  if (vkGetQueryPoolResults(device_, timestamps_, 0, 2, sizeof(ts), ts, sizeof(std::uint64_t),
                            VK_QUERY_RESULT_64_BIT | VK_QUERY_RESULT_WAIT_BIT) != VK_SUCCESS)
    return -1.0;
  const std::uint64_t dt = ((ts[1] & timestamp_mask_) - (ts[0] & timestamp_mask_)) & timestamp_mask_;
  return double(dt) * timestamp_period_ns_ * 1e-6;
}

// ------------------------------------------------------------------------------------------------
Buffer& Buffer::operator=(Buffer&& o) noexcept {
  if (this != &o) {
    release();
    ctx_ = o.ctx_;
    buf_ = o.buf_;
    mem_ = o.mem_;
    size_ = o.size_;
    mapped_ = o.mapped_;
    o.ctx_ = nullptr;
    o.buf_ = VK_NULL_HANDLE;
    o.mem_ = VK_NULL_HANDLE;
    o.size_ = 0;
    o.mapped_ = nullptr;
  }
  return *this;
}

Buffer::~Buffer() { release(); }

void Buffer::release() {
  if (ctx_ && buf_ && !g_ctx_shut_down) {
    if (mapped_) vkUnmapMemory(ctx_->device_, mem_);
    vkDestroyBuffer(ctx_->device_, buf_, nullptr);
    vkFreeMemory(ctx_->device_, mem_, nullptr);
  }
  buf_ = VK_NULL_HANDLE;
  mem_ = VK_NULL_HANDLE;
  mapped_ = nullptr;
  ctx_ = nullptr;
}

void Buffer::upload(const void* src, std::size_t bytes, std::size_t offset) {
  if (bytes == 0) return;
  if (offset + bytes > size_) throw InvalidInput("vulkan: upload beyond buffer end");
  if (mapped_) {
    std::memcpy(static_cast<char*>(mapped_) + offset, src, bytes);
    return;
  }
  std::lock_guard<std::recursive_mutex> lock(ctx_->mutex_);
  Buffer& staging = ctx_->staging(bytes);
  std::memcpy(staging.mapped_, src, bytes);
  ctx_->copyBuffer(staging.buf_, buf_, bytes, 0, offset);
}

void Buffer::download(void* dst, std::size_t bytes, std::size_t offset) const {
  if (bytes == 0) return;
  if (offset + bytes > size_) throw InvalidInput("vulkan: download beyond buffer end");
  if (mapped_) {
    std::memcpy(dst, static_cast<const char*>(mapped_) + offset, bytes);
    return;
  }
  std::lock_guard<std::recursive_mutex> lock(ctx_->mutex_);
  Buffer& staging = ctx_->staging(bytes);
  ctx_->copyBuffer(buf_, staging.buf_, bytes, offset, 0);
  std::memcpy(dst, staging.mapped_, bytes);
}

void Buffer::fillZero() {
  if (mapped_) {
    std::memset(mapped_, 0, size_);
    return;
  }
  std::vector<std::uint8_t> z(size_, 0);
  upload(z.data(), size_);
}

}  // namespace vdbloc::vk
