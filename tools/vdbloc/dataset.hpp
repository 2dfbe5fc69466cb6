// Localization inputs for the CLI: scan folders (simulator scans/, balm_seq scan_NNN.pcd, KITTI
// .bin), the simulator's dataset folder layout, and rig.yaml (sensor model + T_base_lidar).
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "vdbloc/core/pose.hpp"
#include "vdbloc/sensor/sensor_model.hpp"

namespace vdbloc::cli {

/// Point-cloud files of a scan folder (.pcd, .ply, .bin; sorted by name). Throws IoError when the
/// folder is missing or holds no scan.
std::vector<std::string> listScans(const std::string& dir);

/// The sensor rig: sensor model and the LiDAR extrinsic in the body frame.
struct Rig {
  SensorModel sensor = SensorModel::preset("vlp16");
  Pose3 T_base_lidar = Pose3::Identity();
  bool from_file = false;
};
/// Reads rig.yaml: `sensor:` (preset name, or a mapping with SensorModel's YAML keys) and
/// `T_base_lidar:` (16 numbers row-major, or {xyz: [..], rpy: [..]} in radians, or
/// {xyz: [..], rpy_deg: [..]}, or {translation: [..], quaternion(_xyzw): [qx, qy, qz, qw]}, or
/// {matrix_row_major: [16 numbers]}, as the simulator writes).
/// Unknown top-level keys are ignored (the simulator writes more). Throws IoError / ConfigError.
Rig readRig(const std::string& path);

/// Files of the simulator's dataset folder (empty string where absent).
struct DatasetPaths {
  std::string map, map_nvdb, scans, odometry, groundtruth, rig;
};
DatasetPaths datasetPaths(const std::string& dir);

/// Stamps for n scans: from the first trajectory with exactly n poses, else k / rate_hz.
std::vector<double> scanStamps(std::size_t n, const std::vector<const Trajectory*>& candidates, double rate_hz);

/// Resident set size of this process [bytes] (from /proc/self/statm; 0 if unavailable).
std::size_t residentBytes();
/// Peak resident set size [bytes] (getrusage).
std::size_t peakResidentBytes();

}  // namespace vdbloc::cli
