/// @file knn.hpp
/// @brief KNN scan-matching localization against reference "local maps" recorded at known nodes,
/// and the planar simulator used to reproduce its room experiment.
///
/// Stage 1: keep beams whose angles match between scan and reference (angle grid of the reference),
///   polar to Cartesian, range filter [min_range_m, max_range_m].
/// Stage 2: per-beam distance to each reference local map (mean point of the repeated reference
///   scans per beam): Euclidean |d|, Manhattan |dx| + |dy|, or Mahalanobis |d| / sigma_beam with the
///   per-beam range standard deviation of the repeated reference scans.
/// Stage 3: mean over the matched beams per local map; the smallest wins. Match accuracy = share of
///   matched beams closer than `inlier_m`; below `accuracy_threshold` the scan is rotated in
///   `rotation_step_deg` steps (up to `rotation_search_deg`) and the best rotation kept.
/// Stage 4 (original): (x, y) = node position + mean displacement of the matched beam pairs.
/// Stage 4 (refined): 2D point-to-line ICP (x, y, theta) of the scan against the reference points
///   of the `refine_candidates` best nodes (the k nearest neighbours in scan space), each started
///   from its stage-3 match; the alignment with the best fitness wins.
#pragma once

#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "vdbloc/sensor/sensor_model.hpp"
#include "vdbloc/twod/carmen.hpp"
#include "vdbloc/twod/pose2.hpp"

namespace vdbloc::twod {

enum class KnnMetric { Euclidean, Mahalanobis, Manhattan };
const char* toString(KnnMetric m);
KnnMetric knnMetricFromString(const std::string& s);

/// One scan as ranges on a regular angle grid (invalid returns: NaN or <= 0).
struct RangeScan {
  double angle_min_rad = 0.0;
  double angle_increment_rad = M_PI / 180.0;
  std::vector<float> ranges;
};

/// Reference node: pose (heading is the frame of its local map) and the statistics of its scans.
struct KnnNode {
  Pose2 pose;                       ///< T_map_node
  double angle_min_rad = 0.0, angle_increment_rad = M_PI / 180.0;
  std::vector<float> mean_range;    ///< per beam, NaN when never valid
  std::vector<float> std_range;     ///< per beam range std [m]
  std::vector<float> px, py;        ///< mean endpoint per beam in the node frame (NaN invalid)
};

struct KnnSettings {
  double min_range_m = 0.15;        ///< stage 1 range filter
  double max_range_m = 6.0;
  double inlier_m = 0.10;           ///< stage 3 accuracy: beam counted as matching below this
  double accuracy_threshold = 0.90; ///< stage 3
  double rotation_step_deg = 2.0;   ///< stage 3 rotation search step
  double rotation_search_deg = 180.0;///< +- search span
  double min_std_m = 0.005;         ///< Mahalanobis: floor of the per-beam std
  int icp_iterations = 30;          ///< refined stage 4
  double icp_max_corr_m = 0.5;
  int min_matched_beams = 20;
  double min_overlap = 0.5;         ///< stage 3: a local map must match this share of the scan's valid beams
  int refine_candidates = 3;        ///< refined stage 4: ICP against the k best local maps (k-NN), best fitness wins
  static KnnSettings fromYaml(const std::string& path);
};

struct KnnResult {
  int node = -1;                    ///< matched node
  double score = 0.0;               ///< stage 3 mean distance
  double accuracy = 0.0;            ///< share of inlier beams at the chosen rotation
  double rotation_rad = 0.0;        ///< stage 3 rotation (scan relative to node)
  int matched_beams = 0;
  Pose2 pose_original;              ///< stage 4 original (theta = node heading + rotation)
  Pose2 pose_refined;               ///< stage 4 refined (ICP)
  bool icp_converged = false;       ///< ICP ran (enough correspondences)
  double icp_fitness = -1.0;        ///< share of scan points within 3 cm of the matched reference surface
  int refined_node = -1;            ///< node whose local map the refined pose was aligned to
};

class KnnLocalizer {
public:
  explicit KnnLocalizer(KnnSettings s = {}) : s_(s) {}
  /// Builds a node from repeated scans taken at `pose` (all on the same angle grid).
  static KnnNode buildNode(const Pose2& pose, const std::vector<RangeScan>& scans);
  void addNode(KnnNode n) { nodes_.push_back(std::move(n)); }
  const std::vector<KnnNode>& nodes() const { return nodes_; }
  KnnResult localize(const RangeScan& scan, KnnMetric metric) const;
  const KnnSettings& settings() const { return s_; }
  /// Saves / loads the reference set (JSON) atomically.
  void save(const std::string& path) const;
  static KnnLocalizer load(const std::string& path, KnnSettings s = {});

private:
  KnnSettings s_;
  std::vector<KnnNode> nodes_;
};

// ---------------------------------------------------------------------------------------------
/// A planar world of line segments (walls, furniture) for simulation.
struct Segment2 {
  double x0, y0, x1, y1;
};
struct World2 {
  std::vector<Segment2> segments;
  void addBox(double xmin, double ymin, double xmax, double ymax);
  /// The KNN seed room: 4 m x 12 m (x along the 12 m side), origin at a corner, some furniture.
  static World2 knnRoom();
  /// First intersection distance along a ray, or +inf.
  double cast(double x, double y, double angle) const;
};

/// Realistic planar scanner noise: Gaussian range noise sigma = sigma0 + sigma_rel * range,
/// angular jitter, dropouts, max-range cut (returns beyond max range are invalid, NaN).
struct ScanNoise {
  double sigma0_m = 0.005;          ///< RPLidar preset range noise
  double sigma_rel = 0.005;         ///< + 0.5 % of range (RPLidar A1/A2: < 1 % of range)
  double angle_jitter_deg = 0.1;
  double dropout_prob = 0.01;
};
RangeScan simulateScan(const World2& world, const Pose2& T_world_sensor, const SensorModel& sensor,
                       const ScanNoise& noise, std::mt19937_64& rng);

// ---------------------------------------------------------------------------------------------
/// Thresholds of the accuracy tables [m].
inline const std::vector<double>& knnErrorBins() {
  static const std::vector<double> b{0.01, 0.02, 0.03, 0.04, 0.05, 0.10};
  return b;
}

/// One row of the accuracy tables: one metric on one sample set.
struct KnnTableRow {
  std::string metric;
  std::string set;                    ///< "reference", "non-reference near", "non-reference between", ...
  int samples = 0;
  double classification = 0.0;        ///< share matched to the nearest node
  std::vector<double> within_original;///< share with position error <= knnErrorBins()[i], stage 4 original
  std::vector<double> within_refined; ///< same, refined stage 4 (ICP)
  double mean_err_original_m = 0, mean_err_refined_m = 0;
  double mean_yaw_err_refined_deg = 0;
  double mean_time_ms = 0;
};

/// One test sample: a scan and its true pose.
struct KnnSample {
  RangeScan scan;
  Pose2 truth;
  int nearest_node = -1;
};

/// Scores `samples` with every metric: one row per metric.
std::vector<KnnTableRow> evaluateKnn(const KnnLocalizer& loc, const std::vector<KnnSample>& samples,
                                     const std::string& set_name);

/// The room experiment of the seed (simulated RPLidar, see docs/twod.md).
struct KnnRoomSetup {
  int nodes = 10;                     ///< along the centre line, 1 m apart
  double node_spacing_m = 1.0;
  int reference_scans = 20;           ///< per node
  int reference_tests = 20;           ///< fresh scans at each node (reference samples)
  int nonref_tests = 20;              ///< per node and per non-reference set
  double near_offset_m = 0.05;        ///< "near" set: robot re-placed within this of a node
  double near_yaw_deg = 5.0;
  double between_dx_m = 0.5;          ///< "between" set: anywhere within +-0.5 m (x) ...
  double between_dy_m = 0.3;          ///< ... and +-0.3 m (y) of a node
  double between_yaw_deg = 10.0;
  std::uint64_t seed = 1;
};
struct KnnExperiment {
  KnnLocalizer localizer;
  std::vector<KnnTableRow> rows;
};
KnnExperiment runKnnRoomExperiment(const KnnRoomSetup& setup, const KnnSettings& settings,
                                   const SensorModel& sensor, const ScanNoise& noise);

/// Real-data variant on a corrected CARMEN log (poses = ground truth): nodes every `spacing_m`
/// along the trajectory (a scan becomes a node when no node with a heading within heading_tol_deg
/// lies within spacing_m: corridors driven both ways get a node per direction); its reference
/// scans are the scans within `ref_radius_m` / `ref_yaw_deg` of it (every other one; the rest are
/// the reference test samples); non-reference samples are scans between ref_radius_m and
/// `nonref_radius_m` from their nearest node (at most `max_samples` per set, evenly thinned).
struct KnnLogSetup {
  double spacing_m = 1.0;
  double heading_tol_deg = 45.0;      ///< nodes per position and driving direction; samples match nodes within this
  double ref_radius_m = 0.05;
  double ref_yaw_deg = 3.0;
  double nonref_radius_m = 0.5;
  int max_samples = 400;
};
KnnExperiment runKnnLogExperiment(const CarmenLog& corrected, const KnnLogSetup& setup, const KnnSettings& settings);
/// A CARMEN scan as a RangeScan (returns at or beyond max_range_m become invalid).
RangeScan toRangeScan(const LaserScan2D& s, double max_range_m);

}  // namespace vdbloc::twod
