// One localization run over a scan folder, shared by `vdbloc localize`, `compare` and `demo`:
// reads inputs, drives the Localizer, streams DIR/trajectory.tum and DIR/per_scan.csv, writes
// DIR/summary.json (and evaluates against ground truth when given).
#pragma once

#include <array>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "vdbloc/localization/localizer.hpp"

namespace vdbloc::cli {

struct LocalizeRunOptions {
  std::string map;          ///< point cloud or .nvdb (ignored when `preloaded_map` is set)
  std::string scans;        ///< scan folder
  std::string odom;         ///< optional odometry trajectory
  std::string odom_frame = "lidar";  ///< odometry poses are of the "lidar" or the "base" frame (then T_base_lidar from the rig)
  std::string rig;          ///< optional rig.yaml (sensor model + T_base_lidar)
  std::string gt;           ///< optional ground truth (T_world_lidar) to evaluate against
  std::string out;          ///< output folder
  std::optional<std::array<double, 6>> init;  ///< x y z roll pitch yaw [m, rad]
  LocalizerConfig config;
  double level_set_voxel_m = 0.1;  ///< level set built from a point-cloud map at this voxel size
  std::size_t max_scans = 0;       ///< 0 = all
  int loop = 1;                    ///< repeat the scan sequence (re-initialised each pass) for long-run tests
  std::string ply;                 ///< optional PLY of the aligned scans (voxel 0.1 m)
  bool progress = true;            ///< progress bar on stderr (only when stderr is a terminal)
  std::string label;               ///< run name in the summary
  // --- forced failures (for measuring detection and recovery; needs --gt)
  int inject_odom_jumps = 0;       ///< odometry jumps (1-2 m sideways, 5-20 deg) at spread-out scans; persist afterwards
  int inject_kidnaps = 0;          ///< kidnappings: the scan sequence jumps `kidnap_skip` scans ahead; odometry does not see it
  int kidnap_skip = 30;            ///< scans skipped by one kidnapping
  unsigned inject_seed = 1;        ///< seed of the injection times and sizes
  int recovery_window = 10;        ///< a failure counts as recovered when the error is < 0.2 m this many scans later
  std::shared_ptr<const LocalizationMap> preloaded_map;  ///< reuse a loaded map across runs
};

/// Runs and returns summary.json's object. Throws vdbloc::Error for bad inputs.
nlohmann::json runLocalization(const LocalizeRunOptions& options);

/// Parses --init values (x y z roll pitch yaw).
std::array<double, 6> parseInit(const std::vector<double>& v);

/// Path of the running vdbloc executable (/proc/self/exe).
std::string selfExe();
/// Python interpreter for the tools/*.py scripts: $VDBLOC_PYTHON, else python3.
std::string pythonExe();
/// Runs a shell command; returns its exit status.
int runCommand(const std::string& cmd);
/// Shell-quotes one argument.
std::string shq(const std::string& s);

}  // namespace vdbloc::cli
