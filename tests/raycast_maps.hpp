// Maps shared by the raycast tests (built once per test binary).
#pragma once

#include "raycast_shapes.hpp"
#include "test_support.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/map/level_set_map.hpp"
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

}  // namespace vdbloc::test
