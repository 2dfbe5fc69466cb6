/// @file depth_camera.hpp
/// @brief Depth images (16-bit PNG, e.g. TUM RGB-D / Kinect) to point clouds in the camera's optical
/// frame (z forward, x right, y down), with pinhole intrinsics, depth scale and range limits.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "vdbloc/core/point_cloud.hpp"

namespace vdbloc {

/// Pinhole intrinsics [pixels].
struct CameraIntrinsics {
  int width = 640;
  int height = 480;
  double fx = 525.0, fy = 525.0;
  double cx = 319.5, cy = 239.5;

  /// Reads JSON or YAML: either Open3D's format {"width", "height", "intrinsic_matrix": 9 numbers,
  /// column-major} or the keys width, height, fx, fy, cx, cy. Throws IoError / ConfigError naming the file.
  static CameraIntrinsics fromFile(const std::string& path);
  /// TUM RGB-D freiburg1 (the sequence the TUM frame comes from): 517.3, 516.5, 318.6, 255.3.
  static CameraIntrinsics tumFreiburg1();
  /// Throws InvalidInput if a focal length is not positive or the size is not positive.
  void validate() const;
};

/// A depth image: raw 16-bit values, row-major, 0 = no measurement.
struct DepthImage {
  int width = 0;
  int height = 0;
  std::vector<std::uint16_t> data;  ///< width * height values
  double stamp = 0.0;               ///< [s]
  std::uint16_t at(int u, int v) const { return data[static_cast<std::size_t>(v) * static_cast<std::size_t>(width) + static_cast<std::size_t>(u)]; }
};

/// Reads a 16-bit grayscale PNG (libpng). Throws IoError naming the file for a missing or corrupt
/// file or another pixel format (8-bit, colour).
DepthImage readDepthPng(const std::string& path);
/// Writes a 16-bit grayscale PNG (temporary file + rename). Throws IoError / InvalidInput.
void writeDepthPng(const std::string& path, const DepthImage& image);

/// Settings of depthToCloud().
struct DepthToCloudSettings {
  double depth_scale = 5000.0;  ///< raw units per metre (TUM: 5000, i.e. 0.2 mm; Kinect SDK: 1000)
  double min_depth_m = 0.5;     ///< closer measurements are dropped (Kinect: 0.5 m)
  double max_depth_m = 4.5;     ///< farther measurements are dropped (Kinect: 4.5 m)
  int stride = 1;               ///< use every stride-th pixel in u and v
};

/// What depthToCloud() kept and dropped (pixels visited with the stride).
struct DepthToCloudStats {
  std::size_t pixels = 0;
  std::size_t valid = 0;
  std::size_t no_return = 0;  ///< raw value 0
  std::size_t too_near = 0;
  std::size_t too_far = 0;
  double min_depth_m = 0.0, max_depth_m = 0.0, median_depth_m = 0.0;  ///< of the kept points
};

/// Back-projects every valid pixel: z = raw / scale, x = (u - cx) z / fx, y = (v - cy) z / fy
/// (optical frame). Throws InvalidInput if the image size differs from the intrinsics', the scale
/// is not positive or the range is empty.
PointCloud depthToCloud(const DepthImage& image, const CameraIntrinsics& K, const DepthToCloudSettings& settings = {},
                        DepthToCloudStats* stats = nullptr);

}  // namespace vdbloc
