#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include "registration/reg_gpu.hpp"

namespace vdbloc::reg {

namespace {
using Sys = kern::LinearSystem<double>;
template <typename F>
Sys reduceN(std::size_t n, const F& f) {
  return reduceSystems(n, f);
}
}  // namespace

Sys ndtLinearizeCpu(const NdtLevel& L, const std::vector<Eigen::Vector4f>& src, const Pose3& T, int neighbor_mode,
                    bool hessian) {
  int off[27][3];
  const int no = ndtNeighborOffsets(neighbor_mode, off);
  const Eigen::Matrix3d R = T.linear();
  const Eigen::Vector3d t = T.translation();
  const Eigen::Matrix3f Rf = R.cast<float>();
  const Eigen::Vector3f tf = t.cast<float>();
  const float inv = static_cast<float>(1.0 / L.resolution);
  const auto tab = L.table.view();
  Sys sys = reduceN(src.size(), [&](std::size_t i, Sys& acc) {
    const Eigen::Vector3f q = Rf * src[i].head<3>() + tf;
    int vi, vj, vk;
    kern::voxelCoord(q.x(), q.y(), q.z(), inv, vi, vj, vk);
    const Eigen::Vector3d p = src[i].head<3>().cast<double>();
    const Eigen::Vector3d qd = R * p + t;
    Eigen::Vector3d g3 = Eigen::Vector3d::Zero();
    Eigen::Matrix3d M3 = Eigen::Matrix3d::Zero();
    bool hit = false, contributed = false;
    if (neighbor_mode == L.neighbor_mode) {  // precomputed neighbourhood: one lookup
      const int* list = nullptr;
      const int cnt = L.neighbors(vi, vj, vk, &list);
      for (int c = 0; c < cnt; ++c) {
        const std::size_t u = static_cast<std::size_t>(list[c]);
        hit = true;
        contributed |= kern::ndtAccumulateVoxel<double>(qd, L.mean_d[u], L.icov[u], L.d1, L.d2, acc.e, g3, M3,
                                                         acc.r2, acc.r2_euclid);
      }
    } else {
      for (int o = 0; o < no; ++o) {
        const int v = kern::voxelLookup(tab, vi + off[o][0], vj + off[o][1], vk + off[o][2]);
        if (v < 0) continue;
        const std::size_t u = static_cast<std::size_t>(v);
        hit = true;
        contributed |= kern::ndtAccumulateVoxel<double>(qd, L.mean_d[u], L.icov[u], L.d1, L.d2, acc.e, g3, M3,
                                                         acc.r2, acc.r2_euclid);
      }
    }
    if (hit) acc.inliers += 1;
    if (contributed) kern::ndtPointToSystem<double>(R, p, g3, M3, hessian, acc);
  });
  return sys;
}

Sys ndtGaussNewtonCpu(const NdtLevel& L, const std::vector<Eigen::Vector4f>& src, const Pose3& T) {
  const Eigen::Matrix3d R = T.linear();
  const Eigen::Vector3d t = T.translation();
  const float inv = static_cast<float>(1.0 / L.resolution);
  const auto tab = L.table.view();
  return reduceN(src.size(), [&](std::size_t i, Sys& acc) {
    const Eigen::Vector3d p = src[i].head<3>().cast<double>();
    const Eigen::Vector3d q = R * p + t;
    int vi, vj, vk;
    kern::voxelCoord(float(q.x()), float(q.y()), float(q.z()), inv, vi, vj, vk);
    const int v = kern::voxelLookup(tab, vi, vj, vk);
    if (v < 0) return;
    const std::size_t u = static_cast<std::size_t>(v);
    const Eigen::Vector3d x = q - L.mean_d[u];
    const Eigen::Matrix<double, 3, 6> J = kern::pointJacobian<double>(R, p);
    acc.H += J.transpose() * L.icov[u] * J;
    acc.b += J.transpose() * L.icov[u] * x;
    const double m = x.dot(L.icov[u] * x);
    acc.e += 0.5 * m;
    acc.r2 += m;
    acc.r2_euclid += x.squaredNorm();
    acc.inliers += 1;
  });
}

std::size_t ndtInlierCount(const NdtLevel& L, const std::vector<Eigen::Vector4f>& src, const Pose3& T) {
  const Eigen::Matrix3f R = T.linear().cast<float>();
  const Eigen::Vector3f t = T.translation().cast<float>();
  const float inv = static_cast<float>(1.0 / L.resolution);
  const auto tab = L.table.view();
  std::size_t c = 0;
  for (const auto& p : src) {
    const Eigen::Vector3f q = R * p.head<3>() + t;
    int vi, vj, vk;
    kern::voxelCoord(q.x(), q.y(), q.z(), inv, vi, vj, vk);
    if (kern::voxelLookup(tab, vi, vj, vk) >= 0) ++c;
  }
  return c;
}

}  // namespace vdbloc::reg
