// Maps shared by the raycast tests (built once per test binary).
#pragma once

#include <gtest/gtest.h>

#include "raycast_shapes.hpp"
#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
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

/// Casts three poses unlike the order tests' own on scanner s, so that a ray a variant then fails to
/// cast leaves their output in the reused device buffers, not a copy of the expected one (fresh
/// buffers may hold an earlier variant's identical output).
inline void castOtherPosesFirst(const VirtualScanner& s) {
  (void)s.castBatch({poseFromXYZRPY(1.5, -2.0, 0.1, 0.1, 0, 2.5), poseFromXYZRPY(-1.0, 1.2, 0.6, 0, -0.1, -1.0),
                     poseFromXYZRPY(0.3, 0.3, -0.2, 0, 0, 1.0)});
}

/// The brush-limit tests' cast: hdl_map at 10 cm, OS0-128 at a pose 1.9 m above the ground (grazing
/// ground rays brush the shell), RaycastSettings::max_brushes = max_brushes, on `backend`.
inline ScanResult brushLimitCast(Backend backend, int max_brushes) {
  RaycastSettings rs;
  rs.max_brushes = max_brushes;
  return VirtualScanner(hdlTestMap(), SensorModel::preset("os0-128"), backend, rs).cast(poseFromXYZRPY(6.0, 0.0, 0.2, 0, 0, 0.5));
}

/// RaycastSettings::max_brushes on `backend` (hdl_map at 10 cm, OS0-128 at a pose 1.9 m above the
/// ground, where grazing ground rays brush the shell): a lower limit only ends rays sooner. Every
/// hit it keeps is the default's hit, bit for bit (range, normal, map point); it adds none; the
/// hit count grows with the limit; limit 2 drops some hits (the setting reaches the cast).
/// Returns the cast with limit 2 (for a parity check against another backend).
/// Call after VDBLOC_REQUIRE_DATA("hdl_map/map2.pcd").
inline ScanResult expectLowerBrushLimitOnlyEndsRaysSooner(Backend backend) {
  const ScanResult ref = brushLimitCast(backend, RaycastSettings().max_brushes);
  std::size_t prev = 0;
  ScanResult two;
  for (int mb : {1, 2, 4}) {
    const ScanResult r = brushLimitCast(backend, mb);
    std::size_t added = 0, changed = 0;
    for (std::size_t i = 0; i < r.size(); ++i) {
      if (!r.hit[i]) continue;
      if (!ref.hit[i]) {
        ++added;
      } else if (r.range_m[i] != ref.range_m[i] || r.normal_map[i] != ref.normal_map[i] || r.map_point[i] != ref.map_point[i]) {
        ++changed;
      }
    }
    EXPECT_EQ(added, 0u) << "max_brushes " << mb << " added hits";
    EXPECT_EQ(changed, 0u) << "max_brushes " << mb << " changed hits";
    EXPECT_GE(r.hitCount(), prev) << "max_brushes " << mb;
    prev = r.hitCount();
    if (mb == 2) {
      EXPECT_LT(r.hitCount(), ref.hitCount()) << "max_brushes 2 dropped no hit: the setting did not reach the cast";
      two = r;
    }
  }
  EXPECT_LE(prev, ref.hitCount());
  const LevelSetMap& m = hdlTestMap();
  const SensorModel s = SensorModel::preset("os0-128");
  for (int bad : {0, -1, 256}) {
    RaycastSettings rs;
    rs.max_brushes = bad;
    EXPECT_THROW(VirtualScanner(m, s, backend, rs), InvalidInput) << bad;
    VirtualScanner ok(m, s, backend);
    EXPECT_THROW(ok.setSettings(rs), InvalidInput) << bad;
    EXPECT_EQ(ok.settings().max_brushes, RaycastSettings().max_brushes) << "a refused setting was kept";
  }
  return two;
}

}  // namespace vdbloc::test
