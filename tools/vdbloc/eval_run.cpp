#include "eval_run.hpp"

#include <algorithm>
#include <filesystem>

#include "dataset.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/transform.hpp"
#include "vdbloc/eval/cloud_metrics.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/localization/localizer.hpp"

namespace vdbloc::cli {

PointCloud readMapPoints(const std::string& path) {
  return LocalizationMap::load(path, /*build_level_set=*/false).points;
}

RunCloudMetrics runCloudMetrics(const std::string& map_path, const std::string& scans_dir, const Trajectory& est,
                                double radius, int max_scans) {
  return runCloudMetrics(readMapPoints(map_path), scans_dir, est, radius, max_scans);
}

RunCloudMetrics runCloudMetrics(const PointCloud& map, const std::string& scans_dir, const Trajectory& est, double radius,
                                int max_scans) {
  const auto files = listScans(scans_dir);
  const std::size_t n = std::min(files.size(), est.size());
  if (n == 0) throw InvalidInput("eval: no scan has an estimated pose");
  const std::size_t used = std::min<std::size_t>(n, std::size_t(std::max(1, max_scans)));
  RunCloudMetrics out;
  PointCloud all;
  CloudMetricsSettings s;
  s.overlap_radius_m = radius;
  ReadOptions ro;
  ro.non_finite = NonFinitePolicy::Drop;
  ro.read_attributes = false;
  ro.allow_empty = true;
  for (std::size_t u = 0; u < used; ++u) {
    const std::size_t k = used == 1 ? 0 : u * (n - 1) / (used - 1);
    PointCloud scan = readPointCloud(files[k], ro);
    if (scan.empty()) continue;
    // At most ~5000 points per scan (evenly by index): the statistics need no more.
    if (scan.size() > 5000) {
      std::vector<std::size_t> idx;
      const double stride = double(scan.size()) / 5000.0;
      for (double f = 0; f < double(scan.size()); f += stride) idx.push_back(std::size_t(f));
      scan = scan.select(idx);
    }
    all.append(transformCloud(scan, est[k].T));
    ++out.scans;
  }
  if (all.empty()) throw InvalidInput("eval: the scans used for the cloud metrics are all empty");
  // One comparison over all placed scans: the map's kd-tree is built once.
  const auto m = compareClouds(all, map, s);
  out.overlap_ratio = m.overlap_ratio;
  out.mean_deviation_m = m.mean_deviation_m;
  return out;
}

}  // namespace vdbloc::cli
