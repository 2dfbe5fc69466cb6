// Internal: 3D kd-tree (exact nearest / k-nearest / radius queries) on nanoflann (Debian
// libnanoflann-dev), shared by the metrics, fusion, mapping and registration code.
// Not a public header. Queries are const and thread-safe.
#pragma once

#include <Eigen/Core>
#include <nanoflann.hpp>

#include <cstdint>
#include <limits>
#include <memory>
#include <utility>
#include <vector>

namespace vdbloc::detail {

class KdTree3 {
public:
  KdTree3() = default;
  explicit KdTree3(std::vector<Eigen::Vector3f> pts, int leaf_size = 12) : data_{std::move(pts)} {
    if (!data_.pts.empty()) {
      index_ = std::make_unique<Index>(3, data_, nanoflann::KDTreeSingleIndexAdaptorParams(static_cast<std::size_t>(leaf_size)));
      index_->buildIndex();
    }
  }
  KdTree3(KdTree3&&) = delete;  // the index points at data_
  KdTree3& operator=(KdTree3&&) = delete;

  std::size_t size() const noexcept { return data_.pts.size(); }
  const Eigen::Vector3f& point(std::uint32_t i) const { return data_.pts[i]; }

  /// Index of the nearest point within sqrt(max_sq) (or -1) and its squared distance in best_sq.
  std::int64_t nearest(const Eigen::Vector3f& q, float& best_sq,
                       float max_sq = std::numeric_limits<float>::infinity()) const {
    best_sq = max_sq;
    if (!index_) return -1;
    std::uint32_t idx = 0;
    float d2 = 0.f;
    nanoflann::KNNResultSet<float, std::uint32_t> rs(1);
    rs.init(&idx, &d2);
    index_->findNeighbors(rs, q.data(), nanoflann::SearchParams());
    if (rs.size() == 0 || d2 > max_sq) return -1;
    best_sq = d2;
    return idx;
  }
  /// True if some point lies within `radius` of q.
  bool anyWithin(const Eigen::Vector3f& q, float radius) const {
    float d2;
    return nearest(q, d2, radius * radius) >= 0;
  }
  /// Indices of all points within `radius` of q (appended to out).
  void radius(const Eigen::Vector3f& q, float radius, std::vector<std::uint32_t>& out) const {
    if (!index_) return;
    std::vector<std::pair<std::uint32_t, float>> m;
    nanoflann::SearchParams p;
    p.sorted = false;
    index_->radiusSearch(q.data(), radius * radius, m, p);
    for (const auto& e : m) out.push_back(e.first);
  }
  /// The k nearest points (ascending distance); returns how many were found (<= k).
  std::size_t knn(const Eigen::Vector3f& q, std::size_t k, std::uint32_t* idx, float* d2) const {
    if (!index_ || k == 0) return 0;
    return index_->knnSearch(q.data(), k, idx, d2);
  }

private:
  struct Data {
    std::vector<Eigen::Vector3f> pts;
    std::size_t kdtree_get_point_count() const { return pts.size(); }
    float kdtree_get_pt(std::size_t i, std::size_t dim) const { return pts[i][static_cast<Eigen::Index>(dim)]; }
    template <class BBox>
    bool kdtree_get_bbox(BBox&) const { return false; }
  };
  using Index = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<float, Data>, Data, 3, std::uint32_t>;
  Data data_;
  std::unique_ptr<Index> index_;
};

}  // namespace vdbloc::detail
