// Voxel thinning for the simulator (internal): vdbloc::voxelDownsample (core/filters.hpp), one
// point per voxel at the centroid, intensity averaged, deterministic order.
#pragma once

#include "vdbloc/core/filters.hpp"

namespace vdbloc::sim::detail {
inline PointCloud voxelThin(const PointCloud& cloud, double leaf_m) { return voxelDownsample(cloud, leaf_m); }
}  // namespace vdbloc::sim::detail
