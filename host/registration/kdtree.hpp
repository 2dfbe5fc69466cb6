// Internal: the registration module's view of the shared nanoflann kd-tree (host/core/kdtree.hpp)
// over float4 point arrays: nearest neighbour within a radius and k nearest.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <vector>

#include "core/kdtree.hpp"

namespace vdbloc::reg {

class KdTree {
public:
  KdTree() = default;
  /// Builds over pts[0..n) (copied).
  void build(const Eigen::Vector4f* pts, std::size_t n) {
    std::vector<Eigen::Vector3f> p(n);
    for (std::size_t i = 0; i < n; ++i) p[i] = pts[i].head<3>();
    tree_ = std::make_unique<detail::KdTree3>(std::move(p), 12);
  }
  std::size_t size() const noexcept { return tree_ ? tree_->size() : 0; }
  bool empty() const noexcept { return size() == 0; }

  /// Nearest point within sqrt(max_d2); returns its index or -1.
  int nearest(const Eigen::Vector3f& q, float max_d2, float* out_d2) const {
    if (!tree_) return -1;
    float d2;
    const auto i = tree_->nearest(q, d2, max_d2);
    if (out_d2) *out_d2 = d2;
    return static_cast<int>(i);
  }
  /// k nearest (sorted ascending); returns how many were found (< k when n < k).
  int knn(const Eigen::Vector3f& q, int k, int* idx, float* d2) const {
    if (!tree_ || k <= 0) return 0;
    static_assert(sizeof(int) == sizeof(std::uint32_t), "index type");
    return static_cast<int>(tree_->knn(q, static_cast<std::size_t>(k), reinterpret_cast<std::uint32_t*>(idx), d2));
  }

private:
  std::unique_ptr<detail::KdTree3> tree_;
};

}  // namespace vdbloc::reg
