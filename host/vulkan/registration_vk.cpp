// Vulkan hot paths of the registration module: NDT scoring with per-workgroup reduction
// (shaders/ndt_score.comp, one dispatch per evaluation) and the exact nearest-neighbour
// correspondence search in a voxel grid (shaders/reg_corr.comp). The target stays resident.
#include <algorithm>
#include <cstring>

#include "registration/reg_gpu.hpp"
#include "vdbloc/core/errors.hpp"
#include "vulkan/context.hpp"

namespace vdbloc::reg {

namespace {
using vk::Buffer;
using vk::Context;
using vk::Dispatch;

struct NdtPush {  // matches shaders/ndt_score.comp
  float m[12];
  float d1, d2, inv_res;
  std::uint32_t n, mask, want_hessian, pad0, pad1;
};
struct CorrPush {  // matches shaders/reg_corr.comp
  float m[12];
  float inv_cell, max_d2;
  std::uint32_t n, mask;
};

template <typename T>
Buffer upload(Context& ctx, const std::vector<T>& v) {
  const std::size_t bytes = std::max<std::size_t>(16, v.size() * sizeof(T));
  if (bytes > ctx.maxStorageBufferRange())
    throw BackendUnavailable("registration (vulkan): buffer of " + std::to_string(bytes) +
                             " bytes exceeds maxStorageBufferRange");
  Buffer b = ctx.createBuffer(bytes);
  if (!v.empty()) b.upload(v.data(), v.size() * sizeof(T));
  return b;
}

void groups(Dispatch& d, std::size_t n, std::uint32_t local, const Context& ctx) {
  const std::uint32_t g = static_cast<std::uint32_t>((n + local - 1) / local);
  d.groups_x = std::max(1u, std::min(g, ctx.maxWorkgroupCountX()));
  d.groups_y = (g + d.groups_x - 1) / d.groups_x;
}

struct VkLevel {
  Buffer means, icov, keys, vals, start, vox;
  unsigned mask = 0;
  double d1 = 0, d2 = 0, inv_res = 1;
};

class VulkanTarget final : public GpuTarget {
public:
  explicit VulkanTarget(const GpuTargetData& d) : ctx_(Context::get()) {
    if (d.ndt) {
      for (const NdtLevel& L : *d.ndt) {
        VkLevel v;
        v.means = upload(ctx_, L.means);
        v.icov = upload(ctx_, L.icov_rows);
        v.keys = upload(ctx_, L.cell_table.keys);
        v.vals = upload(ctx_, L.cell_table.values);
        v.start = upload(ctx_, L.cell_start);
        v.vox = upload(ctx_, L.cell_voxels);
        v.mask = L.cell_table.mask;
        v.d1 = L.d1;
        v.d2 = L.d2;
        v.inv_res = 1.0 / L.resolution;
        levels_.push_back(std::move(v));
      }
    }
    if (d.points && !d.points->empty()) {
      pts_host_ = d.points;
      tgt_ = upload(ctx_, *d.points);
      buildGrid(d.max_correspondence_distance_m);
    }
  }
  Backend backend() const override { return Backend::Vulkan; }

  void setSource(const std::vector<Eigen::Vector4f>& src) override {
    n_ = src.size();
    src_ = upload(ctx_, src);
    corr_ = ctx_.createBuffer(std::max<std::size_t>(16, n_ * sizeof(int)));
    groups_ = (n_ + 127) / 128;
    partial_ = ctx_.createBuffer(std::max<std::size_t>(16, groups_ * 32 * sizeof(float)));
  }

  void correspondences(const Pose3& T, double max_dist, std::vector<int>& corr) override {
    if (!pts_host_) throw InvalidInput("registration (vulkan): no target points for correspondences");
    if (max_dist != grid_cell_) buildGrid(max_dist);
    vk::Kernel& k = ctx_.kernel("reg_corr", 7, sizeof(CorrPush));
    CorrPush pc{};
    rigidRows(T, pc.m);
    pc.inv_cell = static_cast<float>(1.0 / grid_cell_);
    pc.max_d2 = static_cast<float>(max_dist * max_dist);
    pc.n = static_cast<std::uint32_t>(n_);
    pc.mask = grid_mask_;
    Dispatch d;
    d.kernel = &k;
    d.buffers = {&src_, &tgt_, &gkeys_, &gvals_, &gstart_, &gpts_, &corr_};
    d.setPush(pc);
    groups(d, n_, 128, ctx_);
    ctx_.run({d});
    corr.resize(n_);
    if (n_) corr_.download(corr.data(), n_ * sizeof(int));
  }

  kern::LinearSystem<double> ndtLinearize(int level, const Pose3& T, bool hessian) override {
    if (level < 0 || static_cast<std::size_t>(level) >= levels_.size())
      throw InvalidInput("registration (vulkan): NDT level out of range");
    VkLevel& L = levels_[static_cast<std::size_t>(level)];
    if (n_ == 0) return {};
    vk::Kernel& k = ctx_.kernel("ndt_score", 8, sizeof(NdtPush));
    NdtPush pc{};
    rigidRows(T, pc.m);
    pc.d1 = static_cast<float>(L.d1);
    pc.d2 = static_cast<float>(L.d2);
    pc.inv_res = static_cast<float>(L.inv_res);
    pc.n = static_cast<std::uint32_t>(n_);
    pc.mask = L.mask;
    pc.want_hessian = hessian ? 1u : 0u;
    Dispatch d;
    d.kernel = &k;
    d.buffers = {&src_, &L.means, &L.icov, &L.keys, &L.vals, &L.start, &L.vox, &partial_};
    d.setPush(pc);
    // exactly one workgroup per 128 points: the shader's group index addresses the record
    const std::uint32_t g = static_cast<std::uint32_t>(groups_);
    d.groups_x = std::max(1u, std::min(g, ctx_.maxWorkgroupCountX()));
    d.groups_y = (g + d.groups_x - 1) / d.groups_x;
    ctx_.run({d});
    std::vector<float> rec(groups_ * 32);
    if (groups_) partial_.download(rec.data(), rec.size() * sizeof(float));
    return sumPartials(rec, groups_);
  }

private:
  void buildGrid(double cell) {
    const PointGrid G = buildPointGrid(*pts_host_, cell);
    grid_cell_ = cell;
    grid_mask_ = G.table.mask;
    gkeys_ = upload(ctx_, G.table.keys);
    gvals_ = upload(ctx_, G.table.values);
    gstart_ = upload(ctx_, G.start);
    gpts_ = upload(ctx_, G.points);
  }

  Context& ctx_;
  std::vector<VkLevel> levels_;
  const std::vector<Eigen::Vector4f>* pts_host_ = nullptr;
  Buffer tgt_, gkeys_, gvals_, gstart_, gpts_;
  double grid_cell_ = 0.0;
  unsigned grid_mask_ = 0;
  Buffer src_, corr_, partial_;
  std::size_t n_ = 0, groups_ = 0;
};
}  // namespace

std::shared_ptr<GpuTarget> makeVulkanTarget(const GpuTargetData& data) { return std::make_shared<VulkanTarget>(data); }

}  // namespace vdbloc::reg
