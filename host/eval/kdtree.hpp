// Internal 3D kd-tree (exact nearest-neighbour and radius queries) used by the metrics, fusion and
// mapping code. Not a public header: it lives under host/ and is tested against brute force.
#pragma once

#include <Eigen/Core>

#include <algorithm>
#include <cstdint>
#include <limits>
#include <numeric>
#include <vector>

namespace vdbloc::detail {

/// Static kd-tree over a copy of the points. Median splits on the widest axis, leaves of up to
/// `leaf_size` points. Queries are const and thread-safe.
class KdTree3 {
public:
  KdTree3() = default;
  explicit KdTree3(std::vector<Eigen::Vector3f> pts, int leaf_size = 12) : pts_(std::move(pts)), leaf_(leaf_size) {
    idx_.resize(pts_.size());
    std::iota(idx_.begin(), idx_.end(), 0u);
    if (!pts_.empty()) {
      nodes_.reserve(2 * pts_.size() / static_cast<std::size_t>(leaf_) + 2);
      build(0, static_cast<std::uint32_t>(pts_.size()));
    }
  }
  std::size_t size() const noexcept { return pts_.size(); }
  const Eigen::Vector3f& point(std::uint32_t i) const { return pts_[i]; }

  /// Index of the nearest point within sqrt(max_sq) (or -1) and its squared distance.
  std::int64_t nearest(const Eigen::Vector3f& q, float& best_sq,
                       float max_sq = std::numeric_limits<float>::infinity()) const {
    best_sq = max_sq;
    std::int64_t best = -1;
    if (!nodes_.empty()) nearestRec(0, q, best_sq, best);
    return best;
  }
  /// True if some point lies within `radius` of q.
  bool anyWithin(const Eigen::Vector3f& q, float radius) const {
    float d2;
    return nearest(q, d2, radius * radius) >= 0;
  }
  /// Indices of all points within `radius` of q (appended to out).
  void radius(const Eigen::Vector3f& q, float radius, std::vector<std::uint32_t>& out) const {
    if (!nodes_.empty()) radiusRec(0, q, radius * radius, out);
  }

private:
  struct Node {
    std::uint32_t begin = 0, end = 0;  // leaf range in idx_
    std::int32_t left = -1, right = -1;
    int axis = -1;
    float split = 0.f;
    Eigen::Vector3f lo, hi;        // bounding box
  };

  std::int32_t build(std::uint32_t b, std::uint32_t e) {
    const std::int32_t id = static_cast<std::int32_t>(nodes_.size());
    Eigen::Vector3f lo = Eigen::Vector3f::Constant(std::numeric_limits<float>::infinity()), hi = -lo;
    for (std::uint32_t i = b; i < e; ++i) {
      lo = lo.cwiseMin(pts_[idx_[i]]);
      hi = hi.cwiseMax(pts_[idx_[i]]);
    }
    Node node;
    node.begin = b;
    node.end = e;
    node.lo = lo;
    node.hi = hi;
    nodes_.push_back(node);
    if (e - b <= static_cast<std::uint32_t>(leaf_)) return id;
    int axis;
    (hi - lo).maxCoeff(&axis);
    if (hi[axis] - lo[axis] <= 0.f) return id;  // all points identical: keep as leaf
    const std::uint32_t m = b + (e - b) / 2;
    std::nth_element(idx_.begin() + b, idx_.begin() + m, idx_.begin() + e,
                     [&](std::uint32_t x, std::uint32_t y) { return pts_[x][axis] < pts_[y][axis]; });
    nodes_[id].axis = axis;
    nodes_[id].split = pts_[idx_[m]][axis];
    const std::int32_t l = build(b, m);
    const std::int32_t r = build(m, e);
    nodes_[id].left = l;
    nodes_[id].right = r;
    return id;
  }
  static float boxDist2(const Node& n, const Eigen::Vector3f& q) {
    const Eigen::Vector3f d = (n.lo - q).cwiseMax(q - n.hi).cwiseMax(Eigen::Vector3f::Zero());
    return d.squaredNorm();
  }
  void nearestRec(std::int32_t id, const Eigen::Vector3f& q, float& best_sq, std::int64_t& best) const {
    const Node& n = nodes_[id];
    if (n.axis < 0) {
      for (std::uint32_t i = n.begin; i < n.end; ++i) {
        const float d2 = (pts_[idx_[i]] - q).squaredNorm();
        if (d2 < best_sq || (d2 == best_sq && best < 0)) {
          best_sq = d2;
          best = idx_[i];
        }
      }
      return;
    }
    const bool goLeft = q[n.axis] < n.split;
    const std::int32_t first = goLeft ? n.left : n.right, second = goLeft ? n.right : n.left;
    if (boxDist2(nodes_[first], q) <= best_sq) nearestRec(first, q, best_sq, best);
    if (boxDist2(nodes_[second], q) <= best_sq) nearestRec(second, q, best_sq, best);
  }
  void radiusRec(std::int32_t id, const Eigen::Vector3f& q, float r2, std::vector<std::uint32_t>& out) const {
    const Node& n = nodes_[id];
    if (boxDist2(n, q) > r2) return;
    if (n.axis < 0) {
      for (std::uint32_t i = n.begin; i < n.end; ++i)
        if ((pts_[idx_[i]] - q).squaredNorm() <= r2) out.push_back(idx_[i]);
      return;
    }
    radiusRec(n.left, q, r2, out);
    radiusRec(n.right, q, r2, out);
  }

  std::vector<Eigen::Vector3f> pts_;
  std::vector<std::uint32_t> idx_;
  std::vector<Node> nodes_;
  int leaf_ = 12;
};

}  // namespace vdbloc::detail
