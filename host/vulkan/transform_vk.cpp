#include <algorithm>

#include "vulkan/context.hpp"
#include "vulkan/ops.hpp"

namespace vdbloc::vk {

namespace {
struct TransformPush {  // matches shaders/transform.comp
  float m[12];
  std::uint32_t n;
  std::uint32_t pad[3];
};
}  // namespace

void transformPoints(const float* in, float* out, std::size_t n, const kern::Rigid3f& T) {
  Context& ctx = Context::get();
  Kernel& k = ctx.kernel("transform", 2, sizeof(TransformPush));
  const std::size_t max_pts = ctx.maxStorageBufferRange() / 16;
  for (std::size_t off = 0; off < n; off += max_pts) {
    const std::size_t m = std::min(max_pts, n - off);
    Buffer bin = ctx.createBuffer(m * 16), bout = ctx.createBuffer(m * 16);
    bin.upload(in + 4 * off, m * 16);
    Dispatch d;
    d.kernel = &k;
    d.buffers = {&bin, &bout};
    TransformPush pc{};
    std::copy(T.m, T.m + 12, pc.m);
    pc.n = static_cast<std::uint32_t>(m);
    d.setPush(pc);
    const std::uint32_t groups = static_cast<std::uint32_t>((m + 255) / 256);
    d.groups_x = std::min(groups, ctx.maxWorkgroupCountX());
    d.groups_y = (groups + d.groups_x - 1) / d.groups_x;
    ctx.run({d});
    bout.download(out + 4 * off, m * 16);
  }
}

}  // namespace vdbloc::vk
