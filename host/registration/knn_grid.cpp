#include "registration/knn_grid.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace vdbloc::reg {

KnnGridGeometry knnGridGeometry(const Eigen::Vector4f* pts, std::size_t n, int k) {
  KnnGridGeometry g;
  while (g.capacity < 2 * n + 1) g.capacity <<= 1;
  if (n == 0) return g;
  Eigen::Vector3f lo = pts[0].head<3>(), hi = lo;
  for (std::size_t i = 0; i < n; ++i) {
    lo = lo.cwiseMin(pts[i].head<3>());
    hi = hi.cwiseMax(pts[i].head<3>());
  }
  float e[3] = {hi.x() - lo.x(), hi.y() - lo.y(), hi.z() - lo.z()};
  float s[3] = {e[0], e[1], e[2]};
  std::sort(s, s + 3);
  const double emax = std::max(double(s[2]), 1e-6);
  const double area = std::max(double(s[2]) * double(s[1]), emax * emax * 1e-6);
  double cell = std::sqrt(std::max(k, 1) / (M_PI * double(n) / area));
  // keep every axis below 2^21 cells (gridKey) and the grid from degenerating to one cell
  cell = std::max(cell, emax / 1e6);
  cell = std::min(cell, emax);
  g.cell = static_cast<float>(cell);
  for (int a = 0; a < 3; ++a) {
    g.origin[a] = lo[a];
    g.dims[a] = std::max(1, static_cast<int>(std::floor(e[a] / g.cell)) + 1);
  }
  return g;
}

KnnGrid buildKnnGrid(const std::vector<Eigen::Vector4f>& pts, const KnnGridGeometry& geo) {
  KnnGrid G;
  G.geo = geo;
  G.keys.assign(geo.capacity, kern::kGridEmptyKey);
  std::vector<int> count(geo.capacity, 0), slot_of(pts.size());
  kern::KnnGridView v = G.view();
  for (std::size_t i = 0; i < pts.size(); ++i) {
    int c[3];
    kern::gridCell(v, pts[i].x(), pts[i].y(), pts[i].z(), c);
    const unsigned long long key = kern::gridKey(c[0], c[1], c[2]);
    unsigned h = kern::voxelHash(c[0], c[1], c[2]) & v.mask;
    while (G.keys[h] != kern::kGridEmptyKey && G.keys[h] != key) h = (h + 1) & v.mask;
    G.keys[h] = key;
    slot_of[i] = static_cast<int>(h);
    ++count[h];
  }
  G.start.assign(geo.capacity + 1, 0);
  for (unsigned s = 0; s < geo.capacity; ++s) G.start[s + 1] = G.start[s] + count[s];
  G.points.resize(pts.size());
  std::vector<int> fill(G.start.begin(), G.start.end() - 1);
  for (std::size_t i = 0; i < pts.size(); ++i)
    G.points[static_cast<std::size_t>(fill[static_cast<std::size_t>(slot_of[i])]++)] =
        kern::GridPoint{pts[i].x(), pts[i].y(), pts[i].z(), static_cast<int>(i)};
  return G;
}

int bruteForceKnn(const std::vector<Eigen::Vector4f>& pts, const Eigen::Vector3f& q, int k, int* idx, float* d2) {
  int count = 0;
  for (std::size_t j = 0; j < pts.size(); ++j) {
    const float ex = pts[j].x() - q.x(), ey = pts[j].y() - q.y(), ez = pts[j].z() - q.z();
    kern::knnInsert(k, count, idx, d2, ex * ex + ey * ey + ez * ez, static_cast<int>(j));
  }
  return count;
}

}  // namespace vdbloc::reg
