// How the CLI tells trajectory files from point-cloud files (shared by info and convert).
#pragma once

#include <cctype>
#include <filesystem>
#include <string>

#include "vdbloc/core/errors.hpp"
#include "vdbloc/io/trajectory_io.hpp"

namespace vdbloc::cli {

inline std::string lowerExt(const std::string& path) {
  std::string e = std::filesystem::path(path).extension().string();
  for (char& c : e) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return e;
}

/// .tum/.kitti are trajectories; .txt/.csv are trajectories when their first data line has the
/// column count of one (8, 12 or 14 numbers), else text point clouds.
inline bool looksLikeTrajectory(const std::string& path) {
  const std::string e = lowerExt(path);
  if (e == ".tum" || e == ".kitti") return true;
  if (e != ".txt" && e != ".csv") return false;
  try {
    (void)detectTrajectoryFormat(path);
    return true;
  } catch (const IoError&) {
    return false;
  }
}

}  // namespace vdbloc::cli
