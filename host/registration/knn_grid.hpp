// Internal: the uniform grid of the exact GPU kNN (kern::KnnGridView, kern::gridKnn): its
// geometry (cell size from the point density) and a host build of the same structure, which the
// CPU tests search against the kd-tree (the device builds it with atomics in kernels/registration.cu).
#pragma once

#include <Eigen/Core>
#include <vector>

#include "vdbloc/registration/kernels/registration_math.hpp"

namespace vdbloc::reg {

/// Shells searched per query before the GPU falls back to a scan of all points (a sparse
/// neighbourhood: far or isolated points).
constexpr int kKnnMaxShell = 3;

/// Grid geometry for k nearest neighbours among pts.
struct KnnGridGeometry {
  float origin[3] = {0.f, 0.f, 0.f};
  float cell = 1.f;
  int dims[3] = {1, 1, 1};
  unsigned capacity = 16;  ///< hash slots (power of two, >= 2 n)
};

/// Cell edge from the density of points on a surface spanning the two largest bounding-box
/// extents: the radius holding k points there, sqrt(k / (pi rho)), rho = n / (e0 e1). The search is
/// exact for any cell size; this one puts the k neighbours of a typical point within one shell.
KnnGridGeometry knnGridGeometry(const Eigen::Vector4f* pts, std::size_t n, int k);
inline KnnGridGeometry knnGridGeometry(const std::vector<Eigen::Vector4f>& pts, int k) {
  return knnGridGeometry(pts.data(), pts.size(), k);
}

/// The search view of a grid with geometry geo over the given tables (host or device memory).
inline kern::KnnGridView knnGridView(const KnnGridGeometry& geo, const unsigned long long* keys, const int* start,
                                     const kern::GridPoint* points) {
  kern::KnnGridView v{};
  v.keys = keys;
  v.start = start;
  v.points = points;
  v.mask = geo.capacity - 1;
  for (int a = 0; a < 3; ++a) {
    v.origin[a] = geo.origin[a];
    v.dims[a] = geo.dims[a];
  }
  v.cell = geo.cell;
  v.inv_cell = 1.f / geo.cell;
  return v;
}

/// The grid built on the host (deterministic point order within a cell: input order).
struct KnnGrid {
  KnnGridGeometry geo;
  std::vector<unsigned long long> keys;
  std::vector<int> start;
  std::vector<kern::GridPoint> points;
  kern::KnnGridView view() const { return knnGridView(geo, keys.data(), start.data(), points.data()); }
};
KnnGrid buildKnnGrid(const std::vector<Eigen::Vector4f>& pts, const KnnGridGeometry& geo);

/// Exact k nearest of q among pts by a full scan, in gridKnn's order (distance, then index).
int bruteForceKnn(const std::vector<Eigen::Vector4f>& pts, const Eigen::Vector3f& q, int k, int* idx, float* d2);

}  // namespace vdbloc::reg
