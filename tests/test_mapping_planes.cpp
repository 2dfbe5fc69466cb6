// Planar maps by 3D Hough transform, OctoMap .bt reader.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <sstream>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/mapping/hough_planes.hpp"
#include "vdbloc/mapping/octomap_io.hpp"

using namespace vdbloc;

namespace {
std::string btHeader(int size) {
  return "# Octomap OcTree binary file\n# test tree\nid OcTree\nsize " + std::to_string(size) + "\nres 0.1\ndata\n";
}
// Root -> child 7 -> child 0 (x14) -> node at depth 15 with occupied child 0, free child 1, occupied child 7.
std::string tinyTree() {
  std::string b;
  b += '\x00';
  b += '\xC0';
  for (int i = 0; i < 14; ++i) {
    b += '\x03';
    b += '\x00';
  }
  b += '\x06';
  b += '\x80';
  return b;
}
void writeFile(const std::string& p, const std::string& s) {
  std::ofstream f(p, std::ios::binary);
  f << s;
}
}  // namespace

TEST(MappingOctomap, TinyTreeDecodesToKnownLeafCentres) {
  const auto dir = vdbloc::test::scratchDir("octomap");
  const std::string p = (dir / "tiny.bt").string();
  writeFile(p, btHeader(19) + tinyTree());
  OctomapInfo info;
  const PointCloud c = readOctomapBinary(p, true, &info);
  ASSERT_EQ(c.size(), 2u);
  EXPECT_EQ(info.occupied_leaves, 2u);
  EXPECT_EQ(info.free_leaves, 1u);
  EXPECT_EQ(info.nodes_read, 19u);
  EXPECT_DOUBLE_EQ(info.resolution_m, 0.1);
  // key 32768 -> (0 + 0.5) * res, key 32769 -> 1.5 * res
  EXPECT_NEAR(c.points[0].x(), 0.05f, 1e-6);
  EXPECT_NEAR(c.points[0].y(), 0.05f, 1e-6);
  EXPECT_NEAR(c.points[0].z(), 0.05f, 1e-6);
  EXPECT_NEAR(c.points[1].x(), 0.15f, 1e-6);
  EXPECT_NEAR(c.points[1].y(), 0.15f, 1e-6);
  EXPECT_NEAR(c.points[1].z(), 0.15f, 1e-6);
}

TEST(MappingOctomap, PrunedLeafExpands) {
  // root whose child 0 is an occupied leaf at depth 1 would be 32768^3 voxels: refuse to expand,
  // but read it as one centre when not expanding. A leaf at depth 15 (2x2x2 voxels) expands to 8.
  const auto dir = vdbloc::test::scratchDir("octomap_pruned");
  std::string b;
  b += '\x00';
  b += '\xC0';
  for (int i = 0; i < 13; ++i) {
    b += '\x03';
    b += '\x00';
  }
  b += '\x02';  // node at depth 14: child 0 occupied leaf at depth 15 (size 2)
  b += '\x00';
  const std::string p = (dir / "pruned.bt").string();
  writeFile(p, btHeader(16) + b);
  EXPECT_EQ(readOctomapBinary(p, true).size(), 8u);
  const PointCloud one = readOctomapBinary(p, false);
  ASSERT_EQ(one.size(), 1u);
  EXPECT_NEAR(one.points[0].x(), 0.1f, 1e-6);  // centre of keys [32768, 32770) -> 1.0 * res
  const std::string big = (dir / "big.bt").string();
  writeFile(big, btHeader(2) + std::string("\x02\x00", 2));
  EXPECT_THROW(readOctomapBinary(big, true), IoError);
  EXPECT_EQ(readOctomapBinary(big, false).size(), 1u);
}

TEST(MappingOctomap, MalformedFilesThrowNamingTheFile) {
  const auto dir = vdbloc::test::scratchDir("octomap_bad");
  const std::string trunc = (dir / "trunc.bt").string();
  std::string t = tinyTree();
  t.pop_back();
  writeFile(trunc, btHeader(19) + t);
  try {
    readOctomapBinary(trunc);
    FAIL() << "no throw";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("trunc.bt"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("truncated"), std::string::npos);
  }
  const std::string hdr = (dir / "hdr.bt").string();
  writeFile(hdr, "# Octomap ColorOcTree file\nid ColorOcTree\n");
  EXPECT_THROW(readOctomapBinary(hdr), IoError);
  const std::string id = (dir / "id.bt").string();
  writeFile(id, "# Octomap OcTree binary file\nid ColorOcTree\nsize 1\nres 0.1\ndata\n");
  EXPECT_THROW(readOctomapBinary(id), IoError);
  const std::string res = (dir / "res.bt").string();
  writeFile(res, "# Octomap OcTree binary file\nid OcTree\nsize 19\nres -1\ndata\n" + tinyTree());
  EXPECT_THROW(readOctomapBinary(res), IoError);
  const std::string count = (dir / "count.bt").string();
  writeFile(count, btHeader(40) + tinyTree());
  EXPECT_THROW(readOctomapBinary(count), IoError);
  EXPECT_THROW(readOctomapBinary((dir / "missing.bt").string()), IoError);
}

TEST(MappingOctomap, RealBuildingFr079) {
  VDBLOC_REQUIRE_DATA("octomap_fr079/geb079.bt");
  OctomapInfo info;
  const PointCloud c = readOctomapBinary((vdbloc::test::dataDir() / "octomap_fr079/geb079.bt").string(), false, &info);
  EXPECT_EQ(info.occupied_leaves, 143729u);  // as the data README states
  EXPECT_EQ(c.size(), info.occupied_leaves);
  EXPECT_DOUBLE_EQ(info.resolution_m, 0.08);
  Eigen::Vector3f lo, hi;
  ASSERT_TRUE(c.bounds(lo, hi));
  const Eigen::Vector3f ext = hi - lo;  // ~39 x 15 x 3 m building
  EXPECT_NEAR(ext.x(), 39.0f, 4.0f);
  EXPECT_NEAR(ext.y(), 15.0f, 3.0f);
  EXPECT_LT(ext.z(), 6.0f);
}

TEST(MappingPlanes, SyntheticBuildingRecallAndAccuracy) {
  PlaneSceneSettings ps;
  ps.point_spacing_m = 0.1;
  std::vector<PlaneRectangle> truth;
  const PointCloud cloud = makePlaneScene(ps, truth);
  ASSERT_EQ(truth.size(), 11u);
  HoughPlaneSettings s;
  const PlaneMap m = extractPlanes(cloud, s);
  const PlaneEvaluation e = evaluatePlanes(m, truth);
  EXPECT_EQ(e.detected, truth.size());
  EXPECT_LT(e.max_angle_error_deg, 1.0);
  EXPECT_LT(e.max_offset_error_m, 0.02);
  EXPECT_GT(e.mean_area_ratio, 0.8);
  EXPECT_LT(m.modelBytes() * 50, m.cloudBytes());  // the model is far smaller than the cloud
  for (const auto& p : m.patches) {
    EXPECT_NEAR(p.normal.norm(), 1.0, 1e-9);
    EXPECT_GE(p.polygon.size(), 3u);
    EXPECT_FALSE(p.triangles.empty());
    EXPECT_GT(p.polygon_area_m2, 0.0);
    for (const auto& v : p.polygon) EXPECT_NEAR(p.normal.dot(v), p.d, 1e-6);  // polygons lie in their plane
    for (const auto& v : p.mesh_vertices) EXPECT_NEAR(p.normal.dot(v), p.d, 1e-6);
    for (const auto& t : p.triangles)
      for (auto i : t) ASSERT_LT(i, p.mesh_vertices.size());
  }
  // deterministic
  const PlaneMap m2 = extractPlanes(cloud, s);
  ASSERT_EQ(m2.patches.size(), m.patches.size());
  for (std::size_t i = 0; i < m.patches.size(); ++i) EXPECT_EQ(m.patches[i].d, m2.patches[i].d);
}

TEST(MappingPlanes, VerticalHorizontalConstraintSnapsNormals) {
  PlaneSceneSettings ps;
  ps.point_spacing_m = 0.1;
  ps.tilted = false;
  std::vector<PlaneRectangle> truth;
  const PointCloud cloud = makePlaneScene(ps, truth);
  HoughPlaneSettings s;
  s.orientation = PlaneOrientation::VerticalHorizontal;
  const PlaneMap m = extractPlanes(cloud, s);
  const PlaneEvaluation e = evaluatePlanes(m, truth);
  EXPECT_EQ(e.detected, truth.size());
  for (const auto& p : m.patches) {
    const bool horizontal = std::abs(p.normal.z()) == 1.0, vertical = p.normal.z() == 0.0;
    EXPECT_TRUE(horizontal || vertical) << p.normal.transpose();
  }
  // a tilted-only scene yields no vertical/horizontal planes except the floor-like ones
  PlaneSceneSettings pt;
  pt.point_spacing_m = 0.1;
  std::vector<PlaneRectangle> t2;
  const PlaneMap m2 = extractPlanes(makePlaneScene(pt, t2), s);
  for (const auto& p : m2.patches) EXPECT_TRUE(std::abs(p.normal.z()) == 1.0 || p.normal.z() == 0.0);
}

TEST(MappingPlanes, ConvexHullPatchesAndExport) {
  PlaneSceneSettings ps;
  ps.point_spacing_m = 0.1;
  ps.tilted = false;
  std::vector<PlaneRectangle> truth;
  const PointCloud cloud = makePlaneScene(ps, truth);
  HoughPlaneSettings s;
  s.concave = false;
  const PlaneMap m = extractPlanes(cloud, s);
  ASSERT_FALSE(m.patches.empty());
  const auto dir = vdbloc::test::scratchDir("planes_export");
  const std::string ply = (dir / "p.ply").string(), obj = (dir / "p.obj").string();
  writePlanes(ply, m);
  writePlanes(obj, m);
  std::size_t nv = 0, nf = 0, nobj = 0;
  for (const auto& p : m.patches) {
    nv += p.mesh_vertices.size();
    nf += p.triangles.size();
    nobj += p.mesh_vertices.size() + (p.mesh_is_polygon ? 0 : p.polygon.size());
  }
  std::ifstream f(ply);
  std::stringstream ss;
  ss << f.rdbuf();
  EXPECT_NE(ss.str().find("element vertex " + std::to_string(nv)), std::string::npos);
  EXPECT_NE(ss.str().find("element face " + std::to_string(nf)), std::string::npos);
  std::ifstream g(obj);
  std::string line;
  std::size_t v = 0, fc = 0;
  while (std::getline(g, line)) {
    v += line.rfind("v ", 0) == 0;
    fc += line.rfind("f ", 0) == 0;
  }
  EXPECT_EQ(v, nobj);
  EXPECT_EQ(fc, nf);
  EXPECT_THROW(writePlanes((dir / "p.stl").string(), m), InvalidInput);
  EXPECT_THROW(writePlanes("/nonexistent_dir_vdbloc/p.ply", m), IoError);
}

TEST(MappingPlanes, BadInputThrows) {
  PointCloud empty, nan_only;
  nan_only.push_back({std::nanf(""), 0.f, 0.f});
  EXPECT_THROW(extractPlanes(empty), InvalidInput);
  EXPECT_THROW(extractPlanes(nan_only), InvalidInput);
  PointCloud c;
  c.push_back({0.f, 0.f, 0.f});
  HoughPlaneSettings s;
  s.angle_step_deg = 0.0;
  EXPECT_THROW(extractPlanes(c, s), InvalidInput);
  s = HoughPlaneSettings{};
  s.section_overlap = 0.9;
  EXPECT_THROW(extractPlanes(c, s), InvalidInput);
  s = HoughPlaneSettings{};
  s.inlier_distance_m = -1;
  EXPECT_THROW(extractPlanes(c, s), InvalidInput);
  PointCloud far;  // millimetre units mistaken for metres at a 1e-9 m voxel
  far.push_back({1e3f, 0.f, 0.f});
  s = HoughPlaneSettings{};
  s.voxel_m = 1e-9;
  EXPECT_THROW(extractPlanes(far, s), InvalidInput);
  // a single point: no plane, no crash
  EXPECT_TRUE(extractPlanes(c).patches.empty());
  // a synthetic scene far too dense to sample (spacing 1e-4 m ran for hours; 1e-9 m overflowed the
  // per-rectangle counts and returned one point per plane)
  std::vector<PlaneRectangle> truth;
  PlaneSceneSettings ps;
  ps.point_spacing_m = 1e-9;
  EXPECT_THROW(makePlaneScene(ps, truth), InvalidInput);
}

TEST(MappingPlanes, RealMapsGivePlausiblePatches) {
  VDBLOC_REQUIRE_DATA("octomap_fr079/geb079.bt");
  VDBLOC_REQUIRE_DATA("hdl_map/map2.pcd");
  const PlaneMap b = extractPlanes(readMapCloud((vdbloc::test::dataDir() / "octomap_fr079/geb079.bt").string()));
  std::size_t vertical = 0, horizontal = 0;
  for (const auto& p : b.patches) {
    vertical += std::abs(p.normal.z()) < 0.1;
    horizontal += std::abs(p.normal.z()) > 0.99;
  }
  EXPECT_GT(vertical, 20u);   // building walls
  EXPECT_GT(horizontal, 1u);  // floor / ceiling
  EXPECT_GT(static_cast<double>(b.explained_points), 0.5 * static_cast<double>(b.voxel_points));
  const PlaneMap h = extractPlanes(readMapCloud((vdbloc::test::dataDir() / "hdl_map/map2.pcd").string()));
  double ground = 0;
  for (const auto& p : h.patches)
    if (std::abs(p.normal.z()) > 0.98) ground = std::max(ground, p.area_m2);
  EXPECT_GT(ground, 50.0);  // the site's ground is a large horizontal patch
}
