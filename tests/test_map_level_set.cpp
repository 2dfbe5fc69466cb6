// LevelSetMap: build validation, file round trip, and corrupt / foreign / truncated files.
#include <gtest/gtest.h>

#include <cstddef>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <nanovdb/NanoVDB.h>
#include <nlohmann/json.hpp>

#include "raycast_shapes.hpp"
#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/raycast/virtual_scanner.hpp"

using namespace vdbloc;

namespace {
LevelSetMap smallMap() {
  LevelSetBuildSettings s;
  s.voxel_m = 0.05;
  s.source = "unit-test sphere";
  return LevelSetMap::build(test::sphereCloud({0, 0, 0}, 0.8f, 0.04f), s);
}
std::string readAll(const std::string& p) {
  std::ifstream f(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}
void writeAll(const std::string& p, const std::string& s) { std::ofstream(p, std::ios::binary) << s; }

/// CRC-32 (zlib's polynomial), as the map file's trailing checksum.
std::uint32_t crc32(const std::string& s, std::size_t n) {
  std::uint32_t c = 0xFFFFFFFFu;
  for (std::size_t i = 0; i < n; ++i) {
    c ^= static_cast<unsigned char>(s[i]);
    for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
  }
  return ~c;
}
/// Recomputes the trailing checksum after an edit (a corrupt grid that passes the file check).
std::string withChecksum(std::string b) {
  const std::uint32_t c = crc32(b, b.size() - 4);
  std::memcpy(&b[b.size() - 4], &c, 4);
  return b;
}

template <typename F>
void expectIoError(F&& f, const std::string& path, const std::string& what) {
  try {
    f();
    ADD_FAILURE() << "no IoError for " << what;
  } catch (const IoError& e) {
    EXPECT_EQ(e.path(), path);
    EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
  }
}
}  // namespace

TEST(MapLevelSet, BuildRecordsMetadata) {
  const LevelSetMap m = smallMap();
  const LevelSetMapInfo& i = m.info();
  EXPECT_FALSE(m.empty());
  EXPECT_EQ(i.source, "unit-test sphere");
  EXPECT_DOUBLE_EQ(i.voxel_m, 0.05);
  EXPECT_NEAR(i.half_thickness_m, 0.05, 1e-9);
  EXPECT_NEAR(i.band_m, 0.15, 1e-6);
  EXPECT_EQ(i.point_count, m.points().size());
  EXPECT_GT(i.active_voxels, 1000u);
  EXPECT_EQ(i.grid_bytes, m.gridBytes());
  EXPECT_NEAR(i.points_min.x(), -0.8, 0.01);
  EXPECT_NEAR(i.points_max.z(), 0.8, 0.01);
  EXPECT_LT(i.grid_min.x(), i.points_min.x());
  EXPECT_GT(i.build_ms, 0.0);
  EXPECT_TRUE(m.points().hasNormals());
  // PCA normals of a sphere are radial
  for (std::size_t k = 0; k < m.points().size(); k += 37)
    EXPECT_GT(std::abs(m.points().normals[k].head<3>().dot(m.points().point(k).normalized())), 0.95f);
}

TEST(MapLevelSet, BuildRejectsBadInput) {
  EXPECT_THROW(LevelSetMap::build(PointCloud()), InvalidInput);
  PointCloud nan;
  nan.push_back(Eigen::Vector3f(std::nanf(""), 0, 0));
  EXPECT_THROW(LevelSetMap::build(nan), InvalidInput);
  PointCloud one;
  one.push_back(Eigen::Vector3f(1, 2, 3));
  LevelSetBuildSettings bad;
  bad.voxel_m = 0;
  EXPECT_THROW(LevelSetMap::build(one, bad), InvalidInput);
  bad = {};
  bad.half_thickness_voxels = 0.1;
  EXPECT_THROW(LevelSetMap::build(one, bad), InvalidInput);
  // a single point is a ball surfel: valid, tiny map
  const LevelSetMap m = LevelSetMap::build(one);
  EXPECT_EQ(m.points().size(), 1u);
  EXPECT_EQ(m.points().normals[0].squaredNorm(), 0.f);
  // non-finite points are dropped, the rest is kept
  PointCloud mixed = test::sphereCloud({0, 0, 0}, 0.5f, 0.05f);
  const std::size_t n = mixed.size();
  mixed.push_back(Eigen::Vector3f(std::nanf(""), 0, 0));
  mixed.push_back(Eigen::Vector3f(0, std::numeric_limits<float>::infinity(), 0));
  EXPECT_EQ(LevelSetMap::build(mixed).points().size(), n);
}

TEST(MapLevelSet, SaveLoadRoundTrip) {
  const auto dir = test::scratchDir("map_rt");
  const std::string p = (dir / "m.nvdb").string();
  const LevelSetMap m = smallMap();
  m.save(p);
  const LevelSetMap l = LevelSetMap::load(p);
  EXPECT_EQ(l.gridBytes(), m.gridBytes());
  EXPECT_EQ(0, std::memcmp(l.gridData(), m.gridData(), m.gridBytes()));
  EXPECT_EQ(0, std::memcmp(l.indexGridData(), m.indexGridData(), m.indexGridBytes()));
  EXPECT_EQ(l.points().size(), m.points().size());
  EXPECT_EQ(l.info().source, m.info().source);
  EXPECT_EQ(l.info().active_voxels, m.info().active_voxels);
  VirtualScanner a(m, SensorModel::preset("vlp16"), Backend::Cpu), b(l, SensorModel::preset("vlp16"), Backend::Cpu);
  const Pose3 T = poseFromXYZRPY(-2, 0.1, 0, 0, 0, 0);
  const ScanResult ra = a.cast(T), rb = b.cast(T);
  ASSERT_GT(ra.hitCount(), 100u);
  EXPECT_EQ(ra.range_m, rb.range_m);
  EXPECT_FALSE(std::filesystem::exists(p + ".tmp"));
}

TEST(MapLevelSet, CorruptForeignTruncatedFilesAreIoErrors) {
  const auto dir = test::scratchDir("map_bad");
  const std::string good = (dir / "good.nvdb").string();
  smallMap().save(good);
  const std::string bytes = readAll(good);

  const std::string flip = (dir / "flip.nvdb").string();
  std::string b = bytes;
  b[b.size() / 2] ^= 0x20;
  writeAll(flip, b);
  expectIoError([&] { LevelSetMap::load(flip); }, flip, "checksum");

  const std::string trunc = (dir / "trunc.nvdb").string();
  writeAll(trunc, bytes.substr(0, bytes.size() - 100));
  expectIoError([&] { LevelSetMap::load(trunc); }, trunc, "truncated");

  const std::string tiny = (dir / "tiny.nvdb").string();
  writeAll(tiny, bytes.substr(0, 10));
  expectIoError([&] { LevelSetMap::load(tiny); }, tiny, "too short");

  const std::string foreign = (dir / "foreign.nvdb").string();
  writeAll(foreign, "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\n" + std::string(200, 'x'));
  expectIoError([&] { LevelSetMap::load(foreign); }, foreign, "bad magic");

  const std::string ver = (dir / "ver.nvdb").string();
  b = bytes;
  b[8] = 99;
  writeAll(ver, b);
  expectIoError([&] { LevelSetMap::load(ver); }, ver, "version");

  const std::string missing = (dir / "missing.nvdb").string();
  expectIoError([&] { LevelSetMap::load(missing); }, missing, "cannot open");

  // A corrupt NanoVDB tree behind a valid file checksum: the raycast's walks over the announced
  // node arrays and child links read far outside the grid (SIGSEGV); now refused at load.
  {
    std::uint32_t H = 0;
    std::memcpy(&H, bytes.data() + 12, 4);
    const std::size_t grid = 40 + H;  // the distance grid's section
    const std::size_t tree = grid + sizeof(nanovdb::GridData);
    using TreeData = nanovdb::NanoTree<float>::DataType;
    const std::string counts = (dir / "counts.nvdb").string();
    b = bytes;
    const std::uint32_t many = 0x7fffffff;  // leaf count
    std::memcpy(&b[tree + offsetof(TreeData, mNodeCount)], &many, 4);
    writeAll(counts, withChecksum(b));
    expectIoError([&] { LevelSetMap::load(counts); }, counts, "corrupt NanoVDB tree");

    const std::string link = (dir / "link.nvdb").string();
    b = bytes;
    std::uint64_t upper_off = 0;
    std::memcpy(&upper_off, &b[tree + offsetof(TreeData, mNodeOffset) + 2 * 8], 8);
    using UpperData = nanovdb::NanoUpper<float>::DataType;
    const std::size_t upper = tree + upper_off;
    const auto* mask = reinterpret_cast<const std::uint64_t*>(&b[upper + offsetof(UpperData, mChildMask)]);
    std::size_t n = 0;
    while (n < 32768 && !((mask[n / 64] >> (n % 64)) & 1u)) ++n;
    ASSERT_LT(n, 32768u);
    std::int64_t child = 0;
    const std::size_t at = upper + offsetof(UpperData, mTable) + 8 * n;
    std::memcpy(&child, &b[at], 8);
    child += 1 << 30;  // a link 1 GiB past its lower node
    std::memcpy(&b[at], &child, 8);
    writeAll(link, withChecksum(b));
    expectIoError([&] { LevelSetMap::load(link); }, link, "child link");

    const std::string index = (dir / "index.nvdb").string();
    b = bytes;
    const std::uint32_t one = 1;  // grid index 1 of 1 grid: GridHandle walked past the buffer
    std::memcpy(&b[grid + offsetof(nanovdb::GridData, mGridIndex)], &one, 4);
    writeAll(index, withChecksum(b));
    expectIoError([&] { LevelSetMap::load(index); }, index, "corrupt NanoVDB grid header");
  }

  // a folder given as the map file (was std::bad_alloc, no file name)
  const std::string folder = (dir / "folder.nvdb").string();
  std::filesystem::create_directories(folder);
  expectIoError([&] { LevelSetMap::load(folder); }, folder, "directory");

  // a plain NanoVDB grid file is recognised and refused with a hint
  const std::string plain = (dir / "plain.nvdb").string();
  writeAll(plain, bytes.substr(40 + std::size_t(*reinterpret_cast<const std::uint32_t*>(bytes.data() + 12))));
  expectIoError([&] { LevelSetMap::load(plain); }, plain, "plain NanoVDB");
}

TEST(MapLevelSet, CliBuildInfoRaycast) {
  const auto dir = test::scratchDir("map_cli");
  const std::string pcd = (dir / "sphere.pcd").string(), nvdb = (dir / "sphere.nvdb").string(),
                    hits = (dir / "hits.pcd").string(), js = (dir / "out.json").string();
  writePointCloud(pcd, test::sphereCloud({0, 0, 0}, 1.f, 0.04f));
  const std::string cli = test::cliPath();
  ASSERT_EQ(std::system((cli + " map build " + pcd + " -o " + nvdb + " --voxel 0.05 --json > " + js).c_str()), 0);
  auto j = nlohmann::json::parse(readAll(js));
  EXPECT_EQ(j["points"].get<std::size_t>(), test::sphereCloud({0, 0, 0}, 1.f, 0.04f).size());
  EXPECT_DOUBLE_EQ(j["voxel_m"].get<double>(), 0.05);
  ASSERT_EQ(std::system((cli + " map info " + nvdb + " --json > " + js).c_str()), 0);
  EXPECT_GT(nlohmann::json::parse(readAll(js))["active_voxels"].get<std::size_t>(), 1000u);
  ASSERT_EQ(std::system((cli + " info " + nvdb + " --json > " + js).c_str()), 0);
  EXPECT_EQ(nlohmann::json::parse(readAll(js))["kind"], "vdbloc level-set map");
  ASSERT_EQ(std::system((cli + " raycast --map " + nvdb + " --sensor vlp16 --pose -3 0 0 0 0 0 --backend cpu -o " +
                         hits + " --json > " + js).c_str()), 0);
  j = nlohmann::json::parse(readAll(js));
  EXPECT_EQ(j["rays"].get<std::size_t>(), 28800u);
  EXPECT_EQ(j["backend"], "cpu");
  const PointCloud h = readPointCloud(hits);
  EXPECT_EQ(h.size(), j["hits"].get<std::size_t>());
  EXPECT_TRUE(h.hasNormals());
  // hits lie on the unit sphere: within 0.6 voxel even at grazing incidence (sub-voxel refinement)
  for (std::size_t i = 0; i < h.size(); ++i) ASSERT_NEAR(h.point(i).norm(), 1.f, 0.03f);
  // bad input: one line on stderr, exit status 1
  const std::string bad = (dir / "bad.nvdb").string();
  writeAll(bad, "not a map");
  EXPECT_NE(std::system((cli + " map info " + bad + " 2> " + js).c_str()), 0);
  const std::string err = readAll(js);
  EXPECT_NE(err.find("vdbloc: error: " + bad), std::string::npos) << err;
}
