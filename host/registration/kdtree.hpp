// Internal: the registration module's kd-tree over float4 point arrays (exact nearest neighbour
// within a radius, optionally warm-started from a hint, and exact k nearest).
//
// Why not the shared nanoflann tree (host/core/kdtree.hpp): registration queries the same small
// trees (a few thousand to 100k points) millions of times, and the profile (docs/registration.md,
// "CPU performance") showed nanoflann's index indirection (points read through an index array and
// a dataset adaptor, in input order) and its unbounded nearest search dominating GICP. This tree
// stores the points reordered in leaf order (16 bytes each: x, y, z, original index), descends
// without recursion limits of its own (explicit stack), prunes with the incremental
// distance-to-cell bound of Arya & Mount, and starts the nearest search from a caller-given bound
// (the correspondence radius, or the distance to the previous correspondence, which is exact: a
// point closer than the hint is still found). Queries are const and thread-safe.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

namespace vdbloc::reg {

class KdTree {
public:
  /// A point in leaf order: coordinates and original index.
  struct Pt {
    float x, y, z;
    std::uint32_t idx;
  };
  KdTree() = default;
  /// Builds over pts[0..n) (copied). Leaves hold at most `leaf_size` points.
  void build(const Eigen::Vector4f* pts, std::size_t n, int leaf_size = 12) {
    nodes_.clear();
    pts_.resize(n);
    for (std::size_t i = 0; i < n; ++i)
      pts_[i] = Pt{pts[i].x(), pts[i].y(), pts[i].z(), static_cast<std::uint32_t>(i)};
    leaf_size_ = std::max(1, leaf_size);
    if (n == 0) return;
    nodes_.reserve(2 * (n / static_cast<std::size_t>(leaf_size_) + 1) + 1);
    nodes_.push_back({});
    buildNode(0, 0, static_cast<std::uint32_t>(n));
  }
  std::size_t size() const noexcept { return pts_.size(); }
  /// Original index of the point at leaf-order position `pos` (visiting points in this order
  /// keeps successive queries close in space and in memory).
  std::uint32_t indexAt(std::size_t pos) const { return pts_[pos].idx; }
  bool empty() const noexcept { return pts_.empty(); }

  /// Nearest point closer than sqrt(max_d2); returns its index or -1 and sets *out_d2 (max_d2
  /// when none). `hint` (or -1): an index whose distance seeds the search bound; the result is the
  /// same exact nearest neighbour as without the hint (up to ties in distance).
  int nearest(const Eigen::Vector3f& q, float max_d2, float* out_d2, int hint = -1) const {
    float best_d2 = max_d2;
    int best = -1;
    if (hint >= 0 && static_cast<std::size_t>(hint) < pts_.size()) {
      const Pt& h = pts_[static_cast<std::size_t>(inverse(hint))];
      const float d2 = dist2(h, q);
      if (d2 < max_d2) {
        best_d2 = d2;
        best = hint;
      }
    }
    if (!nodes_.empty()) {
      Nearest r{best_d2, best};
      search(q, r);
      best_d2 = r.d2;
      best = r.idx;
    }
    if (out_d2) *out_d2 = best_d2;
    return best;
  }

  /// k nearest closer than sqrt(max_d2) (sorted ascending); returns how many were found (< k
  /// only when fewer than k points are closer than that).
  int knn(const Eigen::Vector3f& q, int k, int* idx, float* d2,
          float max_d2 = std::numeric_limits<float>::infinity()) const {
    if (nodes_.empty() || k <= 0) return 0;
    Knn r{k, 0, idx, d2, max_d2, pts_.data()};
    search(q, r);
    for (int j = 0; j < r.count; ++j) idx[j] = static_cast<int>(pts_[static_cast<std::size_t>(idx[j])].idx);
    return r.count;
  }

  /// Candidates kept per query by nearestCached().
  static constexpr int kCacheK = 6;
  /// Margin of the candidate lists [m]: a list stays exact while its query moves less than about
  /// this (ICP steps near convergence move points by millimetres to centimetres).
  static constexpr float kCacheMargin = 0.04f;
  /// A query that moved more than this since its last search (early, large ICP steps) is answered
  /// by a plain (hinted) search without building a list, which would not survive the next step.
  static constexpr float kCacheBuildMove = 0.1f;
  /// State of one moving query for nearestCached() (value-initialised = empty).
  struct Cache {
    Eigen::Vector3f q0 = Eigen::Vector3f::Zero();  ///< query of the last tree search
    bool searched = false;                         ///< q0 and last are set
    int last = -1;                                 ///< last answer (hint for the next search)
    float valid_m = -1.f;                          ///< the list is exact while |q - q0| < valid_m
    int count = 0;
    std::uint32_t pos[kCacheK] = {};               ///< tree positions of the candidates
  };

  /// The same exact answer as nearest(q, max_d * max_d) for a query that moves a little between
  /// calls (the transformed source point of successive ICP iterations). A search at q0 may keep
  /// the candidates closer than rho = min(hint distance, max_d) + 2 kCacheMargin (at most
  /// kCacheK: then rho is the kCacheK-th distance), so that the list holds every point closer
  /// than rho to q0. For a later query q with delta = |q - q0|, every point outside the list is
  /// at least rho - delta from q, while the answer (if any) is closer than min(max_d, d1 + delta)
  /// (d1: the list's nearest at q0). Scanning the list is therefore exact when
  /// delta < rho - max_d or 2 delta < rho - d1; otherwise the tree is searched again.
  /// `valid_m` keeps a 1e-4 m margin for float rounding.
  int nearestCached(const Eigen::Vector3f& q, float max_d, Cache& c, float* out_d2 = nullptr) const {
    const float max_d2 = max_d * max_d;
    float best_d2 = max_d2;
    int best = -1;
    if (c.valid_m > 0.f && (q - c.q0).squaredNorm() < c.valid_m * c.valid_m) {
      for (int j = 0; j < c.count; ++j) {
        const Pt& p = pts_[c.pos[j]];
        const float d = dist2(p, q);
        if (d < best_d2) {
          best_d2 = d;
          best = static_cast<int>(p.idx);
        }
      }
      c.last = best;
      if (out_d2) *out_d2 = best_d2;
      return best;
    }
    const bool small_move = c.searched && (q - c.q0).squaredNorm() < kCacheBuildMove * kCacheBuildMove;
    if (!small_move || nodes_.empty()) {
      best = nearest(q, max_d2, &best_d2, c.last);
      c.count = 0;
      c.valid_m = -1.f;
    } else {
      float dh = max_d;
      if (c.last >= 0) dh = std::min(dh, std::sqrt(dist2(pts_[inverse(c.last)], q)));
      const float bound = dh + 2.f * kCacheMargin;
      int pos[kCacheK];
      float d2[kCacheK];
      Knn r{kCacheK, 0, pos, d2, bound * bound, pts_.data()};
      search(q, r);
      c.count = r.count;
      for (int j = 0; j < r.count; ++j) c.pos[j] = static_cast<std::uint32_t>(pos[j]);
      const float rho = r.count == kCacheK ? std::sqrt(d2[kCacheK - 1]) : bound;
      float valid = rho - max_d;
      if (r.count > 0) valid = std::max(valid, 0.5f * (rho - std::sqrt(d2[0])));
      c.valid_m = valid - 1e-4f;
      if (r.count > 0 && d2[0] < max_d2) {
        best_d2 = d2[0];
        best = static_cast<int>(pts_[static_cast<std::size_t>(pos[0])].idx);
      }
    }
    c.q0 = q;
    c.searched = true;
    c.last = best;
    if (out_d2) *out_d2 = best_d2;
    return best;
  }

private:
  struct Node {
    float split = 0.f;
    int dim = -1;            // -1: leaf
    std::uint32_t a = 0, b = 0;  // leaf: point range [a, b); inner: children a (low side), b (high side)
  };
  static float dist2(const Pt& p, const Eigen::Vector3f& q) {
    const float dx = p.x - q.x(), dy = p.y - q.y(), dz = p.z - q.z();
    return dx * dx + dy * dy + dz * dz;
  }
  static float coord(const Pt& p, int d) { return d == 0 ? p.x : (d == 1 ? p.y : p.z); }

  // position of original index i in pts_ (for the hint of nearest())
  std::uint32_t inverse(int i) const { return inv_[static_cast<std::size_t>(i)]; }

  void buildNode(std::uint32_t node, std::uint32_t a, std::uint32_t b) {
    if (b - a <= static_cast<std::uint32_t>(leaf_size_)) {
      nodes_[node] = Node{0.f, -1, a, b};
      if (node == 0) finishBuild();
      return;
    }
    float lo[3] = {std::numeric_limits<float>::max(), std::numeric_limits<float>::max(),
                   std::numeric_limits<float>::max()};
    float hi[3] = {-lo[0], -lo[1], -lo[2]};
    for (std::uint32_t i = a; i < b; ++i) {
      const Pt& p = pts_[i];
      lo[0] = std::min(lo[0], p.x), hi[0] = std::max(hi[0], p.x);
      lo[1] = std::min(lo[1], p.y), hi[1] = std::max(hi[1], p.y);
      lo[2] = std::min(lo[2], p.z), hi[2] = std::max(hi[2], p.z);
    }
    int dim = 0;
    for (int d = 1; d < 3; ++d)
      if (hi[d] - lo[d] > hi[dim] - lo[dim]) dim = d;
    const std::uint32_t mid = a + (b - a) / 2;
    std::nth_element(pts_.begin() + a, pts_.begin() + mid, pts_.begin() + b,
                     [dim](const Pt& u, const Pt& v) { return coord(u, dim) < coord(v, dim); });
    const float split = coord(pts_[mid], dim);
    const auto c0 = static_cast<std::uint32_t>(nodes_.size());
    nodes_.push_back({});
    nodes_.push_back({});
    nodes_[node] = Node{split, dim, c0, c0 + 1};
    // low side [a, mid) has coord <= split, high side [mid, b) has coord >= split
    buildNode(c0, a, mid);
    buildNode(c0 + 1, mid, b);
    if (node == 0) finishBuild();
  }
  void finishBuild() {
    inv_.resize(pts_.size());
    for (std::size_t i = 0; i < pts_.size(); ++i) inv_[pts_[i].idx] = static_cast<std::uint32_t>(i);
  }

  struct Nearest {
    float d2;
    int idx;
    float bound() const { return d2; }
    void leaf(const Pt* p, const Pt* e, const Eigen::Vector3f& q) {
      for (; p != e; ++p) {
        const float d = dist2(*p, q);
        if (d < d2) {
          d2 = d;
          idx = static_cast<int>(p->idx);
        }
      }
    }
  };
  struct Knn {
    int k, count;
    int* idx;
    float* d2;
    float max_d2;
    const Pt* base;
    float bound() const { return count < k ? max_d2 : d2[k - 1]; }
    void leaf(const Pt* p, const Pt* e, const Eigen::Vector3f& q) {
      float worst = bound();
      for (; p != e; ++p) {
        const float d = dist2(*p, q);
        if (!(d < worst)) continue;
        int j = count < k ? count++ : k - 1;
        while (j > 0 && d2[j - 1] > d) {
          d2[j] = d2[j - 1];
          idx[j] = idx[j - 1];
          --j;
        }
        d2[j] = d;
        idx[j] = static_cast<int>(p - base);  // tree position (mapped to the index by the caller)
        worst = bound();
      }
    }
  };

  // Depth-first search, near child first; the far child is visited when the incremental
  // squared distance from q to its cell (Arya & Mount) is below the current bound.
  template <typename R>
  void search(const Eigen::Vector3f& q, R& r) const {
    struct Item {
      std::uint32_t node;
      float mind2;
      float off[3];
    };
    Item stack[128];
    int top = 0;
    stack[top++] = Item{0, 0.f, {0.f, 0.f, 0.f}};
    while (top > 0) {
      Item it = stack[--top];
      if (!(it.mind2 < r.bound())) continue;
      for (;;) {
        const Node& nd = nodes_[it.node];
        if (nd.dim < 0) {
          r.leaf(pts_.data() + nd.a, pts_.data() + nd.b, q);
          break;
        }
        const float diff = q[nd.dim] - nd.split;
        const std::uint32_t near = diff < 0.f ? nd.a : nd.b;
        const std::uint32_t far = diff < 0.f ? nd.b : nd.a;
        // far cell: the distance along nd.dim is at least |diff|
        Item f = it;
        f.node = far;
        f.mind2 = it.mind2 - it.off[nd.dim] * it.off[nd.dim] + diff * diff;
        f.off[nd.dim] = diff;
        if (f.mind2 < r.bound() && top < 128) stack[top++] = f;
        it.node = near;
      }
    }
  }

  std::vector<Pt> pts_;
  std::vector<std::uint32_t> inv_;
  std::vector<Node> nodes_;
  int leaf_size_ = 8;
};

}  // namespace vdbloc::reg
