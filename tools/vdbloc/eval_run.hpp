// Cloud-agreement metrics of a localization run (scans placed at the estimated poses vs the map).
#pragma once

#include <string>

#include "vdbloc/core/point_cloud.hpp"
#include "vdbloc/core/pose.hpp"

namespace vdbloc::cli {

struct RunCloudMetrics {
  double overlap_ratio = 0.0;     ///< over all points of the scans used
  double mean_deviation_m = 0.0;  ///< over all points of the scans used
  int scans = 0;                  ///< scans used
};

/// Map points of a map file: a point cloud, or the points a .nvdb level-set map holds.
PointCloud readMapPoints(const std::string& path);

/// Places up to max_scans evenly spaced scans of `scans_dir` (scan k at estimate pose k) and
/// compares each (as the reference) against the map with compareClouds().
RunCloudMetrics runCloudMetrics(const std::string& map_path, const std::string& scans_dir, const Trajectory& estimate,
                                double overlap_radius_m, int max_scans);
/// Same with the map points already loaded.
RunCloudMetrics runCloudMetrics(const PointCloud& map, const std::string& scans_dir, const Trajectory& estimate,
                                double overlap_radius_m, int max_scans);

}  // namespace vdbloc::cli
