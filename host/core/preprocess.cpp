// Scan preprocessing dispatch: the CPU reference (rangeFilter + voxelDownsample) or the CUDA path
// (kernels/preprocess.cu). Vulkan has no version of its own and runs the CPU reference.
#include "vdbloc/core/preprocess.hpp"

#include <climits>
#include <cmath>
#include <string>

#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/filters.hpp"
#include "vdbloc/core/kernels/voxel_math.hpp"
#if VDBLOC_WITH_CUDA
#include "cuda/preprocess_cuda.hpp"
#endif

namespace vdbloc {

namespace {

PointCloud cpuReference(const PointCloud& scan, const ScanPreprocessSettings& s) {
  PointCloud filtered = rangeFilter(scan, s.min_range_m, s.max_range_m);
  if (s.voxel_m > 0 && !filtered.empty()) return voxelDownsample(filtered, s.voxel_m);
  return filtered;
}

/// The attribute-size part of PointCloud::validate (w is checked on the kept points only, as the
/// CPU reference does).
[[maybe_unused]] void checkAttributeSizes(const PointCloud& c) {
  const std::size_t n = c.size();
  auto check = [n](std::size_t m, const char* what) {
    if (m != 0 && m != n)
      throw InvalidInput(std::string("point cloud: attribute '") + what + "' has " + std::to_string(m) + " entries for " +
                         std::to_string(n) + " points");
  };
  check(c.normals.size(), "normal");
  check(c.intensity.size(), "intensity");
  check(c.time_offset.size(), "time_offset");
  check(c.ring.size(), "ring");
}

}  // namespace

struct ScanPreprocessor::Impl {
  Backend backend = Backend::Cpu;
  Backend last = Backend::Cpu;
#if VDBLOC_WITH_CUDA
  std::unique_ptr<cuda::ScanPreprocessorCuda> dev;
#endif
};

ScanPreprocessor::ScanPreprocessor(Backend backend) : impl_(std::make_unique<Impl>()) {
  Backend b = backend == Backend::Vulkan ? Backend::Cpu : resolveBackend(backend);  // throws for an unavailable Cuda
  if (b == Backend::Vulkan) b = Backend::Cpu;  // Auto without CUDA: no Vulkan version, the CPU reference runs
  if (b == Backend::Cuda) {
#if VDBLOC_WITH_CUDA
    try {
      impl_->dev = std::make_unique<cuda::ScanPreprocessorCuda>();
    } catch (const std::runtime_error& e) {
      throw BackendUnavailable(std::string("scan preprocessing: ") + e.what());
    }
#else
    throw BackendUnavailable("scan preprocessing: this vdbloc was built without CUDA");
#endif
  }
  impl_->backend = b;
}

ScanPreprocessor::~ScanPreprocessor() = default;
ScanPreprocessor::ScanPreprocessor(ScanPreprocessor&&) noexcept = default;
ScanPreprocessor& ScanPreprocessor::operator=(ScanPreprocessor&&) noexcept = default;

Backend ScanPreprocessor::backend() const noexcept { return impl_->backend; }
Backend ScanPreprocessor::lastBackend() const noexcept { return impl_->last; }

PointCloud ScanPreprocessor::process(const PointCloud& scan, const ScanPreprocessSettings& s) {
  impl_->last = Backend::Cpu;
#if VDBLOC_WITH_CUDA
  if (impl_->backend == Backend::Cuda) {
    // The CPU reference's own checks, in its order: range, attribute sizes, leaf.
    if (!(s.min_range_m >= 0.0) || !(s.max_range_m >= s.min_range_m))
      throw InvalidInput("rangeFilter: need 0 <= min_m <= max_m, got min_m " + std::to_string(s.min_range_m) + ", max_m " +
                         std::to_string(s.max_range_m));
    checkAttributeSizes(scan);
    cuda::PreprocessParams p;
    p.lo2 = s.min_range_m * s.min_range_m;
    p.hi2 = s.max_range_m * s.max_range_m;
    p.downsample = s.voxel_m > 0;
    // Outside what the device keys hold (or an infinite leaf, which the CPU reference rejects
    // only when a point survives the range filter): the CPU reference runs, same result.
    bool device_ok = scan.size() < std::size_t(INT_MAX);
    if (p.downsample) {
      p.inv_leaf = 1.0 / s.voxel_m;
      device_ok = device_ok && std::isfinite(s.voxel_m) && kern::voxelKeyLayoutFor(s.max_range_m, s.voxel_m, &p.layout);
    }
    if (device_ok) {
      PointCloud out;
      if (impl_->dev->run(scan, p, out)) {
        impl_->last = Backend::Cuda;
        return out;
      }
    }
  }
#endif
  return cpuReference(scan, s);
}

PointCloud preprocessScan(const PointCloud& scan, double min_range_m, double max_range_m, double voxel_m, Backend backend,
                          Backend* ran) {
  ScanPreprocessor pre(backend);
  ScanPreprocessSettings s;
  s.min_range_m = min_range_m;
  s.max_range_m = max_range_m;
  s.voxel_m = voxel_m;
  PointCloud out = pre.process(scan, s);
  if (ran) *ran = pre.lastBackend();
  return out;
}

}  // namespace vdbloc
