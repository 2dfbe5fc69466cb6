#include "registration/kdtree.hpp"

#include <algorithm>
#include <limits>

namespace vdbloc::reg {

namespace {
constexpr std::uint32_t kLeafSize = 12;
}

void KdTree::build(const Eigen::Vector4f* pts, std::size_t n) {
  pts_ = pts;
  n_ = n;
  perm_.resize(n);
  nodes_.clear();
  leaf_pts_.clear();
  if (n == 0) return;
  nodes_.reserve(2 * n / kLeafSize + 8);
  for (std::size_t i = 0; i < n; ++i) perm_[i] = static_cast<std::uint32_t>(i);
  root_min_ = root_max_ = pts[0].head<3>();
  for (std::size_t i = 1; i < n; ++i) {
    root_min_ = root_min_.cwiseMin(pts[i].head<3>());
    root_max_ = root_max_.cwiseMax(pts[i].head<3>());
  }
  buildRec(0, static_cast<std::uint32_t>(n), root_min_, root_max_);
  leaf_pts_.resize(n);
  for (std::size_t i = 0; i < n; ++i) leaf_pts_[i] = pts[perm_[i]].head<3>();
}

std::uint32_t KdTree::buildRec(std::uint32_t begin, std::uint32_t end, Eigen::Vector3f bmin, Eigen::Vector3f bmax) {
  const std::uint32_t id = static_cast<std::uint32_t>(nodes_.size());
  nodes_.emplace_back();
  if (end - begin <= kLeafSize) {
    nodes_[id].a = begin;
    nodes_[id].b = end;
    nodes_[id].axis = -1;
    return id;
  }
  // tight bounds of this node's points, split the widest axis at its midpoint (sliding)
  Eigen::Vector3f lo = pts_[perm_[begin]].head<3>(), hi = lo;
  for (std::uint32_t i = begin + 1; i < end; ++i) {
    lo = lo.cwiseMin(pts_[perm_[i]].head<3>());
    hi = hi.cwiseMax(pts_[perm_[i]].head<3>());
  }
  int axis = 0;
  (hi - lo).maxCoeff(&axis);
  float split = 0.5f * (lo[axis] + hi[axis]);
  auto* first = perm_.data() + begin;
  auto* last = perm_.data() + end;
  auto* mid = std::partition(first, last, [&](std::uint32_t i) { return pts_[i][axis] < split; });
  std::uint32_t m = static_cast<std::uint32_t>(mid - perm_.data());
  if (m == begin || m == end) {  // degenerate: median split
    m = begin + (end - begin) / 2;
    std::nth_element(first, perm_.data() + m, last,
                     [&](std::uint32_t a, std::uint32_t b) { return pts_[a][axis] < pts_[b][axis]; });
    split = pts_[perm_[m]][axis];
  }
  float lmax = -std::numeric_limits<float>::infinity(), rmin = std::numeric_limits<float>::infinity();
  for (std::uint32_t i = begin; i < m; ++i) lmax = std::max(lmax, pts_[perm_[i]][axis]);
  for (std::uint32_t i = m; i < end; ++i) rmin = std::min(rmin, pts_[perm_[i]][axis]);
  Eigen::Vector3f lbmax = bmax, rbmin = bmin;
  lbmax[axis] = lmax;
  rbmin[axis] = rmin;
  const std::uint32_t l = buildRec(begin, m, bmin, lbmax);
  const std::uint32_t r = buildRec(m, end, rbmin, bmax);
  Node& nd = nodes_[id];
  nd.axis = static_cast<std::int8_t>(axis);
  nd.split = split;
  nd.a = l;
  nd.b = r;
  nd.lo = lmax;
  nd.hi = rmin;
  return id;
}

namespace {
struct NearestVisitor {
  float best_d2;
  int best = -1;
  float worst() const { return best_d2; }
  void add(float d2, int i) {
    if (d2 < best_d2) {
      best_d2 = d2;
      best = i;
    }
  }
};
struct KnnVisitor {
  int k;
  int count = 0;
  int* idx;
  float* d2;
  float worst() const { return count < k ? std::numeric_limits<float>::infinity() : d2[k - 1]; }
  void add(float dd, int i) {
    if (count < k) {
      int j = count++;
      while (j > 0 && d2[j - 1] > dd) {
        d2[j] = d2[j - 1];
        idx[j] = idx[j - 1];
        --j;
      }
      d2[j] = dd;
      idx[j] = i;
    } else if (dd < d2[k - 1]) {
      int j = k - 1;
      while (j > 0 && d2[j - 1] > dd) {
        d2[j] = d2[j - 1];
        idx[j] = idx[j - 1];
        --j;
      }
      d2[j] = dd;
      idx[j] = i;
    }
  }
};
}  // namespace

template <typename Visitor>
void KdTree::search(std::uint32_t node, const Eigen::Vector3f& q, Eigen::Vector3f& off, float dist, Visitor& v) const {
  const Node& nd = nodes_[node];
  if (nd.axis < 0) {
    for (std::uint32_t i = nd.a; i < nd.b; ++i) {
      const float d2 = (leaf_pts_[i] - q).squaredNorm();
      if (d2 < v.worst()) v.add(d2, static_cast<int>(perm_[i]));
    }
    return;
  }
  const int ax = nd.axis;
  const float diff1 = q[ax] - nd.lo;  // > 0: q right of left child's max
  const float diff2 = q[ax] - nd.hi;  // < 0: q left of right child's min
  std::uint32_t best, other;
  float cut;
  if (diff1 + diff2 < 0) {
    best = nd.a;
    other = nd.b;
    cut = diff2;
  } else {
    best = nd.b;
    other = nd.a;
    cut = diff1;
  }
  search(best, q, off, dist, v);
  const float old = off[ax];
  const float nd2 = dist - old * old + cut * cut;
  if (nd2 < v.worst()) {
    off[ax] = cut;
    search(other, q, off, nd2, v);
    off[ax] = old;
  }
}

int KdTree::nearest(const Eigen::Vector3f& q, float max_d2, float* out_d2) const {
  if (n_ == 0) return -1;
  NearestVisitor v{max_d2};
  Eigen::Vector3f off = Eigen::Vector3f::Zero();
  float dist = 0.f;
  for (int a = 0; a < 3; ++a) {
    if (q[a] < root_min_[a]) off[a] = q[a] - root_min_[a];
    else if (q[a] > root_max_[a]) off[a] = q[a] - root_max_[a];
    dist += off[a] * off[a];
  }
  if (dist >= max_d2) return -1;
  search(0, q, off, dist, v);
  if (out_d2) *out_d2 = v.best_d2;
  return v.best;
}

int KdTree::knn(const Eigen::Vector3f& q, int k, int* idx, float* d2) const {
  if (n_ == 0 || k <= 0) return 0;
  KnnVisitor v{k, 0, idx, d2};
  Eigen::Vector3f off = Eigen::Vector3f::Zero();
  float dist = 0.f;
  for (int a = 0; a < 3; ++a) {
    if (q[a] < root_min_[a]) off[a] = q[a] - root_min_[a];
    else if (q[a] > root_max_[a]) off[a] = q[a] - root_max_[a];
    dist += off[a] * off[a];
  }
  search(0, q, off, dist, v);
  return v.count;
}

}  // namespace vdbloc::reg
