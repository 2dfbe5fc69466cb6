// Point-cloud mapping: voxel map (cap, de-duplication, ranges), scan accumulation by poses,
// NanoVDB export, 3D -> 2D occupancy projection.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/eval/cloud_metrics.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/io/trajectory_io.hpp"
#include "vdbloc/map/level_set_map.hpp"
#include "vdbloc/mapping/voxel_map.hpp"
#include "vdbloc/twod/occupancy_grid.hpp"

using namespace vdbloc;

TEST(MappingVoxelMap, CapDedupRangeAndPose) {
  VoxelMapSettings s;
  s.voxel_m = 1.0;
  s.max_points_per_voxel = 3;
  s.min_point_distance_m = 0.05;
  s.min_range_m = 0.5;
  s.max_range_m = 50;
  VoxelMap m(s);
  PointCloud scan;
  for (int i = 0; i < 10; ++i) scan.push_back({1.2f + 0.001f * i, 0.5f, 0.5f});  // duplicates of one point
  for (int i = 0; i < 5; ++i) scan.push_back({2.1f + 0.15f * i, 0.5f, 0.5f});    // spread in voxel x = 2
  scan.push_back({0.1f, 0.f, 0.f});     // inside min range
  scan.push_back({100.f, 0.f, 0.f});    // beyond max range
  scan.push_back({std::nanf(""), 0.f, 0.f});
  const Pose3 T = poseFromXYZRPY(10, 0, 0, 0, 0, 0);
  EXPECT_EQ(m.insert(scan, T), 4u);  // one of the duplicates, three of the five spread points
  const auto& st = m.stats();
  EXPECT_EQ(st.points_in, 18u);
  EXPECT_EQ(st.dropped_duplicate, 9u);
  EXPECT_EQ(st.dropped_full, 2u);
  EXPECT_EQ(st.dropped_range, 2u);
  EXPECT_EQ(st.dropped_non_finite, 1u);
  EXPECT_EQ(m.numVoxels(), 2u);
  const PointCloud c = m.toCloud();
  ASSERT_EQ(c.size(), 4u);
  EXPECT_NEAR(c.points[0].x(), 11.2f, 1e-5);  // the pose moved it by 10 m
  // re-inserting the same scan adds nothing (all duplicates or full)
  EXPECT_EQ(m.insert(scan, T), 0u);
  EXPECT_THROW(m.insert(scan, Pose3(Eigen::Matrix4d::Constant(std::nan("")))), InvalidInput);
  s.voxel_m = 0;
  EXPECT_THROW(VoxelMap{s}, InvalidInput);
}

TEST(MappingVoxelMap, AccumulateFolderAndBadInput) {
  const auto dir = vdbloc::test::scratchDir("accumulate");
  const auto scans = dir / "scans";
  std::filesystem::create_directories(scans);
  // one wall x = 5 seen from three poses moving along y: every scan sees it at sensor x = 5 - x_pose
  Trajectory traj;
  for (int k = 0; k < 3; ++k) {
    PointCloud c;
    for (int i = 0; i < 40; ++i)
      for (int j = 0; j < 20; ++j) c.push_back({4.0f, -1.0f + 0.05f * i, 0.05f * j});
    writePointCloud((scans / ("scan_" + std::to_string(k) + ".pcd")).string(), c);
    traj.push_back(StampedPose{double(k), poseFromXYZRPY(1.0, 2.0 * k, 0, 0, 0, 0)});
  }
  const std::string poses = (dir / "poses.tum").string();
  writeTrajectoryTum(poses, traj);
  AccumulateOptions o;
  o.map.voxel_m = 0.1;
  o.map.max_points_per_voxel = 1;
  const VoxelMap m = accumulateScans(scans.string(), poses, o);
  EXPECT_EQ(m.stats().scans, 3u);
  const PointCloud c = m.toCloud();
  for (const auto& p : c.points) ASSERT_NEAR(p.x(), 5.0f, 1e-4);  // all on the wall in the world
  Eigen::Vector3f lo, hi;
  c.bounds(lo, hi);
  EXPECT_NEAR(lo.y(), -1.0f, 1e-4);
  EXPECT_NEAR(hi.y(), 4.9f, 1e-4);  // 4.95 shares the voxel [4.9, 5.0) with 4.9, which came first
  // pose count mismatch, empty folder, missing folder
  traj.pop_back();
  const std::string short_poses = (dir / "short.tum").string();
  writeTrajectoryTum(short_poses, traj);
  EXPECT_THROW(accumulateScans(scans.string(), short_poses, o), InvalidInput);
  std::filesystem::create_directories(dir / "empty");
  EXPECT_THROW(accumulateScans((dir / "empty").string(), poses, o), IoError);
  EXPECT_THROW(accumulateScans((dir / "nope").string(), poses, o), IoError);
  // a voxel so small that every point leaves the voxel-key range (was: an empty map)
  AccumulateOptions tiny = o;
  tiny.map.voxel_m = 1e-9;
  EXPECT_THROW(accumulateScans(scans.string(), poses, tiny), InvalidInput);
  // a corrupt scan names its file
  std::ofstream((scans / "scan_1.pcd").string()) << "# .PCD v0.7\nFIELDS x y\n";
  try {
    accumulateScans(scans.string(), poses, o);
    FAIL() << "no throw";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("scan_1.pcd"), std::string::npos) << e.what();
  }
}

TEST(MappingVoxelMap, RealBalmScansAgreeWithTheMap) {
  VDBLOC_REQUIRE_DATA("balm_seq/poses.txt");
  const auto d = vdbloc::test::dataDir() / "balm_seq";
  AccumulateOptions o;
  o.count = 5;  // scans 0..4
  o.map.voxel_m = 0.2;
  const VoxelMap m = accumulateScans(d.string(), (d / "poses.txt").string(), o);
  const PointCloud map = m.toCloud();
  EXPECT_EQ(m.stats().scans, 5u);
  EXPECT_GT(map.size(), 50000u);
  // scan 9 (5 after the last mapped one) placed by its pose lies on the map: the data README gives a
  // median nearest-neighbour distance of about 0.12 m between scans 5 apart
  const Trajectory poses = readTrajectory((d / "poses.txt").string());
  ReadOptions ro;
  ro.non_finite = NonFinitePolicy::Drop;
  PointCloud scan = readPointCloud((d / "scan_009.pcd").string(), ro);
  PointCloud sub;
  for (std::size_t i = 0; i < scan.size(); i += 10)
    if (scan.point(i).norm() < 30.f) sub.push_back(scan.point(i));
  for (auto& p : sub.points) p.head<3>() = (poses[9].T.cast<float>() * p.head<3>());
  const CloudMetrics cm = compareClouds(sub, map);
  EXPECT_LT(cm.median_deviation_m, 0.2);
  EXPECT_GT(overlapRatio(sub, map, 0.3), 0.7);
}

TEST(MappingVoxelMap, CliAccumulateToNanoVdb) {
  VDBLOC_REQUIRE_DATA("balm_seq/poses.txt");
  const auto d = vdbloc::test::dataDir() / "balm_seq";
  const auto out = vdbloc::test::scratchDir("acc_nvdb") / "map.nvdb";
  const std::string cmd = vdbloc::test::cliPath() + " map accumulate --scans " + d.string() + " --poses " + (d / "poses.txt").string() +
                          " --count 2 --voxel 0.3 --max-range 20 --nvdb-voxel 0.3 -o " + out.string() + " --json > /dev/null";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  const LevelSetMap lsm = LevelSetMap::load(out.string());
  EXPECT_FALSE(lsm.empty());
  EXPECT_NEAR(lsm.voxelSize(), 0.3, 1e-9);
  const std::string bad = vdbloc::test::cliPath() + " map accumulate --scans " + d.string() + " --poses " + (d / "poses.txt").string() +
                          " -o /tmp/x.stl 2>/dev/null";
  EXPECT_NE(std::system(bad.c_str()), 0);
}

TEST(MappingTo2d, FloorAndWallProjectToFreeAndOccupied) {
  PointCloud c;
  for (int i = 0; i < 80; ++i)
    for (int j = 0; j < 80; ++j) c.push_back({0.05f * i, 0.05f * j, 0.f});  // floor 4 x 4 m
  for (int j = 0; j < 80; ++j)
    for (int k = 0; k < 26; ++k) c.push_back({3.0f, 0.05f * j, 0.25f + 0.05f * k});  // wall x = 3, 0.25-1.5 m
  c.push_back({1.0f, 1.0f, 3.0f});  // a ceiling lamp above the obstacle band: ignored
  const auto dir = vdbloc::test::scratchDir("to2d");
  const std::string y = (dir / "grid.yaml").string();
  Projection2dSettings s;
  s.resolution_m = 0.1;
  const Projection2dStats st = projectTo2d(c, y, s);
  EXPECT_EQ(st.other_points, 1u);
  EXPECT_GT(st.occupied, 30u);
  const twod::OccupancyGrid g = twod::OccupancyGrid::load(y);
  EXPECT_DOUBLE_EQ(g.resolution(), 0.1);
  EXPECT_EQ(g.classAt(3.02, 2.0), twod::CellClass::Occupied);
  EXPECT_EQ(g.classAt(1.5, 2.0), twod::CellClass::Free);
  EXPECT_EQ(g.classAt(1.0, 1.0), twod::CellClass::Free);  // the lamp does not block
  EXPECT_EQ(g.classAt(4.3, 2.0), twod::CellClass::Unknown);  // margin
  EXPECT_EQ(st.occupied + st.free + st.unknown, static_cast<std::size_t>(st.width) * static_cast<std::size_t>(st.height));
  EXPECT_THROW(projectTo2d(PointCloud{}, y, s), InvalidInput);
  s.obstacle_max_m = 0.1;
  EXPECT_THROW(projectTo2d(c, y, s), InvalidInput);
  const std::string bad = vdbloc::test::cliPath() + " map to2d /nonexistent.pcd -o " + y + " 2>/dev/null";
  EXPECT_NE(std::system(bad.c_str()), 0);
}
