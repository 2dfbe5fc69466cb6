/// @file conversions.hpp
/// @brief Header-only conversions between vdbloc::PointCloud and pcl::PointCloud<PointXYZ /
/// PointXYZI / PointNormal / PointXYZINormal>. Include it only where PCL is already used: the rest
/// of vdbloc's public headers never expose PCL, and the library does not need PCL for this.
///
/// Rules ("without surprises"):
/// - toPcl: width = size(), height = 1 (unorganized); `is_dense` is true exactly when every point
///   is finite (vdbloc clouds may hold NaN only if read with NonFinitePolicy::Keep). Intensity is
///   0 when the cloud has none. The PCL header's stamp is set in microseconds from `stamp`, and
///   frame_id copied.
/// - fromPcl: organized clouds (height > 1) are flattened row by row. Non-finite points follow
///   FromPclOptions::non_finite: Error (default) throws InvalidInput naming the index of the
///   first one, Drop removes them (typical for is_dense = false clouds from sensors or
///   pcl::PassThrough with keep_organized), Keep copies them. PCL's `is_dense` flag is not
///   trusted (PCL itself leaves it stale after many operations): every point is checked.
#pragma once

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <cmath>
#include <cstdint>
#include <string>
#include <type_traits>

#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/point_cloud.hpp"

namespace vdbloc {

/// What fromPcl does with NaN/Inf points.
enum class PclNonFinite {
  Error,  ///< throw InvalidInput (default)
  Drop,   ///< skip them
  Keep,   ///< copy them as they are
};

struct FromPclOptions {
  PclNonFinite non_finite = PclNonFinite::Error;  ///< NaN/Inf handling
};

namespace pcl_detail {
template <typename P>
constexpr bool kHasIntensity = std::is_same_v<P, pcl::PointXYZI> || std::is_same_v<P, pcl::PointXYZINormal>;
template <typename P>
constexpr bool kHasNormal = std::is_same_v<P, pcl::PointNormal> || std::is_same_v<P, pcl::PointXYZINormal>;
template <typename P>
constexpr bool kSupported = std::is_same_v<P, pcl::PointXYZ> || kHasIntensity<P> || kHasNormal<P>;
}  // namespace pcl_detail

/// vdbloc -> PCL. PointT: pcl::PointXYZ, PointXYZI, PointNormal or PointXYZINormal.
template <typename PointT = pcl::PointXYZ>
pcl::PointCloud<PointT> toPcl(const PointCloud& cloud) {
  static_assert(pcl_detail::kSupported<PointT>, "toPcl: PointXYZ, PointXYZI, PointNormal, PointXYZINormal");
  cloud.validate();
  pcl::PointCloud<PointT> out;
  out.resize(cloud.size());
  bool dense = true;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const auto& p = cloud.points[i];
    PointT& q = out[i];
    q.x = p.x();
    q.y = p.y();
    q.z = p.z();
    dense = dense && std::isfinite(p.x()) && std::isfinite(p.y()) && std::isfinite(p.z());
    if constexpr (pcl_detail::kHasIntensity<PointT>) q.intensity = cloud.hasIntensity() ? cloud.intensity[i] : 0.f;
    if constexpr (pcl_detail::kHasNormal<PointT>) {
      if (cloud.hasNormals()) {
        q.normal_x = cloud.normals[i].x();
        q.normal_y = cloud.normals[i].y();
        q.normal_z = cloud.normals[i].z();
      } else {
        q.normal_x = q.normal_y = q.normal_z = 0.f;
      }
      q.curvature = 0.f;
    }
  }
  out.width = static_cast<std::uint32_t>(cloud.size());
  out.height = 1;
  out.is_dense = dense;
  out.header.frame_id = cloud.frame_id;
  out.header.stamp = cloud.stamp > 0 ? static_cast<std::uint64_t>(std::llround(cloud.stamp * 1e6)) : 0;
  return out;
}

/// PCL -> vdbloc. Intensity/normals are copied when PointT has them.
/// @throws InvalidInput for a non-finite point with PclNonFinite::Error.
template <typename PointT>
PointCloud fromPcl(const pcl::PointCloud<PointT>& in, const FromPclOptions& options = {}) {
  static_assert(pcl_detail::kSupported<PointT>, "fromPcl: PointXYZ, PointXYZI, PointNormal, PointXYZINormal");
  PointCloud out;
  out.reserve(in.size());
  out.frame_id = in.header.frame_id;
  out.stamp = static_cast<double>(in.header.stamp) * 1e-6;
  for (std::size_t i = 0; i < in.size(); ++i) {
    const PointT& q = in[i];
    if (!(std::isfinite(q.x) && std::isfinite(q.y) && std::isfinite(q.z))) {
      if (options.non_finite == PclNonFinite::Error)
        throw InvalidInput("fromPcl: point " + std::to_string(i) + " of " + std::to_string(in.size()) +
                           " is not finite (is_dense=" + (in.is_dense ? "true" : "false") +
                           "); pass FromPclOptions{PclNonFinite::Drop} to drop such points");
      if (options.non_finite == PclNonFinite::Drop) continue;
    }
    out.points.emplace_back(q.x, q.y, q.z, 1.f);
    if constexpr (pcl_detail::kHasIntensity<PointT>) out.intensity.push_back(q.intensity);
    if constexpr (pcl_detail::kHasNormal<PointT>) out.normals.emplace_back(q.normal_x, q.normal_y, q.normal_z, 0.f);
  }
  return out;
}

}  // namespace vdbloc
