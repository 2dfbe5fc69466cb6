/// @file point_cloud.hpp
/// @brief Point cloud with contiguous float storage suitable for direct GPU upload.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace vdbloc {

/// A point cloud in one frame. Positions are stored as homogeneous float4 (x, y, z, 1) so that
/// `points.data()` is a tightly packed `float[4*N]` array that maps 1:1 onto CUDA `float4` and
/// GLSL std430 `vec4[]`. Optional per-point attributes are empty vectors when absent, otherwise
/// they have exactly `size()` entries (see validate()).
///
/// Units: metres, seconds. `stamp` is the acquisition time of the scan in seconds.
struct PointCloud {
  std::vector<Eigen::Vector4f> points;   ///< (x, y, z, 1) [m]
  std::vector<Eigen::Vector4f> normals;  ///< optional (nx, ny, nz, 0), unit length
  std::vector<float> intensity;          ///< optional, sensor units
  std::vector<float> time_offset;        ///< optional, [s] relative to `stamp`
  std::vector<std::uint16_t> ring;       ///< optional, laser/beam index
  double stamp = 0.0;                    ///< [s]
  std::string frame_id;                  ///< e.g. "lidar", "map"

  std::size_t size() const noexcept { return points.size(); }
  bool empty() const noexcept { return points.empty(); }
  bool hasNormals() const noexcept { return !normals.empty(); }
  bool hasIntensity() const noexcept { return !intensity.empty(); }
  bool hasTimeOffset() const noexcept { return !time_offset.empty(); }
  bool hasRing() const noexcept { return !ring.empty(); }

  /// Raw float4 storage (x,y,z,1 per point).
  const float* data() const noexcept { return points.empty() ? nullptr : points.front().data(); }
  float* data() noexcept { return points.empty() ? nullptr : points.front().data(); }

  void reserve(std::size_t n);
  /// Resizes positions and every attribute that is present.
  void resize(std::size_t n);
  void clear();
  void push_back(const Eigen::Vector3f& p) { points.emplace_back(p.x(), p.y(), p.z(), 1.0f); }
  Eigen::Vector3f point(std::size_t i) const { return points[i].head<3>(); }

  /// Throws InvalidInput if an attribute's size differs from size() or w != 1.
  void validate() const;
  /// Index of the first point with a non-finite coordinate, or size() if all are finite.
  std::size_t firstNonFinite() const noexcept;
  /// Keeps the points whose indices are listed (attributes follow), in the given order.
  PointCloud select(const std::vector<std::size_t>& indices) const;
  PointCloud select(const std::vector<std::uint32_t>& indices) const;
  /// Appends another cloud; attributes present in only one of them are dropped.
  void append(const PointCloud& other);
  /// Axis-aligned bounds; returns false for an empty cloud.
  bool bounds(Eigen::Vector3f& min, Eigen::Vector3f& max) const;
  /// Names of the fields present, e.g. {"x","y","z","intensity"}.
  std::vector<std::string> fieldNames() const;
};

}  // namespace vdbloc
