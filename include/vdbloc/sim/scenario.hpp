/// @file scenario.hpp
/// @brief The built-in Spot scenario as a dataset folder (what `vdbloc sim` writes and what the
/// localization, raycast and evaluation code read). Format: docs/sim.md and README.txt in the folder.
///
///   DIR/map.pcd          prior map (terrestrial laser scanner survey), world frame, binary PCD x y z intensity
///   DIR/scans/NNNNNN.pcd one LiDAR scan per index (000000, 000001, ...), sensor frame, binary PCD
///                        x y z intensity time ring (time = per-point offset from the scan stamp [s])
///   DIR/groundtruth.tum  true T_world_lidar per scan (TUM: t x y z qx qy qz qw), stamps = scan stamps
///   DIR/odometry.tum     leg odometry as T_world_lidar, same stamps, equal to the truth at the first scan
///   DIR/rig.yaml         `sensor:` (SensorModel::toYaml) and `T_base_lidar:` (extrinsic)
///   DIR/sensor.yaml      the sensor model alone (SensorModel::fromYaml reads it)
///   DIR/scenario.yaml    seed, every setting, counts and the scanner stations
///   DIR/README.txt       this format, in words
///
/// The folder is generated in a temporary sibling folder and renamed into place at the end, so a
/// crash or error never leaves a partial dataset.
#pragma once

#include <cstdint>
#include <functional>
#include <string>

#include "vdbloc/sim/sensors.hpp"
#include "vdbloc/sim/site.hpp"
#include "vdbloc/sim/spot.hpp"

namespace vdbloc::sim {

/// Everything that defines a scenario (scenario.yaml lists these fields).
struct ScenarioSettings {
  std::uint64_t seed = 1;            ///< one seed drives the site, the survey noise, the gait phase, odometry and scan noise
  int scans = 200;                   ///< number of scans; 0 = as many as the route allows
  int stride = 1;                    ///< keep every stride-th sensor frame (1 = every frame at the sensor rate)
  std::string sensor = "vlp16";      ///< preset name or sensor YAML path
  bool changes = false;              ///< moved/removed/new boxes and walking people at scan time (not in the map)
  double start_stamp_s = 1000.0;     ///< stamp of the first scan [s]
  bool overwrite = false;            ///< replace an existing output folder
  SiteSettings site;                 ///< procedural site
  SpotSettings spot;                 ///< walking robot and LiDAR mount
  OdometrySettings odometry;         ///< leg-odometry drift model
  SurveySettings survey;             ///< prior-map survey
  ScanSettings scan;                 ///< LiDAR simulation (motion distortion off by default)
};

/// What was generated.
struct ScenarioSummary {
  std::string out_dir;
  std::size_t map_points = 0;
  std::size_t stations = 0;
  std::size_t scans = 0;
  std::size_t scan_points_total = 0;
  std::size_t scan_points_min = 0, scan_points_max = 0;
  std::size_t primitives = 0;
  double route_length_m = 0;         ///< whole route
  double route_duration_s = 0;       ///< whole route at the speed profile
  double trajectory_length_m = 0;    ///< ground-truth path covered by the scans
  double odometry_final_error_m = 0; ///< |odometry - ground truth| translation at the last scan
  double survey_s = 0, scans_s = 0, total_s = 0;  ///< wall-clock timings
};

/// Progress: stage ("survey", "scans", "write") and fraction done in [0, 1].
using ScenarioProgressFn = std::function<void(const std::string& stage, double fraction)>;

/// Generates the dataset folder. @throws InvalidInput for bad settings (e.g. more scans than the
/// route holds), IoError if the folder exists (unless overwrite) or cannot be written.
ScenarioSummary generateScenario(const std::string& out_dir, const ScenarioSettings& settings,
                                 const ScenarioProgressFn& progress = {});

/// Reads ScenarioSettings from YAML whose keys equal the field names (nested by struct: `site:`,
/// `spot:` (with `T_base_lidar: {translation, quaternion_xyzw}`), `odometry:`, `survey:`, `scan:`).
/// Missing keys keep their defaults. A dataset's scenario.yaml is accepted as is (its
/// `format_version` and `generated:` entries are ignored), so `vdbloc sim --config DIR/scenario.yaml`
/// regenerates the same folder. @throws ConfigError naming the file and the key (unknown keys too).
ScenarioSettings loadScenarioSettings(const std::string& yaml_path);

/// Number of sensor frames the route holds at the given stride (upper bound of `scans`).
std::size_t maxScans(const ScenarioSettings& settings);

/// The scene at scan time for scan stamp t (relative to the first scan): with changes, moved boxes
/// and walking people; else the map-time site. Exposed for tests and tools.
std::vector<Primitive> sceneAtScanTime(const Site& site, const ScenarioSettings& settings, double t_rel);

}  // namespace vdbloc::sim
