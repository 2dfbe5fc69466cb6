// Vulkan virtual scanner (shaders/raycast.comp over the same NanoVDB bytes as CPU/CUDA). The grid
// bytes (FloatGrid, then Int32Grid) are split over up to four storage buffers so that maps larger
// than one binding's range (lavapipe: maxStorageBufferRange = 128 MiB) still work; a map that needs
// more than four throws BackendUnavailable naming the sizes. VDBLOC_VK_MAX_BINDING_BYTES (a power of
// two) emulates a smaller binding range, for tests of the splitting.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstdio>
#include <cstring>
#include <string>
#include <utility>
#include <vector>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "raycast/raycast_backends.hpp"
#include "vdbloc/core/errors.hpp"
#include "vulkan/context.hpp"

namespace vdbloc::detail {
namespace {

struct RaycastPush {  // matches the push-constant block of shaders/raycast.comp
  float inv_voxel, w_m, min_cos;
  std::int32_t refine;
  std::int32_t bbox_min[4];
  std::int32_t bbox_max[4];
  std::uint32_t n_rays, n_total, ray_offset;
  std::int32_t mode;
  float min_r, max_r;
  std::uint32_t chunk_log2, igrid_offset;
  std::uint32_t first_leaf, first_lower, lower_base, use_masks;
  std::uint32_t order, dist_base;
  std::int32_t max_brushes;
  std::uint32_t vdist_base;
};
static_assert(sizeof(RaycastPush) == 112, "push constant layout");

constexpr int kMaxChunks = 4;

/// A ray count from the environment variable `name`: 64..2^30, else (unset or out of range) dflt.
std::size_t rayCountFromEnv(const char* name, std::size_t dflt) {
  const char* e = std::getenv(name);
  const unsigned long long v = e ? std::strtoull(e, nullptr, 10) : 0ull;
  return v >= 64 && v <= (1ull << 30) ? std::size_t(v) : dflt;
}

class VulkanRaycast final : public RaycastDevice {
public:
  VulkanRaycast(const void* grid, std::size_t gb, const void* igrid, std::size_t ib, std::size_t n_points)
      : ctx_(vk::Context::get()), n_points_(n_points) {
    std::size_t range = ctx_.maxStorageBufferRange();
    if (const char* e = std::getenv("VDBLOC_VK_MAX_BINDING_BYTES")) range = std::min<std::size_t>(range, std::strtoull(e, nullptr, 10));
    // chunk = largest power-of-two number of words that fits one binding
    chunk_log2_ = 0;
    while (chunk_log2_ < 30 && (std::size_t(4) << (chunk_log2_ + 1)) <= range) ++chunk_log2_;
    const std::size_t chunk_bytes = std::size_t(4) << chunk_log2_;
    const std::size_t total = gb + ib;
    const std::size_t chunks = (total + chunk_bytes - 1) / chunk_bytes;
    if (chunk_log2_ < 4 || chunks > std::size_t(kMaxChunks) || total >= (std::size_t(1) << 32))
      throw BackendUnavailable("vulkan raycast: the map's grids take " + std::to_string(total) + " bytes; the shader binds " +
                               std::to_string(kMaxChunks) + " storage buffers of at most " + std::to_string(chunk_bytes) +
                               " bytes (maxStorageBufferRange " + std::to_string(range) + " on " + ctx_.deviceName() +
                               ") and addresses < 4 GiB: use a coarser voxel, the CPU or the CUDA backend");
    std::vector<std::uint8_t> all(total);
    std::memcpy(all.data(), grid, gb);
    std::memcpy(all.data() + gb, igrid, ib);
    for (std::size_t c = 0; c < chunks; ++c) {
      const std::size_t off = c * chunk_bytes, n = std::min(chunk_bytes, total - off);
      chunks_[c] = ctx_.createBuffer(n);
      chunks_[c].upload(all.data() + off, n);
    }
    for (std::size_t c = chunks; c < std::size_t(kMaxChunks); ++c) chunks_[c] = ctx_.createBuffer(16);
    igrid_offset_ = std::uint32_t(gb);
    num_chunks_ = chunks;
    uploadMasks(grid, range);
  }

  std::size_t numChunks() const { return num_chunks_; }

  /// The march masks (kern::MarchMasks, host/raycast/virtual_scanner.cpp) as one more storage
  /// buffer: leaf words, then lower-node words. Without them (VDBLOC_VK_RAYCAST_MASKS=0, a grid
  /// without leaves, or masks larger than one binding) the shader reads the grid: same results.
  void uploadMasks(const void* grid, std::size_t range) {
    masks_ = ctx_.createBuffer(16);
    const char* e = std::getenv("VDBLOC_VK_RAYCAST_MASKS");
    if (e && std::string(e) == "0") return;
    // the voxel distances in leaves (VDBLOC_VK_RAYCAST_VDIST=0: without them, as before session 13)
    const char* ve = std::getenv("VDBLOC_VK_RAYCAST_VDIST");
    const bool vdist = !(ve && std::string(ve) == "0");
    MarchMaskStore ms;
    buildMarchMasks(grid, ms, nullptr, true, vdist);
    if (!ms.masks.leaf_neg) return;
    const std::size_t lw = ms.leaf_neg.size() * 8, nw = ms.lower_neg.size() * 8;
    // the cell distances (VDBLOC_VK_RAYCAST_DIST=0: without them, as before session 10) and the
    // voxel distances, where the binding holds them too: both, else the voxel distances alone, else
    // the cell distances alone, else neither
    const char* de = std::getenv("VDBLOC_VK_RAYCAST_DIST");
    const std::size_t d0 = (de && std::string(de) == "0") ? 0 : ms.lower_dist.size(), v0 = ms.leaf_dist.size();
    auto fits = [&](std::size_t bytes) { return bytes <= range && bytes / 4 < (std::size_t(1) << 32); };
    if (!fits(lw + nw)) return;
    std::size_t dw = 0, vw = 0;
    for (const auto& [d, v] : {std::pair{d0, v0}, {std::size_t(0), v0}, {d0, std::size_t(0)}})
      if (fits(lw + nw + d + v)) {
        dw = d;
        vw = v;
        break;
      }
    masks_ = ctx_.createBuffer(lw + nw + dw + vw);
    masks_.upload(ms.leaf_neg.data(), lw);
    masks_.upload(ms.lower_neg.data(), nw, lw);
    if (dw > 0) {
      masks_.upload(ms.lower_dist.data(), dw, lw + nw);
      dist_base_ = std::uint32_t((lw + nw) / 4);
    }
    if (vw > 0) {
      masks_.upload(ms.leaf_dist.data(), vw, lw + nw + dw);
      vdist_base_ = std::uint32_t((lw + nw + dw) / 4);
    }
    const char* base = static_cast<const char*>(grid);
    first_leaf_ = std::uint32_t(static_cast<const char*>(ms.masks.first_leaf) - base);
    first_lower_ = std::uint32_t(static_cast<const char*>(ms.masks.first_lower) - base);
    lower_base_ = std::uint32_t(lw / 4);
    use_masks_ = true;
  }
  bool usesMasks() const { return use_masks_; }

  void cast(const RayBatch& b, const RayOutputs& out) override {
    const auto t0 = std::chrono::steady_clock::now();
    const std::size_t n = b.n_poses * b.n_rays;
    if (n >= (std::size_t(1) << 32)) throw InvalidInput("vulkan raycast: more than 2^32 rays in one call");
    // poses as 3 rows of [R | t]
    Buffer(poses_, b.n_poses * 48);
    poses_.upload(b.poses, b.n_poses * 48);
    dirs_resident_.sync(b, [&] {
      Buffer(dirs_, b.n_rays * 16);
      dirs_.upload(b.dirs, b.n_rays * 16);
    });
    // rays per dispatch: as many as the output bindings hold (16 bytes per ray and binding), at
    // most slice_ (VDBLOC_VK_RAYCAST_SLICE; 2^24 by default: 64 OS0-128 scans in one dispatch). Each
    // dispatch ends with its slowest rays (grazing the ground) running nearly alone, so fewer,
    // larger dispatches leave the device idle less (until session 10 the cap was 2^20 rays)
    const std::size_t slice = std::max<std::size_t>(64, std::min<std::size_t>(slice_, ctx_.maxStorageBufferRange() / 16));
    steps_sum_ = 0.0;
    steps_max_ = 0.0;
    steps_argmax_ = 0;
    double device_ms = 0.0;  // device timestamps around the dispatches; < 0: not available
    for (std::size_t first = 0; first < n; first += slice) {
      const std::size_t m = std::min(slice, n - first);
      Buffer(out0_, m * 16);
      Buffer(out1_, m * 16);
      Buffer(out2_, m * 16);
      RaycastPush pc{};
      pc.inv_voxel = b.params.inv_voxel;
      pc.w_m = b.params.w_m;
      pc.min_cos = b.params.min_cos;
      pc.refine = b.params.refine;
      pc.max_brushes = b.params.max_brushes;
      for (int a = 0; a < 3; ++a) {
        pc.bbox_min[a] = b.params.bbox_min[a];
        pc.bbox_max[a] = b.params.bbox_max[a];
      }
      pc.n_rays = std::uint32_t(b.n_rays);
      pc.n_total = std::uint32_t(m);
      pc.ray_offset = std::uint32_t(first);
      pc.mode = b.mode;
      pc.min_r = b.min_range;
      pc.max_r = b.max_range;
      pc.chunk_log2 = chunk_log2_;
      pc.igrid_offset = (out.map_point || want_flags_) ? igrid_offset_ : 0u;
      pc.first_leaf = first_leaf_;
      pc.first_lower = first_lower_;
      pc.lower_base = lower_base_;
      pc.use_masks = use_masks_ ? 1u : 0u;
      pc.dist_base = use_masks_ ? dist_base_ : 0u;
      pc.vdist_base = use_masks_ ? vdist_base_ : 0u;
      // the refined cast's rays interleaved in groups (shaders/raycast_common.glsl, invocationRay);
      // the naive baseline casts them in order, as plain code would
      pc.order = b.mode == kern::kCastNaive ? 1u : orderFor(m);
      const std::size_t slots = pc.order > 1 ? std::size_t(pc.order) * ((m + pc.order - 1) / pc.order) : m;
      vk::Dispatch d;
      // the naive baseline is a separate shader (keeps the main one small for the JIT)
      // grids in one binding: the variant without the per-read buffer selection (same results)
      const std::string name = std::string(b.mode == kern::kCastNaive ? "raycast_naive" : "raycast") + (num_chunks_ == 1 ? "_one" : "");
      const std::uint32_t wg = b.mode == kern::kCastNaive ? 64u : wg_;  // the naive baseline: the shader's 64
      // specialization constants: 1 = the two-leaf corner reads, 2 = the pass (two passes: the
      // march to the first candidate, then the rest; shaders/raycast_main.glsl, kPass)
      const bool two_pass = b.mode != kern::kCastNaive && passesFor(m) == 2;
      std::vector<std::uint32_t> spec;
      if (b.mode != kern::kCastNaive) spec.push_back(straddleFor(m) ? 1u : 0u);
      d.buffers = {&chunks_[0], &chunks_[1], &chunks_[2], &chunks_[3], &dirs_, &poses_, &out0_, &out1_, &out2_, &masks_};
      d.setPush(pc);
      const std::uint32_t groups = std::uint32_t((slots + wg - 1) / wg);
      d.groups_x = std::min(groups, ctx_.maxWorkgroupCountX());
      d.groups_y = (groups + d.groups_x - 1) / d.groups_x;
      std::vector<vk::Dispatch> seq;
      if (two_pass) {
        for (std::uint32_t pass : {1u, 2u}) {
          std::vector<std::uint32_t> sp = spec;
          sp.push_back(pass);
          d.kernel = &ctx_.kernel(name, 10, sizeof(RaycastPush), wg == 64u ? 0u : wg, sp);
          seq.push_back(d);
        }
      } else {
        d.kernel = &ctx_.kernel(name, 10, sizeof(RaycastPush), wg == 64u ? 0u : wg, spec);
        seq.push_back(d);
      }
      const double ms = ctx_.run(seq);
      device_ms = (ms < 0.0 || device_ms < 0.0) ? -1.0 : device_ms + ms;
      // download and unpack in pieces of at most unpack_ rays (2^20: 16 MB per output binding), into
      // host copies kept across calls. Downloading a 2^24-ray dispatch whole into fresh vectors
      // (3 x 134 MB, page faults and zeroing on every call) cost more wall time than the larger
      // dispatch saved: H100, hdl_map OS0-128 x 64, 230 against 161 ms with 2^20-ray dispatches.
      for (std::size_t c0 = 0; c0 < m; c0 += unpack_) {
        const std::size_t mc = std::min(unpack_, m - c0), at = first + c0;
        o0_.resize(mc * 4);
        out0_.download(o0_.data(), mc * 16, c0 * 16);
        if (out.p_map || out.p_sensor) {
          o1_.resize(mc * 4);
          out1_.download(o1_.data(), mc * 16, c0 * 16);
        }
        if (out.normal) {
          o2_.resize(mc * 4);
          out2_.download(o2_.data(), mc * 16, c0 * 16);
        }
        const float *o0 = o0_.data(), *o1 = o1_.data(), *o2 = o2_.data();
        if (stats_ && b.mode != kern::kCastNaive) collectStats(o0_, at, mc);
        // unpack into the caller's layout, in parallel (linear in the rays; 1.8 M rays per 64-pose VLP-16 batch)
        tbb::parallel_for(tbb::blocked_range<std::size_t>(0, mc, 4096), [&](const tbb::blocked_range<std::size_t>& rg) {
          for (std::size_t j = rg.begin(); j != rg.end(); ++j) {
            const std::size_t i = at + j;
            const bool hit = o0[4 * j + 1] > 0.5f;
            if (out.hit) out.hit[i] = hit ? 1 : 0;
            if (out.range) out.range[i] = o0[4 * j];
            if (out.map_point) std::memcpy(&out.map_point[i], &o0[4 * j + 2], 4);
            if (out.steps) out.steps[i] = o0[4 * j + 3];
            if (out.p_map)
              for (int a = 0; a < 4; ++a) out.p_map[4 * i + a] = o1[4 * j + a];
            if (out.normal)
              for (int a = 0; a < 4; ++a) out.normal[4 * i + a] = o2[4 * j + a];
            if (out.p_sensor) {
              const float* ds = b.dirs + 4 * (i % b.n_rays);
              const float sl = std::sqrt(ds[0] * ds[0] + ds[1] * ds[1] + ds[2] * ds[2]);
              const float ts = hit ? o0[4 * j] / sl : 0.f;
              for (int a = 0; a < 3; ++a) out.p_sensor[4 * i + a] = hit ? ds[a] * ts : 0.f;
              out.p_sensor[4 * i + 3] = hit ? 1.f : 0.f;
            }
          }
        });
      }
    }
    if (stats_) printStats(b, n, device_ms);
    // kernel time as the CUDA backend reports it (device timers); the wall time where the queue has none
    last_ms_ = device_ms >= 0.0 ? device_ms
                                : std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  }

  void submap(const RayBatch& b, std::vector<std::uint32_t>& indices, std::size_t* hits) override {
    // ray-cast on the device, de-duplicate on the host (flags over the map points)
    std::vector<std::uint8_t> hit(b.n_rays);
    std::vector<std::int32_t> mp(b.n_rays);
    std::vector<float> range(b.n_rays);
    RayOutputs o;
    o.hit = hit.data();
    o.range = range.data();
    o.map_point = mp.data();
    RayBatch b1 = b;
    b1.mode = kern::kCastShell;
    cast(b1, o);
    *hits = hitMapPoints(hit.data(), mp.data(), b.n_rays, n_points_, indices);  // as the CPU path
  }

  double lastKernelMs() const override { return last_ms_; }

  /// VDBLOC_VK_RAYCAST_STATS=1: loop iterations per ray (out0.w), one stderr line per cast.
  void collectStats(const std::vector<float>& o0, std::size_t first, std::size_t m) {
    for (std::size_t j = 0; j < m; ++j) {
      const double st = o0[4 * j + 3];
      steps_sum_ += st;
      if (st > steps_max_) {
        steps_max_ = st;
        steps_argmax_ = first + j;
      }
    }
  }
  void printStats(const RayBatch& b, std::size_t n, double device_ms) const {
    std::fprintf(stderr, "vulkan raycast: %zu rays (%zu poses), device %.3f ms, loop steps per ray mean %.1f max %.0f (ray %zu of pose %zu)%s\n",
                 n, b.n_poses, device_ms, n ? steps_sum_ / double(n) : 0.0, steps_max_, b.n_rays ? steps_argmax_ % b.n_rays : 0,
                 b.n_rays ? steps_argmax_ / b.n_rays : 0, use_masks_ ? ", masks" : "");
  }

private:
  using VkBuf = vk::Buffer;
  void Buffer(VkBuf& b, std::size_t bytes) {  // grow-only
    if (b.size() < bytes || b.handle() == VK_NULL_HANDLE) b = ctx_.createBuffer(std::max<std::size_t>(bytes, 16));
  }
  vk::Context& ctx_;
  std::size_t n_points_;
  VkBuf chunks_[kMaxChunks];
  VkBuf poses_, dirs_, out0_, out1_, out2_, masks_;
  std::uint32_t first_leaf_ = 0, first_lower_ = 0, lower_base_ = 0, dist_base_ = 0, vdist_base_ = 0;
  bool use_masks_ = false;
  const bool stats_ = std::getenv("VDBLOC_VK_RAYCAST_STATS") != nullptr;
  const std::size_t slice_ = rayCountFromEnv("VDBLOC_VK_RAYCAST_SLICE", std::size_t(1) << 24);
  /// The refined cast's rays interleaved in G groups per dispatch of m rays (0 or 1: in order).
  /// VDBLOC_VK_RAYCAST_ORDER=G sets G for every dispatch; by default G = kOrderGroups for dispatches
  /// up to kOrderMaxRays rays, else 1 (docs/benchmarks.md, sessions 12 and 13). H100, OS0-128,
  /// kernel M rays/s, session 13 (two repetitions, same call), G = 8 against 32 / 16 / 4 / 1:
  /// hdl_map one pose 171.2-171.4 against 156.6-156.9 / 168.0-168.4 / 146.1-146.5 / 112.4, the
  /// sphere 682-683 against 636 / 628 / 642 / 724-725, the one-pose hdl_map submap kernel 0.90
  /// against 0.97-0.99 / 0.92 / 0.91 / 1.01 ms (8 is best on all three but the sphere in order;
  /// the CUDA fused kernel keeps 32, its best on hdl_map). Session 12: 64 poses in one 2^24-ray
  /// dispatch 332 in order against 182 with 32 groups (hdl_map).
  std::uint32_t orderFor(std::size_t m) const {
    if (order_env_ >= 0) return std::uint32_t(order_env_);
    return m <= kOrderMaxRays ? kOrderGroups : 1u;
  }
  static constexpr std::uint32_t kOrderGroups = 8;
  static constexpr std::size_t kOrderMaxRays = std::size_t(1) << 22;
  const long order_env_ = [] {
    const char* e = std::getenv("VDBLOC_VK_RAYCAST_ORDER");
    if (!e) return -1L;
    const long v = std::strtol(e, nullptr, 10);
    return v > 1 && v < 65536 ? v : 1L;
  }();
  /// The refined shader's two-leaf corner reads (specialization constant 1, kStraddle in
  /// shaders/raycast_main.glsl) for dispatches of m rays: on for every dispatch of the two-pass
  /// cast; in one pass on up to kOrderMaxRays rays, off above (VDBLOC_VK_RAYCAST_STRADDLE=0 / 1
  /// sets it for every dispatch). One pass, H200, OS0-128, kernel M rays/s, with against without
  /// (session 13, same call): one pose hdl_map 157.0 against 151.5, the sphere 634-636 against 597,
  /// the hdl_map submap kernel 0.97-1.00 against 1.15-1.20 ms; 64 poses (one 2^24-ray dispatch)
  /// hdl_map 459 against 474-477, the sphere 877-878 against 1,072. Two passes, 64 poses, H100
  /// (session 14, docs/benchmarks.md): hdl_map 689 against 571-577, the sphere 2,652 against 2,464.
  bool straddleFor(std::size_t m) const {
    return straddle_env_ >= 0 ? straddle_env_ != 0 : (passesFor(m) == 2 || m <= kOrderMaxRays);
  }
  const int straddle_env_ = [] {
    const char* e = std::getenv("VDBLOC_VK_RAYCAST_STRADDLE");
    return e ? (std::atoi(e) != 0 ? 1 : 0) : -1;
  }();
  /// The refined cast of a dispatch of m rays in one pass (1) or two (2, the default since session
  /// 13: the march to each ray's first candidate with the march's registers only, then the rest;
  /// specialization constant 2, kPass). VDBLOC_VK_RAYCAST_PASSES=1 / 2 sets it. H100, OS0-128, kernel
  /// M rays/s, two against one pass (same call, two repetitions): hdl_map one pose 188.7-189.2
  /// against 169.3-170.2, 64 poses 569-570 against 469-472; the sphere 1,464 against 679, 64 poses
  /// 2,448-2,449 against 1,065; the hdl_map submap kernel 0.84 against 0.90 ms; balm 64 poses
  /// VLP-16 262 against 144, OS0-128 354 against 251.
  int passesFor(std::size_t /*m*/) const { return passes_env_ == 1 ? 1 : 2; }
  const int passes_env_ = [] {
    const char* e = std::getenv("VDBLOC_VK_RAYCAST_PASSES");
    return e ? std::atoi(e) : 0;
  }();
  /// VDBLOC_VK_RAYCAST_WG: the refined shader's workgroup width (32, 64, 128, 256 or 512; 64 by
  /// default), set through the shader's specialization constant 0
  const std::uint32_t wg_ = [] {
    const char* e = std::getenv("VDBLOC_VK_RAYCAST_WG");
    const long v = e ? std::strtol(e, nullptr, 10) : 64;
    return std::uint32_t(v == 32 || v == 128 || v == 256 || v == 512 ? v : 64);
  }();
  /// VDBLOC_VK_RAYCAST_UNPACK: rays per download-and-unpack piece (2^20 by default)
  const std::size_t unpack_ = rayCountFromEnv("VDBLOC_VK_RAYCAST_UNPACK", std::size_t(1) << 20);
  std::vector<float> o0_, o1_, o2_;  ///< host copies of one piece of the outputs (reused across calls)
  double steps_sum_ = 0.0, steps_max_ = 0.0;
  std::size_t steps_argmax_ = 0;
  ResidentDirections dirs_resident_;
  std::uint32_t chunk_log2_ = 0, igrid_offset_ = 0;
  std::size_t num_chunks_ = 0;
  bool want_flags_ = false;
  double last_ms_ = 0.0;
};

}  // namespace

std::unique_ptr<RaycastDevice> makeVulkanRaycast(const void* grid, std::size_t gb, const void* igrid, std::size_t ib,
                                                 std::size_t n_points) {
  return std::make_unique<VulkanRaycast>(grid, gb, igrid, ib, n_points);
}

}  // namespace vdbloc::detail
