// Internal: target/source structures of the registration module (voxel Gaussians, covariances)
// shared by the CPU path and the GPU dispatch code.
#pragma once

#include <Eigen/Core>
#include <Eigen/StdVector>
#include <cstdint>
#include <vector>

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include "registration/kdtree.hpp"
#include "vdbloc/registration/kernels/registration_math.hpp"

namespace vdbloc::reg {

/// Sums per-point linear systems in parallel. Deterministic: the range is split the same way on
/// every run and partial sums are joined in a fixed order, so results (and hence iteration counts
/// and convergence) do not depend on thread scheduling.
template <typename F>
kern::LinearSystem<double> reduceSystems(std::size_t n, const F& per_point) {
  using Sys = kern::LinearSystem<double>;
  return tbb::parallel_deterministic_reduce(
      tbb::blocked_range<std::size_t>(0, n, 256), Sys(),
      [&](const tbb::blocked_range<std::size_t>& r, Sys acc) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) per_point(i, acc);
        return acc;
      },
      [](Sys a, const Sys& b) {
        a.add(b);
        return a;
      });
}

/// Open-addressing voxel table (see kern::VoxelTableView).
struct VoxelTable {
  std::vector<int> keys;    // 4 per slot
  std::vector<int> values;  // 1 per slot
  unsigned mask = 0;
  void build(const std::vector<Eigen::Vector3i>& coords);  // values = index into coords
  kern::VoxelTableView view() const { return {keys.data(), values.data(), mask}; }
  int find(int i, int j, int k) const { return kern::voxelLookup(view(), i, j, k); }
};

/// NDT voxel Gaussians at one resolution. Storage is GPU-ready: means float4 (xyz, count),
/// inverse covariances as 3 float4 rows (xyz used).
struct NdtLevel {
  double resolution = 1.0;
  double d1 = 0.0, d2 = 0.0;
  std::vector<Eigen::Vector3i> coords;
  std::vector<Eigen::Vector4f> means;
  std::vector<Eigen::Vector4f> icov_rows;  // 3 per voxel
  std::vector<Eigen::Matrix3d> icov;       // double copy for the CPU path
  std::vector<Eigen::Vector3d> mean_d;
  std::vector<Eigen::Vector3d> normal;     // smallest-eigenvalue direction (degeneracy report)
  VoxelTable table;                        // voxel coordinate -> Gaussian index
  // Neighbourhood lists (CSR) for `neighbor_mode`: cell coordinate -> cell index c, whose
  // Gaussians are cell_voxels[cell_start[c] .. cell_start[c+1]). One lookup per point instead of
  // 7 or 27. Shared with the GPU paths.
  int neighbor_mode = -1;
  VoxelTable cell_table;
  std::vector<int> cell_start;
  std::vector<int> cell_voxels;
  /// Gaussians scoring a point in cell (i, j, k): returns count and sets *first (or 0).
  int neighbors(int i, int j, int k, const int** first) const {
    const int c = cell_table.find(i, j, k);
    if (c < 0) return 0;
    *first = cell_voxels.data() + cell_start[static_cast<std::size_t>(c)];
    return cell_start[static_cast<std::size_t>(c) + 1] - cell_start[static_cast<std::size_t>(c)];
  }
};

/// Builds NDT voxels: Gaussians of the points of each voxel with >= min_points, covariance
/// eigenvalues clamped to >= min_eigen_ratio * largest (PCL's regularisation).
NdtLevel buildNdtLevel(const std::vector<Eigen::Vector4f>& pts, double resolution, int min_points,
                       double min_eigen_ratio, double outlier_ratio, int neighbor_mode = 1);

/// Target points bucketed in cells of edge `cell` (CSR, same table type as the NDT cells): the
/// GPU correspondence search looks at the 27 cells around a query.
struct PointGrid {
  double cell = 1.0;
  VoxelTable table;
  std::vector<int> start;   // cells + 1
  std::vector<int> points;  // point indices grouped by cell
};
PointGrid buildPointGrid(const std::vector<Eigen::Vector4f>& pts, double cell);

/// Per-point covariance from k neighbours (kd-tree over the same points). With plane
/// regularisation, eigenvalues are replaced by (eps, 1, 1) (GICP); normals = smallest eigenvector.
void estimateCovariances(const std::vector<Eigen::Vector4f>& pts, const KdTree& tree, int k, double eps,
                         std::vector<Eigen::Matrix3d>* covs, std::vector<Eigen::Vector3d>* normals);

/// Neighbour offsets for NDT voxel scoring (1, 7 or 27).
int ndtNeighborOffsets(int mode, int (*off)[3]);

}  // namespace vdbloc::reg
