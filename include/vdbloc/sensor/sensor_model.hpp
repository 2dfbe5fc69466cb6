/// @file sensor_model.hpp
/// @brief Range-sensor models as data: spinning LiDARs, planar 2D scanners and depth cameras.
///
/// Frames: LiDAR and 2D scanners use x forward, y left, z up. Depth cameras use the optical frame
/// (z forward, x right, y down). Ray order is fixed and shared by the simulator and the virtual
/// scanner: spinning/planar `ray = beam * columns + column`; camera `ray = v * width + u`.
#pragma once

#include <Eigen/Core>
#include <string>
#include <string_view>
#include <vector>

namespace vdbloc {

enum class SensorKind { SpinningLidar, Planar2D, DepthCamera };

struct SensorModel {
  std::string name;                       ///< e.g. "vlp16"
  SensorKind kind = SensorKind::SpinningLidar;
  // --- spinning LiDAR / planar scanner
  std::vector<float> elevations_rad;      ///< one per beam (ring); planar: {0}
  int columns = 0;                        ///< azimuth steps over [azimuth_min, azimuth_max)
  float azimuth_min_rad = 0.f;            ///< first column's azimuth (counter-clockwise from x)
  float azimuth_max_rad = 0.f;            ///< spinning: azimuth_min + 2 pi
  // --- depth camera (pinhole, optical frame)
  int width = 0, height = 0;
  float fx = 0, fy = 0, cx = 0, cy = 0;
  // --- common
  float min_range_m = 0.1f;               ///< returns closer than this are dropped [m]
  float max_range_m = 100.f;              ///< [m]
  float range_noise_sigma_m = 0.f;        ///< simulation: Gaussian range noise [m]
  float dropout_prob = 0.f;               ///< simulation: probability a valid return is lost
  float rate_hz = 10.f;                   ///< scan (frame) rate

  std::size_t beams() const noexcept { return kind == SensorKind::DepthCamera ? static_cast<std::size_t>(height) : elevations_rad.size(); }
  std::size_t cols() const noexcept { return kind == SensorKind::DepthCamera ? static_cast<std::size_t>(width) : static_cast<std::size_t>(columns); }
  std::size_t numRays() const noexcept { return beams() * cols(); }
  /// validate() refuses models with more rays per scan than this.
  static constexpr std::size_t kMaxRays = std::size_t(1) << 24;
  /// Azimuth of a column [rad].
  float azimuth(int column) const noexcept;
  /// Unit direction of ray `i` in the sensor frame (camera: normalised pixel ray, z > 0).
  Eigen::Vector3f direction(std::size_t i) const;
  /// All directions, in ray order.
  std::vector<Eigen::Vector3f> directions() const;
  /// For a camera, range along the ray equals depth / direction.z(); this returns that factor.
  /// Throws InvalidInput if the model is inconsistent (no beams, bad ranges, NaN...).
  void validate() const;

  /// Presets: "vlp16", "os0-128", "os1-64", "utm30lx", "rplidar", "kinect".
  static SensorModel preset(std::string_view name);
  static std::vector<std::string> presetNames();
  /// YAML with the field names above (elevations in degrees as `elevations_deg`, azimuths as
  /// `azimuth_min_deg` / `azimuth_max_deg`), or `preset: NAME` plus overrides. Throws ConfigError
  /// naming the file and the key (unknown keys are errors); IoError for a missing file or a folder.
  static SensorModel fromYaml(const std::string& path);
  /// As fromYaml() on YAML text; messages name `source` (a file, or "FILE: key 'sensor'").
  static SensorModel fromYamlText(const std::string& text, const std::string& source);
  /// Accepts a preset name or a YAML path.
  static SensorModel fromNameOrFile(const std::string& name_or_path);
  std::string toYaml() const;
};

}  // namespace vdbloc
