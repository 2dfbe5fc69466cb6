// Internal: the CUDA scan preprocessing (kernels/preprocess.cu, VDBLOC_WITH_CUDA only).
#pragma once
#include <memory>

#include "vdbloc/core/kernels/voxel_math.hpp"
#include "vdbloc/core/point_cloud.hpp"

namespace vdbloc::cuda {

/// What one scan is preprocessed with (validated by the host wrapper, host/core/preprocess.cpp).
struct PreprocessParams {
  double lo2 = 0, hi2 = 0;      ///< squared range bounds [m^2]
  bool downsample = true;       ///< false: range filter only
  double inv_leaf = 1;          ///< 1 / voxel edge [1/m]
  kern::VoxelKeyLayout layout;  ///< voxel key packing (downsample only)
};

/// Device buffers, pinned host buffers and one stream kept across scans (grow-only).
class ScanPreprocessorCuda {
public:
  ScanPreprocessorCuda();  ///< creates the stream; throws std::runtime_error on CUDA errors
  ~ScanPreprocessorCuda();
  ScanPreprocessorCuda(const ScanPreprocessorCuda&) = delete;
  ScanPreprocessorCuda& operator=(const ScanPreprocessorCuda&) = delete;

  /// Range filter (+ voxel downsampling) of `scan` (attribute sizes already checked) into `out`.
  /// Returns false, `out` untouched, when a kept point's voxel index fell outside p.layout (the
  /// caller then runs the CPU reference). Throws InvalidInput when a kept point has w != 1,
  /// std::runtime_error on CUDA errors.
  bool run(const PointCloud& scan, const PreprocessParams& p, PointCloud& out);

private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace vdbloc::cuda
