// Maps shared by the raycast tests (built once per test binary).
#pragma once

#include <gtest/gtest.h>

#include "raycast_shapes.hpp"
#include "test_support.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/core/pose.hpp"
#include "vdbloc/map/level_set_map.hpp"
#include "vdbloc/raycast/virtual_scanner.hpp"
#include "vdbloc/sensor/sensor_model.hpp"

namespace vdbloc::test {

/// The sphere of the accuracy tests: centre (0.2, -0.1, 0.3), R 1.5 m, 5 cm voxels.
inline const LevelSetMap& sphereTestMap() {
  static const LevelSetMap m = [] {
    LevelSetBuildSettings s;
    s.voxel_m = 0.05;
    return LevelSetMap::build(sphereCloud({0.2f, -0.1f, 0.3f}, 1.5f, 0.03f), s);
  }();
  return m;
}

/// ../shared/data/hdl_map/map2.pcd at 10 cm voxels (coarser than the default, to keep tests fast).
/// Call only after VDBLOC_REQUIRE_DATA("hdl_map/map2.pcd").
inline const LevelSetMap& hdlTestMap() {
  static const LevelSetMap m = [] {
    LevelSetBuildSettings s;
    s.voxel_m = 0.1;
    s.source = "hdl_map/map2.pcd";
    return LevelSetMap::build(readPointCloud((dataDir() / "hdl_map/map2.pcd").string()), s);
  }();
  return m;
}

/// A small spinning sensor (16 beams x 128 columns) for the slow CPU Vulkan driver.
inline SensorModel smallLidar() {
  SensorModel s = SensorModel::preset("vlp16");
  s.name = "vlp16-128col";
  s.columns = 128;
  return s;
}

/// A device backend keeps the direction table resident between calls (the scanner's own table by
/// its key, other tables by comparing contents, detail::RayBatch::dirs_key): alternating the
/// scanner's scan, ray lists of their own and submaps on one scanner must give what fresh scanners
/// give, bit for bit. Shared by the Vulkan and CUDA tests.
inline void expectResidentDirectionTableFollowsTheCalls(Backend backend) {
  const LevelSetMap& m = sphereTestMap();
  const SensorModel s = smallLidar();
  VirtualScanner dev(m, s, backend);
  const std::vector<Pose3> poses = {poseFromXYZRPY(0.2, -0.1, 0.3, 0, 0, 0.3)};
  const std::vector<Eigen::Vector4f> O = {{0.1f, 0, 0.3f, 1}, {0, 0.2f, 0.3f, 1}}, D = {{1, 0.1f, 0, 0}, {0, -1, 0.2f, 0}};
  const ScanResult scan_ref = VirtualScanner(m, s, backend).castBatch(poses);
  const ScanResult rays_ref = VirtualScanner(m, s, backend).castRays(O, D, 0.f, 100.f);
  const Submap sub_ref = VirtualScanner(m, s, backend).extractSubmap(poses[0]);
  ASSERT_GT(scan_ref.hitCount(), 0u);
  ASSERT_EQ(rays_ref.hitCount(), 2u);
  for (int round = 0; round < 2; ++round) {
    const ScanResult r = dev.castRays(O, D, 0.f, 100.f);
    EXPECT_EQ(r.hit, rays_ref.hit) << "round " << round;
    EXPECT_EQ(r.range_m, rays_ref.range_m) << "round " << round;
    const ScanResult a = dev.castBatch(poses);
    EXPECT_EQ(a.hit, scan_ref.hit) << "round " << round;
    EXPECT_EQ(a.range_m, scan_ref.range_m) << "round " << round;
    EXPECT_EQ(dev.extractSubmap(poses[0]).indices, sub_ref.indices) << "round " << round;
  }
}

}  // namespace vdbloc::test
