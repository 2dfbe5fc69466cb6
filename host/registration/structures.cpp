#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <tbb/parallel_for.h>

#include "registration/reg_internal.hpp"

namespace vdbloc::reg {

void VoxelTable::build(const std::vector<Eigen::Vector3i>& coords) {
  unsigned cap = 16;
  while (cap < 2 * coords.size() + 1) cap <<= 1;
  mask = cap - 1;
  keys.assign(4 * static_cast<std::size_t>(cap), 0);
  values.assign(cap, -1);
  for (std::size_t n = 0; n < coords.size(); ++n) {
    const auto& c = coords[n];
    unsigned h = kern::voxelHash(c.x(), c.y(), c.z()) & mask;
    while (keys[4 * h + 3] != 0) h = (h + 1) & mask;
    keys[4 * h + 0] = c.x();
    keys[4 * h + 1] = c.y();
    keys[4 * h + 2] = c.z();
    keys[4 * h + 3] = 1;
    values[h] = static_cast<int>(n);
  }
}

NdtLevel buildNdtLevel(const std::vector<Eigen::Vector4f>& pts, double resolution, int min_points,
                       double min_eigen_ratio, double outlier_ratio, int neighbor_mode) {
  NdtLevel L;
  L.resolution = resolution;
  kern::ndtConstants<double>(resolution, outlier_ratio, L.d1, L.d2);
  const float inv = static_cast<float>(1.0 / resolution);
  // sort points by voxel coordinate, then accumulate each run
  struct Item {
    int i, j, k;
    std::uint32_t idx;
  };
  std::vector<Item> items(pts.size());
  tbb::parallel_for(std::size_t(0), pts.size(), [&](std::size_t n) {
    int i, j, k;
    kern::voxelCoord(pts[n].x(), pts[n].y(), pts[n].z(), inv, i, j, k);
    items[n] = {i, j, k, static_cast<std::uint32_t>(n)};
  });
  std::sort(items.begin(), items.end(), [](const Item& a, const Item& b) {
    if (a.i != b.i) return a.i < b.i;
    if (a.j != b.j) return a.j < b.j;
    return a.k < b.k;
  });
  for (std::size_t s = 0; s < items.size();) {
    std::size_t e = s + 1;
    while (e < items.size() && items[e].i == items[s].i && items[e].j == items[s].j && items[e].k == items[s].k) ++e;
    const std::size_t cnt = e - s;
    if (static_cast<int>(cnt) >= min_points) {
      Eigen::Vector3d mu = Eigen::Vector3d::Zero();
      for (std::size_t q = s; q < e; ++q) mu += pts[items[q].idx].head<3>().cast<double>();
      mu /= static_cast<double>(cnt);
      Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
      for (std::size_t q = s; q < e; ++q) {
        const Eigen::Vector3d d = pts[items[q].idx].head<3>().cast<double>() - mu;
        C += d * d.transpose();
      }
      C /= static_cast<double>(cnt - 1);
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(C);
      Eigen::Vector3d ev = es.eigenvalues();
      const double lmax = ev(2);
      if (lmax > 0.0 && std::isfinite(lmax)) {
        for (int a = 0; a < 3; ++a) ev(a) = std::max(ev(a), min_eigen_ratio * lmax);
        const Eigen::Matrix3d V = es.eigenvectors();
        const Eigen::Matrix3d Ci = V * ev.cwiseInverse().asDiagonal() * V.transpose();
        L.coords.emplace_back(items[s].i, items[s].j, items[s].k);
        L.mean_d.push_back(mu);
        L.icov.push_back(Ci);
        L.normal.push_back(V.col(0));
        L.means.emplace_back(static_cast<float>(mu.x()), static_cast<float>(mu.y()), static_cast<float>(mu.z()),
                             static_cast<float>(cnt));
        for (int r = 0; r < 3; ++r)
          L.icov_rows.emplace_back(static_cast<float>(Ci(r, 0)), static_cast<float>(Ci(r, 1)),
                                   static_cast<float>(Ci(r, 2)), 0.f);
      }
    }
    s = e;
  }
  L.table.build(L.coords);
  // neighbourhood lists: Gaussian v scores the cells c with c - coord(v) in the offset set
  // (the offsets are symmetric, so this is the same as "cell c looks at c + offsets")
  int off[27][3];
  const int no = ndtNeighborOffsets(neighbor_mode, off);
  L.neighbor_mode = neighbor_mode;
  struct Entry {
    int i, j, k, v;
  };
  std::vector<Entry> entries;
  entries.reserve(L.coords.size() * static_cast<std::size_t>(no));
  for (std::size_t v = 0; v < L.coords.size(); ++v)
    for (int o = 0; o < no; ++o)
      entries.push_back({L.coords[v].x() + off[o][0], L.coords[v].y() + off[o][1], L.coords[v].z() + off[o][2],
                         static_cast<int>(v)});
  std::sort(entries.begin(), entries.end(), [](const Entry& a, const Entry& b) {
    if (a.i != b.i) return a.i < b.i;
    if (a.j != b.j) return a.j < b.j;
    if (a.k != b.k) return a.k < b.k;
    return a.v < b.v;
  });
  std::vector<Eigen::Vector3i> cells;
  L.cell_start.clear();
  L.cell_voxels.resize(entries.size());
  for (std::size_t e = 0; e < entries.size(); ++e) {
    if (e == 0 || entries[e].i != entries[e - 1].i || entries[e].j != entries[e - 1].j ||
        entries[e].k != entries[e - 1].k) {
      cells.emplace_back(entries[e].i, entries[e].j, entries[e].k);
      L.cell_start.push_back(static_cast<int>(e));
    }
    L.cell_voxels[e] = entries[e].v;
  }
  L.cell_start.push_back(static_cast<int>(entries.size()));
  L.cell_table.build(cells);
  return L;
}

PointGrid buildPointGrid(const std::vector<Eigen::Vector4f>& pts, double cell) {
  PointGrid G;
  G.cell = cell;
  const float inv = static_cast<float>(1.0 / cell);
  struct Item {
    int i, j, k, idx;
  };
  std::vector<Item> items(pts.size());
  for (std::size_t n = 0; n < pts.size(); ++n) {
    int i, j, k;
    kern::voxelCoord(pts[n].x(), pts[n].y(), pts[n].z(), inv, i, j, k);
    items[n] = {i, j, k, static_cast<int>(n)};
  }
  std::sort(items.begin(), items.end(), [](const Item& a, const Item& b) {
    if (a.i != b.i) return a.i < b.i;
    if (a.j != b.j) return a.j < b.j;
    if (a.k != b.k) return a.k < b.k;
    return a.idx < b.idx;
  });
  std::vector<Eigen::Vector3i> cells;
  G.points.resize(items.size());
  for (std::size_t e = 0; e < items.size(); ++e) {
    if (e == 0 || items[e].i != items[e - 1].i || items[e].j != items[e - 1].j || items[e].k != items[e - 1].k) {
      cells.emplace_back(items[e].i, items[e].j, items[e].k);
      G.start.push_back(static_cast<int>(e));
    }
    G.points[e] = items[e].idx;
  }
  G.start.push_back(static_cast<int>(items.size()));
  G.table.build(cells);
  return G;
}

void estimateCovariances(const std::vector<Eigen::Vector4f>& pts, const KdTree& tree, int k, double eps,
                         std::vector<Eigen::Matrix3d>* covs, std::vector<Eigen::Vector3d>* normals) {
  const std::size_t n = pts.size();
  if (covs) covs->resize(n);
  if (normals) normals->resize(n);
  if (tree.size() != n) throw std::logic_error("estimateCovariances: the kd-tree must be built over the same points");
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 256), [&](const tbb::blocked_range<std::size_t>& r) {
    std::vector<int> idx(static_cast<std::size_t>(k));
    std::vector<float> d2(static_cast<std::size_t>(k));
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      const int got = tree.knn(pts[i].head<3>(), k, idx.data(), d2.data());
      // moments about the query point, covariance and normal: kern::neighborCovariance (shared with CUDA)
      const Eigen::Vector3d o = pts[i].head<3>().cast<double>();
      kern::NeighborMoments mom;
      for (int j = 0; j < got; ++j)
        mom.add(pts[static_cast<std::size_t>(idx[static_cast<std::size_t>(j)])].head<3>().cast<double>() - o);
      kern::neighborCovariance(mom, eps, covs ? &(*covs)[i] : nullptr, normals ? &(*normals)[i] : nullptr);
    }
  });
}

int ndtNeighborOffsets(int mode, int (*off)[3]) {
  int n = 0;
  if (mode == 0) {
    off[0][0] = off[0][1] = off[0][2] = 0;
    return 1;
  }
  if (mode == 1) {
    const int o[7][3] = {{0, 0, 0}, {1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
    for (int i = 0; i < 7; ++i)
      for (int a = 0; a < 3; ++a) off[i][a] = o[i][a];
    return 7;
  }
  off[n][0] = off[n][1] = off[n][2] = 0;
  ++n;
  for (int i = -1; i <= 1; ++i)
    for (int j = -1; j <= 1; ++j)
      for (int k = -1; k <= 1; ++k) {
        if (i == 0 && j == 0 && k == 0) continue;
        off[n][0] = i;
        off[n][1] = j;
        off[n][2] = k;
        ++n;
      }
  return n;
}

}  // namespace vdbloc::reg
