/// @file sensor_rig.hpp
/// @brief A sensor rig: each sensor's mounting transform T_base_sensor (sensor frame -> base_link),
/// read from YAML as a 4x4 matrix or as xyz + roll/pitch/yaw, composed and inverted between frames.
///
/// YAML (keys = field names; unknown keys are a ConfigError naming the file and the key):
/// @code
///   base_frame: base_link
///   sensors:
///     - name: lidar            # 2D lidar, x forward, y left, z up
///       type: lidar2d
///       rate_hz: 40
///       xyz: [0.13, 0.0, 0.23]
///       rpy_deg: [0, 0, 0]     # or rpy: [r, p, y] in radians
///     - name: camera           # depth camera: optical frame (z forward, x right, y down)
///       type: depth_camera
///       rate_hz: 30
///       xyz: [0.145, 0.0, 0.3]
///       rpy_deg: [-90, 0, -90] # optical -> body; or T_base_sensor: [16 numbers, row-major]
/// @endcode
/// The `rig.yaml` of `vdbloc sim` datasets (`base_frame`, `lidar_frame`, `sensor:`, `T_base_lidar:`
/// with `matrix_row_major` or `translation` + `quaternion_xyzw`) is read as a one-lidar rig.
#pragma once

#include <string>
#include <vector>

#include "vdbloc/core/pose.hpp"

namespace vdbloc {

/// One mounted sensor.
struct RigSensor {
  std::string name;                            ///< unique, e.g. "camera"
  std::string type;                            ///< free text, e.g. "lidar2d", "depth_camera", "imu"
  double rate_hz = 0.0;                        ///< nominal rate (0 = unknown)
  Pose3 T_base_sensor = Pose3::Identity();     ///< p_base = T_base_sensor * p_sensor
};

/// The rig: a base frame and its sensors.
class SensorRig {
public:
  /// Reads a rig YAML file (see the file comment). Throws ConfigError naming the file and key,
  /// IoError if the file cannot be read.
  static SensorRig fromYaml(const std::string& path);
  /// Parses YAML text; `source` names it in error messages.
  static SensorRig fromYamlString(const std::string& text, const std::string& source = "<string>");
  /// The seed's ground robot: lidar2d at (0.13, 0, 0.23), camera at (0.145, 0, 0.3) in the
  /// optical convention, both level and looking forward.
  static SensorRig exampleRobot();

  /// Adds a sensor; throws InvalidInput for a duplicate or empty name or a non-rigid transform.
  void add(const RigSensor& sensor);
  const std::string& baseFrame() const noexcept { return base_frame_; }
  void setBaseFrame(const std::string& f) { base_frame_ = f; }
  const std::vector<RigSensor>& sensors() const noexcept { return sensors_; }
  bool has(const std::string& name) const noexcept;
  /// Throws InvalidInput naming the sensor if it is not on the rig.
  const RigSensor& sensor(const std::string& name) const;
  /// T_base_sensor of `name` (the base frame's own name gives identity).
  Pose3 T_base(const std::string& name) const;
  /// T_a_b: maps points of frame b into frame a, = T_base_a^-1 * T_base_b.
  Pose3 T(const std::string& a, const std::string& b) const;
  /// YAML text that fromYamlString() reads back to the same rig (4x4 matrices).
  std::string toYaml() const;

private:
  std::string base_frame_ = "base_link";
  std::vector<RigSensor> sensors_;
};

/// Parses a rigid transform from a YAML-like list: 16 numbers (row-major 4x4, last row 0 0 0 1,
/// orthonormal rotation within 1e-4, then re-orthonormalised) or 12 (row-major 3x4). Throws InvalidInput.
Pose3 rigidFromMatrix(const std::vector<double>& values);

}  // namespace vdbloc
