// Helpers of the registration tests: real data (kitti_pair, room_scans) and synthetic scenes.
#pragma once


#include <cmath>
#include <fstream>
#include <map>
#include <random>
#include <string>
#include <tuple>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/filters.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/core/point_cloud.hpp"
#include "vdbloc/core/pose.hpp"

namespace vdbloc::test {

inline PointCloud loadCloud(const std::filesystem::path& p) {
  ReadOptions o;
  o.non_finite = NonFinitePolicy::Drop;
  o.read_attributes = false;
  return readPointCloud(p.string(), o);
}

inline Pose3 loadPose4x4(const std::filesystem::path& p) {
  std::ifstream f(p);
  Eigen::Matrix4d M;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) f >> M(i, j);
  if (!f) throw IoError(p.string(), "cannot read 4x4 pose");
  return orthonormalized(M);
}

struct KittiPair {
  PointCloud source, target;
  Pose3 T_target_source;
};
inline KittiPair loadKittiPair(double leaf = 0.25) {
  const auto d = dataDir() / "kitti_pair";
  KittiPair k;
  k.source = voxelDownsample(loadCloud(d / "source.ply"), leaf);
  k.target = voxelDownsample(loadCloud(d / "target.ply"), leaf);
  k.T_target_source = loadPose4x4(d / "T_target_source.txt");
  return k;
}

/// Translation [m] and rotation [deg] error between two poses.
inline std::pair<double, double> poseError(const Pose3& a, const Pose3& b) {
  const Pose3 d = a.inverse() * b;
  return {d.translation().norm(), rotationAngle(d) * 180.0 / M_PI};
}

/// Offset of the synthetic room (its box is centre kRoomOffset + (0, 0, 1.5), half extent (5, 4, 1.5)).
inline const Eigen::Vector3f kRoomOffset(0.37f, 0.21f, 0.13f);
inline Eigen::Vector3f roomCenter() { return kRoomOffset + Eigen::Vector3f(0, 0, 1.5f); }

/// Indoor-like synthetic scene: the inside of a box room with two pillars and a table, points
/// sampled on the surfaces with spacing ~step (deterministic for a seed).
inline PointCloud syntheticRoom(unsigned seed, double step = 0.1, double noise = 0.0) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> nz(0.0, noise);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  PointCloud c;
  auto quad = [&](Eigen::Vector3d o, Eigen::Vector3d a, Eigen::Vector3d b) {
    const int na = std::max(1, static_cast<int>(a.norm() / step)), nb = std::max(1, static_cast<int>(b.norm() / step));
    for (int i = 0; i < na; ++i)
      for (int j = 0; j < nb; ++j) {
        Eigen::Vector3d p = o + a * ((i + u(rng)) / na) + b * ((j + u(rng)) / nb);
        if (noise > 0) p += Eigen::Vector3d(nz(rng), nz(rng), nz(rng));
        c.push_back(p.cast<float>());
      }
  };
  auto box = [&](Eigen::Vector3d lo, Eigen::Vector3d hi) {
    const Eigen::Vector3d e = hi - lo;
    const Eigen::Vector3d X(e.x(), 0, 0), Y(0, e.y(), 0), Z(0, 0, e.z());
    quad(lo, X, Y);
    quad(lo + Z, X, Y);
    quad(lo, X, Z);
    quad(lo + Y, X, Z);
    quad(lo, Y, Z);
    quad(lo + X, Y, Z);
  };
  // walls off the integer grid (an NDT voxel boundary on a wall is an artificial worst case)
  const Eigen::Vector3d o = kRoomOffset.cast<double>();
  box(o + Eigen::Vector3d(-5, -4, 0), o + Eigen::Vector3d(5, 4, 3));            // room (floor, ceiling, walls)
  box(o + Eigen::Vector3d(1.0, 1.0, 0), o + Eigen::Vector3d(1.5, 1.6, 3));      // pillar
  box(o + Eigen::Vector3d(-3.0, -2.5, 0), o + Eigen::Vector3d(-2.2, -2.1, 3));  // pillar
  box(o + Eigen::Vector3d(-1.0, 1.5, 0.0), o + Eigen::Vector3d(0.5, 2.3, 0.8)); // table block
  return c;
}

}  // namespace vdbloc::test
