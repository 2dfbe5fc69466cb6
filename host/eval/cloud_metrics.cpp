#include "vdbloc/eval/cloud_metrics.hpp"

#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>

#include "eval/kdtree.hpp"
#include "vdbloc/core/errors.hpp"

namespace vdbloc {
namespace {

std::vector<Eigen::Vector3f> finitePoints(const PointCloud& c) {
  std::vector<Eigen::Vector3f> out;
  out.reserve(c.size());
  for (const auto& p : c.points)
    if (p.head<3>().allFinite()) out.push_back(p.head<3>());
  return out;
}

template <typename F>
void parallelFor(std::size_t n, int threads, F&& f) {
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1024), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) f(i);
    });
  });
}

}  // namespace

std::vector<float> nearestNeighbourDistances(const PointCloud& query, const PointCloud& target, int num_threads) {
  auto tp = finitePoints(target);
  if (tp.empty()) throw InvalidInput("nearestNeighbourDistances: target cloud has no finite point");
  const detail::KdTree3 tree(std::move(tp));
  std::vector<float> d(query.size(), std::numeric_limits<float>::infinity());
  parallelFor(query.size(), num_threads, [&](std::size_t i) {
    const Eigen::Vector3f q = query.points[i].head<3>();
    if (!q.allFinite()) return;
    float d2;
    tree.nearest(q, d2);
    d[i] = std::sqrt(d2);
  });
  return d;
}

CloudMetrics compareClouds(const PointCloud& reference, const PointCloud& other, const CloudMetricsSettings& s) {
  if (!(s.overlap_radius_m > 0.0)) throw InvalidInput("compareClouds: overlap_radius_m must be > 0");
  if (!(s.max_deviation_m > 0.0)) throw InvalidInput("compareClouds: max_deviation_m must be > 0");
  const std::size_t nref = reference.size() - std::min(reference.size(), static_cast<std::size_t>(std::count_if(
      reference.points.begin(), reference.points.end(), [](const Eigen::Vector4f& p) { return !p.head<3>().allFinite(); })));
  if (nref == 0) throw InvalidInput("compareClouds: reference cloud has no finite point");
  auto op = finitePoints(other);
  if (op.empty()) throw InvalidInput("compareClouds: other cloud has no finite point");
  CloudMetrics m;
  m.reference_points = nref;
  m.other_points = op.size();
  const std::vector<float> d = nearestNeighbourDistances(reference, other, s.num_threads);
  std::vector<double> kept;
  kept.reserve(d.size());
  double sum_in = 0.0;
  for (float x : d) {
    if (!std::isfinite(x)) continue;
    if (x <= s.overlap_radius_m) {
      ++m.overlapping_points;
      sum_in += x;
    }
    if (x <= s.max_deviation_m) kept.push_back(x);
  }
  m.overlap_ratio = static_cast<double>(m.overlapping_points) / static_cast<double>(nref);
  m.mean_inlier_deviation_m = m.overlapping_points ? sum_in / static_cast<double>(m.overlapping_points) : 0.0;
  m.deviation_points = kept.size();
  if (!kept.empty()) {
    double sum = 0.0, sq = 0.0;
    for (double x : kept) {
      sum += x;
      sq += x * x;
    }
    m.mean_deviation_m = sum / static_cast<double>(kept.size());
    m.rms_deviation_m = std::sqrt(sq / static_cast<double>(kept.size()));
    auto mid = kept.begin() + static_cast<std::ptrdiff_t>(kept.size() / 2);
    std::nth_element(kept.begin(), mid, kept.end());
    m.median_deviation_m = *mid;
  }
  return m;
}

double overlapRatio(const PointCloud& reference, const PointCloud& other, double radius_m) {
  CloudMetricsSettings s;
  s.overlap_radius_m = radius_m;
  return compareClouds(reference, other, s).overlap_ratio;
}

double meanDeviation(const PointCloud& reference, const PointCloud& other) {
  return compareClouds(reference, other).mean_deviation_m;
}

}  // namespace vdbloc
