/// @file trajectory_io.hpp
/// @brief Trajectory files: TUM (`t x y z qx qy qz qw`), KITTI (row-major 3x4 per line, 12
/// numbers) and BALM poses.txt (`index timestamp r11 r12 r13 tx r21 ... tz`, 14 numbers).
///
/// Readers validate every line (column count, numbers, finiteness, unit quaternions, orthonormal
/// rotations, strictly increasing stamps) and throw IoError whose message reads "<path>: line N: <problem>".
/// Writers are atomic (temporary file + rename). Lines that are empty or start with '#' are skipped.
#pragma once

#include <string>

#include "vdbloc/core/pose.hpp"

namespace vdbloc {

enum class TrajectoryFormat {
  Auto,   ///< .tum -> Tum, .kitti -> Kitti; otherwise by the column count of the first data line (8/12/14)
  Tum,    ///< t x y z qx qy qz qw
  Kitti,  ///< r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz (no stamps: see kitti_dt_s)
  Balm,   ///< index t r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz
};

const char* toString(TrajectoryFormat f) noexcept;

/// Options of readTrajectory.
struct TrajectoryReadOptions {
  TrajectoryFormat format = TrajectoryFormat::Auto;
  double quaternion_tolerance = 1e-3;  ///< max | |q| - 1 | accepted (q is then normalised)
  double rotation_tolerance = 1e-3;    ///< max |R^T R - I| entry accepted for 3x4 formats (then re-orthonormalised)
  double kitti_dt_s = 1.0;             ///< KITTI files have no stamps: stamp of line k = k * kitti_dt_s [s]
  bool require_increasing_stamps = true;  ///< stamps must strictly increase
  bool allow_empty = false;            ///< false: a file with no poses is an error
};

/// Reads a trajectory. @throws IoError naming the file and line for every problem.
Trajectory readTrajectory(const std::string& path, const TrajectoryReadOptions& options = {});
/// Same with only the format given.
inline Trajectory readTrajectory(const std::string& path, TrajectoryFormat format) {
  TrajectoryReadOptions o;
  o.format = format;
  return readTrajectory(path, o);
}

/// Detected format of a trajectory file (by extension, else by column count). @throws IoError.
TrajectoryFormat detectTrajectoryFormat(const std::string& path);

/// Writes `t x y z qx qy qz qw` lines (stamps %.9f, values %.9g). Atomic. @throws IoError/InvalidInput.
void writeTrajectoryTum(const std::string& path, const Trajectory& trajectory);
/// Writes KITTI 3x4 lines (stamps are not stored). Atomic. @throws IoError/InvalidInput.
void writeTrajectoryKitti(const std::string& path, const Trajectory& trajectory);

/// Writes by format: Kitti for Kitti (or Auto with a .kitti extension), TUM otherwise. Atomic.
void writeTrajectory(const std::string& path, const Trajectory& trajectory,
                     TrajectoryFormat format = TrajectoryFormat::Auto);

/// Total length of the translation path [m].
double pathLength(const Trajectory& trajectory) noexcept;

}  // namespace vdbloc
