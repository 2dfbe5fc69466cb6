// Internal: a compact static 3D kd-tree (nanoflann-like: sliding-midpoint split on the widest
// axis, leaves of up to 16 points, incremental bounding-box distance) for kNN and nearest-
// neighbour queries on float4 point arrays.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

namespace vdbloc::reg {

class KdTree {
public:
  KdTree() = default;
  /// Builds over pts[0..n) (the array must outlive the tree).
  void build(const Eigen::Vector4f* pts, std::size_t n);
  std::size_t size() const noexcept { return n_; }
  bool empty() const noexcept { return n_ == 0; }

  /// Nearest point within sqrt(max_d2); returns its index or -1.
  int nearest(const Eigen::Vector3f& q, float max_d2, float* out_d2) const;
  /// k nearest (sorted ascending); returns how many were found (< k when n < k).
  int knn(const Eigen::Vector3f& q, int k, int* idx, float* d2) const;

private:
  struct Node {
    float split = 0.f;   // inner: split value
    std::uint32_t a = 0; // inner: left child; leaf: first index into perm_
    std::uint32_t b = 0; // inner: right child; leaf: end index
    std::int8_t axis = -1;  // -1 = leaf
    float lo = 0.f, hi = 0.f;  // inner: bounds of left child's max / right child's min on axis
  };
  std::uint32_t buildRec(std::uint32_t begin, std::uint32_t end, Eigen::Vector3f bmin, Eigen::Vector3f bmax);
  template <typename Visitor>
  void search(std::uint32_t node, const Eigen::Vector3f& q, Eigen::Vector3f& off, float dist, Visitor& v) const;

  const Eigen::Vector4f* pts_ = nullptr;
  std::size_t n_ = 0;
  std::vector<std::uint32_t> perm_;
  std::vector<Eigen::Vector3f> leaf_pts_;  // points in perm_ order (cache-friendly leaves)
  std::vector<Node> nodes_;
  Eigen::Vector3f root_min_, root_max_;
};

}  // namespace vdbloc::reg
