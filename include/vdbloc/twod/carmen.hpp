/// @file carmen.hpp
/// @brief CARMEN log reader (.clf / .log, plain, .bz2 or .gz): FLASER, RLASER, ROBOTLASER1,
/// RAWLASER1..4 and ODOM messages. Other message types (PARAM, SYNC, NEFF, TRUEPOS, NMEA...) are
/// counted and skipped; PARAM values are kept.
///
/// Message layouts (fields after the name; every message ends with `ipc_timestamp hostname
/// logger_timestamp`; `stamp` below is ipc_timestamp, which the Radish relations files use):
/// - `FLASER n r_1..r_n x y theta odom_x odom_y odom_theta` — (x, y, theta) is the laser pose
///   (corrected in *-corrected logs), odom_* the robot's raw odometry. FLASER/RLASER carry no angles:
///   a 180 deg field of view from -90 deg is assumed with increment fov / n (`CarmenOptions`).
/// - `ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode n r_1..r_n
///   m rem_1..rem_m laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv fwd side turn`
/// - `RAWLASER1 type start_angle fov resolution max_range accuracy remission_mode n r_1..r_n
///   m rem_1..rem_m` (no pose)
/// - `ODOM x y theta tv rv accel`
#pragma once

#include <cstddef>
#include <map>
#include <string>
#include <vector>

#include "vdbloc/twod/pose2.hpp"

namespace vdbloc::twod {

/// One planar laser scan.
struct LaserScan2D {
  double stamp = 0.0;               ///< ipc_timestamp [s]
  double logger_stamp = 0.0;        ///< logger_timestamp [s]
  std::string type = "FLASER";      ///< message name
  double angle_min_rad = -M_PI / 2; ///< angle of ranges[0] in the laser frame
  double angle_increment_rad = M_PI / 180.0;
  double max_range_m = 0.0;         ///< 0: unknown (FLASER)
  std::vector<float> ranges;        ///< [m]
  bool has_pose = false;            ///< laser_pose / odom valid (not for RAWLASER)
  Pose2 laser_pose;                 ///< FLASER x y theta / ROBOTLASER1 laser pose (map or odom frame)
  Pose2 odom;                       ///< robot odometry at the scan
  std::size_t line = 0;             ///< 1-based line number in the file
  double angle(std::size_t i) const noexcept { return angle_min_rad + static_cast<double>(i) * angle_increment_rad; }
};

struct OdometryMsg {
  double stamp = 0.0;  ///< [s]
  Pose2 pose;
  double tv = 0.0, rv = 0.0;
  std::size_t line = 0;
};

struct CarmenOptions {
  double flaser_fov_rad = M_PI;            ///< FLASER/RLASER field of view
  bool flaser_increment_over_n = true;     ///< increment = fov / n (true) or fov / (n - 1)
  bool strict = true;                      ///< malformed *known* messages throw (else: skipped, counted)
};

struct CarmenLog {
  std::string path;
  std::vector<LaserScan2D> scans;          ///< in file order (FLASER, ROBOTLASER1, RAWLASER*)
  std::vector<OdometryMsg> odometry;       ///< ODOM messages in file order
  std::map<std::string, std::string> params;
  std::map<std::string, std::size_t> skipped_types;  ///< unknown message name -> count
  std::size_t malformed_lines = 0;         ///< non-strict mode only
};

/// Reads a CARMEN log; `.bz2` and `.gz` are decompressed on the fly. Throws IoError
/// "<path>:<line>: <problem>" for malformed known messages (strict), unreadable or corrupt files.
CarmenLog readCarmenLog(const std::string& path, const CarmenOptions& opt = {});
/// Parses CARMEN text from memory (`name` is used in error messages).
CarmenLog parseCarmenText(const std::string& text, const std::string& name, const CarmenOptions& opt = {});
/// Whole file content, decompressing .bz2 / .gz. Throws IoError.
std::string readMaybeCompressed(const std::string& path);

/// A ground-truth relation of the Kuemmerle et al. 2009 benchmark: pose j in the frame of pose i.
struct Relation {
  double t_i = 0.0, t_j = 0.0;
  Pose2 delta;
};
/// Reads a `.relations` file (`t_i t_j x y z roll pitch yaw` per line). Throws IoError with line.
std::vector<Relation> readRelations(const std::string& path);

/// Relation errors (Kuemmerle et al. 2009): e = delta_gt^-1 * delta_est, translational error |e.t|
/// and rotational error |e.theta|.
struct RelationErrors {
  std::size_t n = 0;
  double trans_mean_m = 0, trans_std_m = 0, rot_mean_deg = 0, rot_std_deg = 0;
  double trans_max_m = 0, rot_max_deg = 0;
  std::vector<double> trans_m, rot_deg;  ///< per relation, in input order (skipped ones absent)
  std::size_t skipped = 0;               ///< relations whose stamps fall outside the trajectory
};

/// A planar trajectory (sorted stamps).
struct StampedPose2 {
  double stamp = 0.0;
  Pose2 pose;
};
/// Pose at time t by linear interpolation (angles on the short arc). `ok` false outside [front, back]
/// (beyond `tolerance_s`).
Pose2 poseAt(const std::vector<StampedPose2>& traj, double t, bool& ok, double tolerance_s = 1e-3);

/// Scores a trajectory against relations. Relations outside the trajectory are skipped (counted).
RelationErrors scoreRelations(const std::vector<StampedPose2>& est, const std::vector<Relation>& rel);
/// Summary statistics of error vectors.
RelationErrors summarize(std::vector<double> trans_m, std::vector<double> rot_deg);

/// Matches each scan of `subset` (e.g. a SLAM-corrected log with re-based stamps and fewer scans)
/// to the scan of `full` with identical ranges (compared at 1 cm), searching forward in file order.
/// Returns, per subset scan, the index into full.scans or -1.
std::vector<int> matchScansByRanges(const CarmenLog& full, const CarmenLog& subset);

/// Relations between consecutive matched reference scans (`step` apart in the reference): stamps of
/// the matched `full` scans, delta from the reference (corrected) laser poses.
std::vector<Relation> relationsFromReference(const CarmenLog& full, const CarmenLog& reference,
                                             const std::vector<int>& match, int step = 1);

/// Relative errors between consecutive matched reference scans, by scan index (robust to the
/// duplicate stamps of some raw logs): est[match[k]]^-1 est[match[k+1]] against the reference delta.
/// Pairs whose first scan index is < from are ignored.
RelationErrors referenceRelationErrors(const std::vector<StampedPose2>& est, const CarmenLog& reference,
                                       const std::vector<int>& match, int from = 0);

/// Absolute errors of `est` (one pose per `full` scan, same order) against the reference poses of
/// the matched scans (same frame: maps rendered from the corrected poses). Scans with index < from
/// are ignored.
RelationErrors absoluteErrors(const std::vector<StampedPose2>& est, const CarmenLog& reference,
                              const std::vector<int>& match, int from = 0);

}  // namespace vdbloc::twod
