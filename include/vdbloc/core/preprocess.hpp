/// @file preprocess.hpp
/// @brief Scan preprocessing (range filter + voxel downsampling) on the CPU or on the GPU.
///
/// The result is defined by the CPU reference `voxelDownsample(rangeFilter(scan, min, max), leaf)`
/// with default VoxelDownsampleSettings (vdbloc/core/filters.hpp): one point per occupied voxel
/// at the centroid of its points, intensity and time offset averaged, normals averaged and
/// re-normalised, ring of the voxel's first point, output sorted by voxel (x, then y, then z).
/// The CUDA path computes the same thing on the device (kernels/preprocess.cu: voxel keys, a
/// stable radix sort, one reduction per voxel run with double sums in input order); the parity
/// test tests/gpu/test_preprocess_cuda.cpp holds it to the CPU. There is no Vulkan version:
/// Backend::Vulkan runs the CPU reference (and reports Backend::Cpu).
#pragma once

#include <memory>

#include "vdbloc/core/backend.hpp"
#include "vdbloc/core/point_cloud.hpp"

namespace vdbloc {

/// Settings of the scan preprocessing (LocalizerConfig's scan_* fields).
struct ScanPreprocessSettings {
  double min_range_m = 0.5;   ///< points closer than this are dropped [m]
  double max_range_m = 80.0;  ///< points farther than this are dropped [m]
  double voxel_m = 0.25;      ///< voxel edge of the downsampling; <= 0: range filter only [m]
};

/// Preprocesses scan after scan on one backend. The CUDA backend keeps its device buffers, pinned
/// host buffers and stream across calls (they grow to the largest scan seen), so a scan costs no
/// allocation once warm. Not thread-safe: one object per pipeline.
class ScanPreprocessor {
public:
  /// `backend`: Cpu, Cuda, Vulkan (runs on the CPU) or Auto (CUDA when a device answers, else CPU).
  /// @throws BackendUnavailable for Cuda when the library is built without CUDA or no device answers.
  explicit ScanPreprocessor(Backend backend = Backend::Cpu);
  ~ScanPreprocessor();
  ScanPreprocessor(ScanPreprocessor&&) noexcept;
  ScanPreprocessor& operator=(ScanPreprocessor&&) noexcept;
  ScanPreprocessor(const ScanPreprocessor&) = delete;
  ScanPreprocessor& operator=(const ScanPreprocessor&) = delete;

  /// The range-filtered, voxel-downsampled scan (stamp and frame_id kept).
  /// @throws InvalidInput like rangeFilter / voxelDownsample (bad range or leaf, attribute sizes
  ///         that differ from the point count, a kept point with w != 1).
  PointCloud process(const PointCloud& scan, const ScanPreprocessSettings& settings);

  /// The backend this object runs on: Cpu or Cuda (never Auto or Vulkan).
  Backend backend() const noexcept;
  /// The backend that ran the last process(): Cpu also on a CUDA object when the settings fall
  /// outside what the device keys can hold (max_range_m / voxel_m >= 2^20 or not finite; the CPU
  /// reference is then run instead, same result).
  Backend lastBackend() const noexcept;

private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// One-shot form of ScanPreprocessor (allocates its buffers per call; keep a ScanPreprocessor
/// for a stream of scans). `ran` (optional) receives the backend that ran.
PointCloud preprocessScan(const PointCloud& scan, double min_range_m, double max_range_m, double voxel_m,
                          Backend backend = Backend::Cpu, Backend* ran = nullptr);

}  // namespace vdbloc
