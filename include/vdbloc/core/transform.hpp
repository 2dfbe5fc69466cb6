/// @file transform.hpp
/// @brief Rigid transformation of point clouds on the CPU, CUDA or Vulkan backend.
#pragma once

#include "vdbloc/core/backend.hpp"
#include "vdbloc/core/kernels/transform_math.hpp"
#include "vdbloc/core/point_cloud.hpp"
#include "vdbloc/core/pose.hpp"

namespace vdbloc {

/// Converts a double pose to the float 3x4 used by kernels.
kern::Rigid3f toRigid3f(const Pose3& T);

/// Transforms homogeneous float4 points: out[i] = T * in[i]. `out` may alias `in`.
/// Backend::Auto is resolved by the backend rule; an unavailable explicit backend throws.
/// @return the backend that actually ran
Backend transformPoints(const Eigen::Vector4f* in, Eigen::Vector4f* out, std::size_t n, const Pose3& T,
                        Backend backend = Backend::Cpu);

/// Returns T * cloud (points and normals, attributes copied). `T_target_source` style: the result
/// is in the frame T maps into.
PointCloud transformCloud(const PointCloud& cloud, const Pose3& T, Backend backend = Backend::Cpu);

}  // namespace vdbloc
