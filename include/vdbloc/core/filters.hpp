/// @file filters.hpp
/// @brief Point-cloud filters on the CPU (TBB-parallel): voxel-grid downsampling, non-finite
/// removal, range, box and radius crops. All keep the attributes of the kept points and return a
/// new cloud; the input is never modified.
#pragma once

#include <Eigen/Core>
#include <cstddef>

#include "vdbloc/core/point_cloud.hpp"

namespace vdbloc {

/// Settings of voxelDownsample.
struct VoxelDownsampleSettings {
  std::size_t min_points_per_voxel = 1;  ///< voxels with fewer points are dropped
  bool skip_non_finite = true;           ///< true: NaN/Inf points are ignored; false: InvalidInput
};

/// Voxel-grid downsampling: one point per occupied voxel of edge `leaf_m`, at the centroid of the
/// voxel's points. Intensity, time offset are averaged; normals averaged and re-normalised (zero
/// if they cancel); ring is the ring of the voxel's first point (lowest input index).
/// Voxel keys are 64-bit integer coordinates per axis (floor(p / leaf)), so clouds of any extent
/// are filtered correctly (no packed-index overflow, unlike PCL's VoxelGrid which returns the
/// input unfiltered when its 32-bit index overflows). Output order: sorted by voxel (x, then y,
/// then z index), deterministic and independent of the thread count.
/// @throws InvalidInput if leaf_m is not positive/finite, or a point is so far that
///         p / leaf_m does not fit in 62 bits, or a non-finite point with skip_non_finite=false.
PointCloud voxelDownsample(const PointCloud& cloud, double leaf_m, const VoxelDownsampleSettings& settings = {});

/// Removes points with a non-finite x, y or z (attributes follow). Order is kept.
PointCloud removeNonFinite(const PointCloud& cloud);

/// Keeps points with min_m <= |p| <= max_m (distance from the cloud frame's origin). Non-finite
/// points are dropped. @throws InvalidInput if min_m < 0 or max_m < min_m or either is NaN.
PointCloud rangeFilter(const PointCloud& cloud, double min_m, double max_m);

/// Keeps points inside the axis-aligned box [min, max] (inclusive); `negative` keeps the outside.
/// Non-finite points are dropped. @throws InvalidInput if min > max on an axis.
PointCloud cropBox(const PointCloud& cloud, const Eigen::Vector3f& min, const Eigen::Vector3f& max,
                   bool negative = false);

/// Keeps points within `radius_m` of `center` (inclusive). Non-finite points are dropped.
PointCloud radiusCrop(const PointCloud& cloud, const Eigen::Vector3f& center, double radius_m);

}  // namespace vdbloc
