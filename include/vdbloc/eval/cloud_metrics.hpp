/// @file cloud_metrics.hpp
/// @brief Agreement between two point clouds: overlap ratio and mean deviation (nearest-neighbour
/// statistics over an exact kd-tree), as in the fusion seed's table and the localization evaluation.
///
/// Definitions (reference cloud R, other cloud O, both in the same frame):
/// - overlap ratio = |{r in R : exists o in O with ||r - o|| <= radius}| / |R|
/// - mean deviation = mean over r in R of min_o ||r - o|| (all reference points)
/// - mean inlier deviation = the same mean restricted to the overlapping reference points
/// The measure is asymmetric: swap the arguments for the other direction.
#pragma once

#include <cstddef>
#include <vector>

#include "vdbloc/core/point_cloud.hpp"

namespace vdbloc {

/// Settings of compareClouds().
struct CloudMetricsSettings {
  double overlap_radius_m = 0.1;  ///< a reference point overlaps if a neighbour lies within this [m]
  /// Nearest-neighbour distances above this are ignored for the mean deviation (e.g. parts of the
  /// reference the other cloud never saw). Infinity (default) keeps every reference point.
  double max_deviation_m = 1e30;
  int num_threads = 0;            ///< 0 = all cores (TBB)
};

/// Result of compareClouds(). Distances in metres.
struct CloudMetrics {
  std::size_t reference_points = 0;    ///< |R| (finite points)
  std::size_t other_points = 0;        ///< |O| (finite points)
  std::size_t overlapping_points = 0;  ///< reference points with a neighbour within the radius
  std::size_t deviation_points = 0;    ///< reference points entering mean_deviation_m
  double overlap_ratio = 0.0;          ///< overlapping_points / reference_points, in [0, 1]
  double mean_deviation_m = 0.0;       ///< mean NN distance of the reference points (<= max_deviation_m)
  double mean_inlier_deviation_m = 0.0;///< mean NN distance of the overlapping points only
  double median_deviation_m = 0.0;     ///< median NN distance (same set as mean_deviation_m)
  double rms_deviation_m = 0.0;        ///< root mean square NN distance (same set)
};

/// Compares `other` against `reference`. Non-finite points are skipped in both clouds.
/// Throws InvalidInput if either cloud has no finite point or the radius is not positive.
CloudMetrics compareClouds(const PointCloud& reference, const PointCloud& other,
                           const CloudMetricsSettings& settings = {});

/// Share of reference points with a neighbour in `other` within `radius_m` (see compareClouds()).
double overlapRatio(const PointCloud& reference, const PointCloud& other, double radius_m);
/// Mean nearest-neighbour distance of the reference points to `other` [m] (see compareClouds()).
double meanDeviation(const PointCloud& reference, const PointCloud& other);

/// Nearest-neighbour distance of every query point to `target` [m] (infinity for non-finite
/// query points). Throws InvalidInput if `target` has no finite point.
std::vector<float> nearestNeighbourDistances(const PointCloud& query, const PointCloud& target,
                                             int num_threads = 0);

}  // namespace vdbloc
