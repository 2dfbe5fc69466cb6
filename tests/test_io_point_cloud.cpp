// Point-cloud I/O: real files (values checked against tools/read_reference_values.py, which parses
// the raw bytes with numpy and its own LZF decoder), round trips in every format/encoding, and
// every bad-input case (truncation per encoding, wrong header counts, NaN/Inf, empty, unknown
// extension, missing file).
#include <pcl/io/pcd_io.h>
#include <pcl/io/ply_io.h>
#include <pcl/point_types.h>

#include <cmath>
#include <fstream>
#include <limits>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/io/point_cloud_io.hpp"

using namespace vdbloc;
namespace fs = std::filesystem;

namespace {

std::string dataFile(const std::string& rel) { return (test::dataDir() / rel).string(); }

void expectPoint(const PointCloud& c, std::size_t i, double x, double y, double z) {
  // The reference values are the float32 values printed as doubles: equal to float precision.
  EXPECT_FLOAT_EQ(c.points[i].x(), static_cast<float>(x)) << "point " << i;
  EXPECT_FLOAT_EQ(c.points[i].y(), static_cast<float>(y)) << "point " << i;
  EXPECT_FLOAT_EQ(c.points[i].z(), static_cast<float>(z)) << "point " << i;
  EXPECT_EQ(c.points[i].w(), 1.0f);
}

void expectBounds(const PointCloud& c, Eigen::Vector3d mn, Eigen::Vector3d mx) {
  Eigen::Vector3f a, b;
  ASSERT_TRUE(c.bounds(a, b));
  for (int k = 0; k < 3; ++k) {
    EXPECT_FLOAT_EQ(a[k], static_cast<float>(mn[k]));
    EXPECT_FLOAT_EQ(b[k], static_cast<float>(mx[k]));
  }
}

std::string slurp(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), {});
}
void spit(const fs::path& p, const std::string& s) {
  std::ofstream f(p, std::ios::binary | std::ios::trunc);
  f << s;
}

/// Expects IoError whose message names the file and contains `what`.
template <typename F>
void expectIoError(F&& f, const std::string& path, const std::string& what) {
  try {
    f();
    ADD_FAILURE() << "no IoError for " << path << " (expected '" << what << "')";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << "message: " << e.what();
  }
}

PointCloud makeCloud(std::size_t n, bool attrs) {
  PointCloud c;
  for (std::size_t i = 0; i < n; ++i) {
    const float t = static_cast<float>(i);
    c.push_back(Eigen::Vector3f(0.1f * t - 3.3f, std::sin(t) * 7.f, 1e-3f * t * t));
  }
  if (attrs) {
    c.intensity.resize(n);
    c.normals.resize(n);
    c.time_offset.resize(n);
    c.ring.resize(n);
    for (std::size_t i = 0; i < n; ++i) {
      c.intensity[i] = static_cast<float>(i % 256) + 0.25f;
      Eigen::Vector3f nv(std::cos(0.1f * i), std::sin(0.1f * i), 0.3f);
      nv.normalize();
      c.normals[i] = Eigen::Vector4f(nv.x(), nv.y(), nv.z(), 0.f);
      c.time_offset[i] = 1e-5f * static_cast<float>(i);
      c.ring[i] = static_cast<std::uint16_t>(i % 64);
    }
  }
  return c;
}

void expectSameCloud(const PointCloud& a, const PointCloud& b, bool attrs) {
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) ASSERT_EQ(a.points[i], b.points[i]) << "point " << i;
  if (!attrs) return;
  ASSERT_EQ(a.intensity, b.intensity);
  ASSERT_EQ(a.time_offset, b.time_offset);
  ASSERT_EQ(a.ring, b.ring);
  ASSERT_EQ(a.normals.size(), b.normals.size());
  for (std::size_t i = 0; i < a.normals.size(); ++i) ASSERT_EQ(a.normals[i], b.normals[i]);
}

}  // namespace

// ---- Real data ------------------------------------------------------------------------------

TEST(IoRealData, KittiPairPly) {
  VDBLOC_REQUIRE_DATA("kitti_pair");
  CloudFileInfo info;
  const PointCloud s = readPointCloud(dataFile("kitti_pair/source.ply"), {}, &info);
  // tools/read_reference_values.py: 69792 points, fields x y z scalar_intensity.
  ASSERT_EQ(s.size(), 69792u);
  EXPECT_EQ(info.format, CloudFormat::Ply);
  EXPECT_EQ(info.encoding, CloudEncoding::Binary);
  EXPECT_TRUE(s.hasIntensity());
  expectPoint(s, 0, 0.004045109264552593, 2.5751945972442627, -1.5272173881530762);
  expectPoint(s, 69791, -0.004093721974641085, 1.804250717163086, 0.3399392366409302);
  expectBounds(s, {-23.75901985168457, -52.00114059448242, -3.021289825439453},
               {18.47993278503418, 6.507869243621826, 9.172804832458496});
  const PointCloud t = readPointCloud(dataFile("kitti_pair/target.ply"));
  ASSERT_EQ(t.size(), 69088u);
  expectPoint(t, 0, 0.0031398916617035866, 2.570034980773926, -1.5241568088531494);
  expectPoint(t, 69087, -0.004370204173028469, 1.9261064529418945, 0.3628981113433838);
}

TEST(IoRealData, RoomScansBinaryCompressedPcd) {
  VDBLOC_REQUIRE_DATA("room_scans");
  CloudFileInfo info;
  const PointCloud c = readPointCloud(dataFile("room_scans/room_scan1.pcd"), {}, &info);
  // tools/read_reference_values.py (own LZF decoder): 112586 points.
  ASSERT_EQ(c.size(), 112586u);
  EXPECT_EQ(info.encoding, CloudEncoding::BinaryCompressed);
  EXPECT_FALSE(c.hasIntensity());
  expectPoint(c, 0, 0.10718189924955368, 0.0529458187520504, 1.6857659816741943);
  expectPoint(c, 112585, 0.0016759870341047645, 0.0008218492730520666, -0.10998419672250748);
  expectBounds(c, {-13.799779891967773, -6.492819786071777, -1.3517049551010132},
               {15.447110176086426, 7.979565143585205, 1.7090929746627808});
  const PointCloud c2 = readPointCloud(dataFile("room_scans/room_scan2.pcd"));
  ASSERT_EQ(c2.size(), 112624u);
  expectPoint(c2, 0, 0.10515809804201126, 0.0583319291472435, 1.6957420110702515);
}

TEST(IoRealData, BalmSeqAndHdlMapBinaryPcd) {
  VDBLOC_REQUIRE_DATA("balm_seq");
  VDBLOC_REQUIRE_DATA("hdl_map");
  const PointCloud b = readPointCloud(dataFile("balm_seq/scan_000.pcd"));
  ASSERT_EQ(b.size(), 73452u);  // tools/read_reference_values.py
  EXPECT_TRUE(b.hasIntensity());
  expectPoint(b, 0, -8.208431243896484, 0.8606574535369873, 8.384442329406738);
  expectPoint(b, 73451, -22.212488174438477, -4.079528331756592, -1.8420984745025635);
  const PointCloud b89 = readPointCloud(dataFile("balm_seq/scan_089.pcd"));
  ASSERT_EQ(b89.size(), 80151u);
  expectBounds(b89, {-451.0780944824219, -16.110700607299805, -2.7380642890930176},
               {10.614839553833008, 128.86280822753906, 108.15420532226562});
  CloudFileInfo info;
  const PointCloud m = readPointCloud(dataFile("hdl_map/map2.pcd"), {}, &info);
  ASSERT_EQ(m.size(), 101080u);
  EXPECT_EQ(info.encoding, CloudEncoding::Binary);
  expectPoint(m, 0, -14.778386116027832, -14.173887252807617, -1.5536226034164429);
  expectPoint(m, 101079, 13.921614646911621, 14.226113319396973, 1.0463775396347046);
  expectBounds(m, {-14.978385925292969, -14.47388744354248, -1.7536225318908691},
               {13.921614646911621, 14.42611312866211, 2.4463775157928467});
}

TEST(IoRealData, AgreesWithPclReader) {
  // PCL's own reader on the same files gives the same points (PCL is the peer for PCD).
  VDBLOC_REQUIRE_DATA("room_scans");
  VDBLOC_REQUIRE_DATA("hdl_map");
  VDBLOC_REQUIRE_DATA("kitti_pair");
  for (const std::string f : {"room_scans/room_scan1.pcd", "hdl_map/map2.pcd", "kitti_pair/target.ply"}) {
    pcl::PointCloud<pcl::PointXYZ> pc;
    const bool ply = f.substr(f.size() - 4) == ".ply";
    ASSERT_EQ(ply ? pcl::io::loadPLYFile(dataFile(f), pc) : pcl::io::loadPCDFile(dataFile(f), pc), 0) << f;
    const PointCloud c = readPointCloud(dataFile(f));
    ASSERT_EQ(c.size(), pc.size());
    for (std::size_t i = 0; i < c.size(); i += 97) {
      ASSERT_EQ(c.points[i].x(), pc[i].x);
      ASSERT_EQ(c.points[i].y(), pc[i].y);
      ASSERT_EQ(c.points[i].z(), pc[i].z);
    }
  }
}

TEST(IoRealData, InspectReadsHeaderOnly) {
  VDBLOC_REQUIRE_DATA("room_scans");
  const CloudFileInfo info = inspectPointCloud(dataFile("room_scans/room_scan1.pcd"));
  EXPECT_EQ(info.points_in_file, 112586u);
  EXPECT_EQ(info.fields.size(), 3u);
  EXPECT_EQ(info.encoding, CloudEncoding::BinaryCompressed);
}

// ---- Round trips ----------------------------------------------------------------------------

struct RoundTripCase {
  std::string ext;
  CloudEncoding enc;
  bool attrs;       // all attributes survive
  bool intensity;   // intensity survives
};

class IoRoundTrip : public ::testing::TestWithParam<RoundTripCase> {};

TEST_P(IoRoundTrip, ExactValues) {
  const auto& p = GetParam();
  const auto dir = test::scratchDir("io_rt");
  const PointCloud c = makeCloud(1000, true);
  const std::string path = (dir / ("cloud" + p.ext)).string();
  WriteOptions w;
  w.encoding = p.enc;
  writePointCloud(path, c, w);
  CloudFileInfo info;
  const PointCloud r = readPointCloud(path, {}, &info);
  expectSameCloud(c, r, p.attrs);
  if (p.intensity) { EXPECT_EQ(c.intensity, r.intensity); }
  if (p.enc != CloudEncoding::Default) { EXPECT_EQ(info.encoding, p.enc); }
  // No temporary file left behind.
  std::size_t files = 0;
  for (auto& e : fs::directory_iterator(dir)) { (void)e; ++files; }
  EXPECT_EQ(files, 1u);
  fs::remove_all(dir);
}

INSTANTIATE_TEST_SUITE_P(
    AllFormats, IoRoundTrip,
    ::testing::Values(RoundTripCase{".pcd", CloudEncoding::Default, true, true},
                      RoundTripCase{".pcd", CloudEncoding::Ascii, true, true},
                      RoundTripCase{".pcd", CloudEncoding::Binary, true, true},
                      RoundTripCase{".pcd", CloudEncoding::BinaryCompressed, true, true},
                      RoundTripCase{".ply", CloudEncoding::Binary, true, true},
                      RoundTripCase{".ply", CloudEncoding::Ascii, true, true},
                      RoundTripCase{".ply", CloudEncoding::BinaryBigEndian, true, true},
                      RoundTripCase{".bin", CloudEncoding::Default, false, true},
                      RoundTripCase{".xyz", CloudEncoding::Default, true, true},
                      RoundTripCase{".csv", CloudEncoding::Default, true, true},
                      RoundTripCase{".txt", CloudEncoding::Default, true, true}),
    [](const auto& info) {
      std::string s = info.param.ext.substr(1) + "_" + toString(info.param.enc);
      return s;
    });

TEST(IoRoundTrip, PclReadsWhatWeWrite) {
  const auto dir = test::scratchDir("io_pcl");
  const PointCloud c = makeCloud(500, true);
  for (auto enc : {CloudEncoding::Ascii, CloudEncoding::Binary, CloudEncoding::BinaryCompressed}) {
    const std::string path = (dir / "c.pcd").string();
    WriteOptions w;
    w.encoding = enc;
    writePointCloud(path, c, w);
    pcl::PointCloud<pcl::PointXYZI> pc;
    ASSERT_EQ(pcl::io::loadPCDFile(path, pc), 0) << toString(enc);
    ASSERT_EQ(pc.size(), c.size());
    for (std::size_t i = 0; i < c.size(); ++i) {
      ASSERT_EQ(pc[i].x, c.points[i].x());
      ASSERT_EQ(pc[i].z, c.points[i].z());
      ASSERT_EQ(pc[i].intensity, c.intensity[i]);
    }
  }
  fs::remove_all(dir);
}

TEST(IoRoundTrip, PclReadsOurPly) {
  const auto dir = test::scratchDir("io_pclply");
  const PointCloud c = makeCloud(400, true);
  for (auto enc : {CloudEncoding::Binary, CloudEncoding::Ascii, CloudEncoding::BinaryBigEndian}) {
    const std::string path = (dir / "c.ply").string();
    WriteOptions w;
    w.encoding = enc;
    writePointCloud(path, c, w);
    pcl::PointCloud<pcl::PointXYZI> pc;
    ASSERT_EQ(pcl::io::loadPLYFile(path, pc), 0) << toString(enc);
    ASSERT_EQ(pc.size(), c.size());
    for (std::size_t i = 0; i < c.size(); ++i) {
      ASSERT_EQ(pc[i].x, c.points[i].x()) << toString(enc) << " " << i;
      ASSERT_EQ(pc[i].y, c.points[i].y());
      ASSERT_EQ(pc[i].intensity, c.intensity[i]);
    }
  }
  fs::remove_all(dir);
}

TEST(IoRoundTrip, WeReadWhatPclWrites) {
  const auto dir = test::scratchDir("io_pclw");
  pcl::PointCloud<pcl::PointXYZI> pc;
  for (int i = 0; i < 300; ++i) {
    pcl::PointXYZI p;
    p.x = 0.5f * i; p.y = -0.25f * i; p.z = std::cos(0.1f * i); p.intensity = static_cast<float>(i);
    pc.push_back(p);
  }
  const std::string path = (dir / "p.pcd").string();
  pcl::PCDWriter wr;
  for (int mode = 0; mode < 3; ++mode) {
    if (mode == 0) { ASSERT_EQ(wr.writeASCII(path, pc, 9), 0); }
    if (mode == 1) { ASSERT_EQ(wr.writeBinary(path, pc), 0); }
    if (mode == 2) { ASSERT_EQ(wr.writeBinaryCompressed(path, pc), 0); }
    const PointCloud c = readPointCloud(path);
    ASSERT_EQ(c.size(), pc.size()) << mode;
    for (std::size_t i = 0; i < c.size(); ++i) {
      ASSERT_EQ(c.points[i].x(), pc[i].x);
      ASSERT_EQ(c.points[i].z(), pc[i].z);
      ASSERT_EQ(c.intensity[i], pc[i].intensity);
    }
  }
  fs::remove_all(dir);
}

TEST(IoRoundTrip, FailedWriteLeavesTargetIntact) {
  const auto dir = test::scratchDir("io_atomic");
  const std::string path = (dir / "c.pcd").string();
  writePointCloud(path, makeCloud(10, false));
  PointCloud bad = makeCloud(10, false);
  bad.points[3].y() = std::numeric_limits<float>::quiet_NaN();
  EXPECT_THROW(writePointCloud(path, bad), InvalidInput);
  EXPECT_EQ(readPointCloud(path).size(), 10u);  // old content intact
  EXPECT_THROW(writePointCloud((dir / "nofolder" / "c.pcd").string(), makeCloud(10, false)), IoError);
  fs::remove_all(dir);
}

// ---- Bad input ------------------------------------------------------------------------------

class IoBadInput : public ::testing::Test {
protected:
  void SetUp() override { dir = test::scratchDir("io_bad"); }
  void TearDown() override { fs::remove_all(dir); }
  std::string write(const std::string& name, const std::string& bytes) {
    const auto p = dir / name;
    spit(p, bytes);
    return p.string();
  }
  std::string writeCloud(const std::string& name, CloudEncoding enc, std::size_t n = 200) {
    const std::string p = (dir / name).string();
    WriteOptions w;
    w.encoding = enc;
    writePointCloud(p, makeCloud(n, false), w);
    return p;
  }
  fs::path dir;
};

TEST_F(IoBadInput, MissingFileAndUnknownExtension) {
  const std::string missing = (dir / "nope.pcd").string();
  expectIoError([&] { readPointCloud(missing); }, missing, "no such file");
  const std::string unk = write("cloud.las", "whatever");
  expectIoError([&] { readPointCloud(unk); }, unk, "unknown point-cloud extension");
  expectIoError([&] { readPointCloud(dir.string() + "/"); }, dir.string(), "");
}

TEST_F(IoBadInput, TruncatedPcdEveryEncoding) {
  for (auto enc : {CloudEncoding::Ascii, CloudEncoding::Binary, CloudEncoding::BinaryCompressed}) {
    const std::string p = writeCloud(std::string("t_") + toString(enc) + ".pcd", enc);
    const std::string full = slurp(p);
    const std::size_t header_end = full.find("DATA");
    // Cut at many places: inside the header, right after it, in the data, one byte short.
    // ASCII: a cut inside the last number is undetectable ("3.25" -> "3.2"), so cut a few
    // characters into the last line, where values are missing.
    const std::size_t last = enc == CloudEncoding::Ascii ? full.rfind('\n', full.size() - 2) + 4 : full.size() - 1;
    for (std::size_t cut : {std::size_t(20), header_end + 3, header_end + 30, full.size() / 2, last}) {
      spit(p, full.substr(0, cut));
      try {
        readPointCloud(p);
        ADD_FAILURE() << toString(enc) << " truncated at " << cut << " of " << full.size() << " was accepted";
      } catch (const IoError& e) {
        EXPECT_NE(std::string(e.what()).find(p), std::string::npos);
      }
    }
  }
}

TEST_F(IoBadInput, PcdWrongHeaderCounts) {
  const std::string p = writeCloud("h.pcd", CloudEncoding::Binary);
  const std::string full = slurp(p);
  auto patched = [&](const std::string& from, const std::string& to) {
    std::string s = full;
    s.replace(s.find(from), from.size(), to);
    return write("h2.pcd", s);
  };
  std::string q = patched("POINTS 200", "POINTS 199");
  expectIoError([&] { readPointCloud(q); }, q, "POINTS 199 != WIDTH * HEIGHT");
  q = patched("WIDTH 200", "WIDTH 201");
  expectIoError([&] { readPointCloud(q); }, q, "POINTS 200 != WIDTH * HEIGHT");
  // Consistent header that claims more points than stored: truncation.
  {
    std::string s = full;
    s.replace(s.find("WIDTH 200"), 9, "WIDTH 300");
    s.replace(s.find("POINTS 200"), 10, "POINTS 300");
    q = write("h3.pcd", s);
    expectIoError([&] { readPointCloud(q); }, q, "truncated");
  }
  // ... or fewer: trailing bytes.
  {
    std::string s = full;
    s.replace(s.find("WIDTH 200"), 9, "WIDTH 100");
    s.replace(s.find("POINTS 200"), 10, "POINTS 100");
    q = write("h4.pcd", s);
    expectIoError([&] { readPointCloud(q); }, q, "bytes after the data");
  }
  q = patched("SIZE 4 4 4", "SIZE 4 4");
  expectIoError([&] { readPointCloud(q); }, q, "SIZE has 2 entries for 3 FIELDS");
  q = patched("TYPE F F F", "TYPE F F Q");
  expectIoError([&] { readPointCloud(q); }, q, "TYPE Q");
  q = patched("SIZE 4 4 4", "SIZE 4 4 3");
  expectIoError([&] { readPointCloud(q); }, q, "SIZE 3");
  q = patched("FIELDS x y z", "FIELDS x y w");
  expectIoError([&] { readPointCloud(q); }, q, "no 'z' field");
  q = patched("DATA binary", "DATA zip");
  expectIoError([&] { readPointCloud(q); }, q, "unknown DATA encoding");
  q = patched("WIDTH 200", "WIDTH -5");
  expectIoError([&] { readPointCloud(q); }, q, "not a non-negative integer");
  // Absurd counts must not allocate terabytes.
  {
    std::string s = full;
    s.replace(s.find("WIDTH 200"), 9, "WIDTH 99999999999999");
    s.replace(s.find("POINTS 200"), 10, "POINTS 99999999999999");
    q = write("h5.pcd", s);
    expectIoError([&] { readPointCloud(q); }, q, "implausibly large");
  }
}

TEST_F(IoBadInput, HugeCountsInSmallFilesDoNotAllocate) {
  // pcl::PCDReader throws std::bad_alloc on WIDTH 4e9 (docs/io.md); we check sizes first.
  const std::string hdr = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 4000000000\n"
                          "HEIGHT 1\nPOINTS 4000000000\nDATA ";
  std::string q = write("h1.pcd", hdr + "ascii\n1 2 3\n");
  expectIoError([&] { readPointCloud(q); }, q, "cannot hold");
  q = write("h2.pcd", hdr + "binary\n123456789012");
  expectIoError([&] { readPointCloud(q); }, q, "truncated");
  // binary_compressed claiming 48e9 bytes does not fit the 32-bit size; 3e9 from 100 bytes is refused.
  std::string z = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 250000000\nHEIGHT 1\n"
                  "POINTS 250000000\nDATA binary_compressed\n";
  const std::uint32_t cs = 100, us = 3000000000u;
  z.append(reinterpret_cast<const char*>(&cs), 4);
  z.append(reinterpret_cast<const char*>(&us), 4);
  z.append(100, '\0');
  q = write("h3.pcd", z);
  expectIoError([&] { readPointCloud(q); }, q, "cannot hold");
  q = write("h4.ply", "ply\nformat ascii 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\n"
                     "property float z\nend_header\n1 2 3\n");
  expectIoError([&] { readPointCloud(q); }, q, "cannot hold");
}

TEST_F(IoBadInput, CorruptLzf) {
  const std::string p = writeCloud("z.pcd", CloudEncoding::BinaryCompressed, 2000);
  std::string full = slurp(p);
  const std::size_t data = full.find("binary_compressed\n") + 18;
  // Uncompressed size that disagrees with the header.
  {
    std::string s = full;
    std::uint32_t u;
    std::memcpy(&u, s.data() + data + 4, 4);
    u += 12;
    std::memcpy(s.data() + data + 4, &u, 4);
    const std::string q = write("z1.pcd", s);
    expectIoError([&] { readPointCloud(q); }, q, "uncompressed size");
  }
  // Compressed size larger than the file.
  {
    std::string s = full;
    const std::uint32_t big = 1u << 30;
    std::memcpy(s.data() + data, &big, 4);
    const std::string q = write("z2.pcd", s);
    expectIoError([&] { readPointCloud(q); }, q, "truncated");
  }
  // Garbage in the compressed stream: an error or (if it happens to decode) a cloud, never a crash.
  std::uint32_t seed = 12345;
  for (int trial = 0; trial < 200; ++trial) {
    std::string s = full;
    for (int k = 0; k < 8; ++k) {
      seed = seed * 1664525u + 1013904223u;
      const std::size_t at = data + 8 + seed % (s.size() - data - 8);
      s[at] = static_cast<char>(seed >> 24);
    }
    const std::string q = write("z3.pcd", s);
    ReadOptions o;
    o.non_finite = NonFinitePolicy::Keep;
    try {
      readPointCloud(q, o);
    } catch (const IoError&) {
    }
  }
}

TEST_F(IoBadInput, NonFinitePoints) {
  PointCloud c = makeCloud(50, true);
  c.points[7].x() = std::numeric_limits<float>::quiet_NaN();
  c.points[20].z() = std::numeric_limits<float>::infinity();
  for (const char* ext : {".pcd", ".ply", ".bin", ".xyz"}) {
    const std::string p = (dir / (std::string("nan") + ext)).string();
    WriteOptions w;
    w.allow_non_finite = true;
    writePointCloud(p, c, w);
    expectIoError([&] { readPointCloud(p); }, p, "point 7 is not finite");
    ReadOptions o;
    o.non_finite = NonFinitePolicy::Drop;
    CloudFileInfo info;
    const PointCloud r = readPointCloud(p, o, &info);
    EXPECT_EQ(r.size(), 48u) << ext;
    EXPECT_EQ(info.dropped_non_finite, 2u);
    EXPECT_EQ(r.points[7], c.points[8]);
    if (r.hasIntensity()) { EXPECT_EQ(r.intensity[7], c.intensity[8]); }
    o.non_finite = NonFinitePolicy::Keep;
    EXPECT_EQ(readPointCloud(p, o).size(), 50u);
  }
  // All NaN + Drop -> "no finite points".
  PointCloud all = makeCloud(3, false);
  for (auto& q : all.points) q.y() = std::numeric_limits<float>::quiet_NaN();
  const std::string p = (dir / "allnan.pcd").string();
  WriteOptions w;
  w.allow_non_finite = true;
  writePointCloud(p, all, w);
  ReadOptions o;
  o.non_finite = NonFinitePolicy::Drop;
  expectIoError([&] { readPointCloud(p, o); }, p, "no finite points");
}

TEST_F(IoBadInput, EmptyClouds) {
  for (const char* ext : {".pcd", ".ply", ".bin", ".csv"}) {
    const std::string p = (dir / (std::string("empty") + ext)).string();
    EXPECT_THROW(writePointCloud(p, PointCloud{}), InvalidInput);
    WriteOptions w;
    w.allow_empty = true;
    writePointCloud(p, PointCloud{}, w);
    expectIoError([&] { readPointCloud(p); }, p, "empty");
    ReadOptions o;
    o.allow_empty = true;
    EXPECT_EQ(readPointCloud(p, o).size(), 0u) << ext;
  }
  const std::string z = write("zero.xyz", "");
  expectIoError([&] { readPointCloud(z); }, z, "empty");
}

TEST_F(IoBadInput, TruncatedPlyAndBin) {
  for (auto enc : {CloudEncoding::Binary, CloudEncoding::BinaryBigEndian, CloudEncoding::Ascii}) {
    const std::string p = writeCloud(std::string("t_") + toString(enc) + ".ply", enc);
    const std::string full = slurp(p);
    const std::size_t last = enc == CloudEncoding::Ascii ? full.rfind('\n', full.size() - 2) + 4 : full.size() - 3;
    for (std::size_t cut : {std::size_t(2), std::size_t(40), full.find("end_header") + 5, full.size() / 2, last}) {
      spit(p, full.substr(0, cut));
      try {
        readPointCloud(p);
        ADD_FAILURE() << toString(enc) << " truncated at " << cut << " accepted";
      } catch (const IoError& e) {
        EXPECT_NE(std::string(e.what()).find(p), std::string::npos);
      }
    }
  }
  const std::string b = writeCloud("k.bin", CloudEncoding::Default);
  const std::string full = slurp(b);
  spit(b, full.substr(0, full.size() - 5));
  expectIoError([&] { readPointCloud(b); }, b, "not a multiple of 16");
}

TEST_F(IoBadInput, MalformedPlyHeader) {
  std::string q = write("a.ply", "plx\nformat ascii 1.0\nend_header\n");
  expectIoError([&] { readPointCloud(q); }, q, "not a PLY file");
  q = write("b.ply", "ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n3 0 1 2\n");
  expectIoError([&] { readPointCloud(q); }, q, "no 'vertex' element");
  q = write("c.ply", "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nend_header\n1 2\n3 4\n");
  expectIoError([&] { readPointCloud(q); }, q, "no 'z' field");
  q = write("d.ply", "ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                     "property float z\nproperty float16 w\nend_header\n");
  expectIoError([&] { readPointCloud(q); }, q, "unknown type 'float16'");
  q = write("e.ply", "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
                     "end_header\n10 20 30\n40 50\n");
  expectIoError([&] { readPointCloud(q); }, q, "too few");
  // Faces after vertices (ascii) and a list-property element before them (binary) are handled.
  q = write("f.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                     "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
  EXPECT_EQ(readPointCloud(q).size(), 3u);
}

TEST_F(IoBadInput, TextClouds) {
  std::string q = write("a.csv", "x,y,z,intensity\n1,2,3,4\n5,6,7,8\n");
  PointCloud c = readPointCloud(q);
  ASSERT_EQ(c.size(), 2u);
  EXPECT_EQ(c.points[1], Eigen::Vector4f(5, 6, 7, 1));
  EXPECT_EQ(c.intensity[1], 8.f);
  q = write("b.xyz", "# comment\n1 2 3\n\n4 5 6\n");
  EXPECT_EQ(readPointCloud(q).size(), 2u);
  q = write("c.txt", "1 2 3\n4 5\n");
  expectIoError([&] { readPointCloud(q); }, q, "line 2: 2 values, expected 3");
  q = write("d.txt", "1 2 3\n4 five 6\n");
  expectIoError([&] { readPointCloud(q); }, q, "'five' is not a number");
  q = write("e.txt", "1 2 3 4 5 6\n");
  expectIoError([&] { readPointCloud(q); }, q, "without a header");
  q = write("f.txt", "nx ny nz x y z\n0 0 1 1 2 3\n");
  c = readPointCloud(q);
  ASSERT_TRUE(c.hasNormals());
  EXPECT_EQ(c.points[0], Eigen::Vector4f(1, 2, 3, 1));
  EXPECT_EQ(c.normals[0], Eigen::Vector4f(0, 0, 1, 0));
}

TEST_F(IoBadInput, FieldMappingVariants) {
  // Organized ascii PCD (3 x 2) with NaN holes, an rgb field, a padding field with COUNT 3, ring as
  // U2 and Ouster-style integer nanosecond "t".
  const std::string q = write("org.pcd",
      "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb _ ring t\nSIZE 4 4 4 4 1 2 4\nTYPE F F F F U U U\n"
      "COUNT 1 1 1 1 3 1 1\nWIDTH 3\nHEIGHT 2\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 6\nDATA ascii\n"
      "1 2 3 0 0 0 0 5 1000\nnan nan nan 0 0 0 0 6 2000\n4 5 6 0 0 0 0 7 3000\n"
      "7 8 9 0 0 0 0 8 4000\n10 11 12 0 0 0 0 9 5000\nnan nan nan 0 0 0 0 10 6000\n");
  expectIoError([&] { readPointCloud(q); }, q, "point 1 is not finite");
  ReadOptions o;
  o.non_finite = NonFinitePolicy::Drop;
  CloudFileInfo info;
  const PointCloud c = readPointCloud(q, o, &info);
  ASSERT_EQ(c.size(), 4u);
  EXPECT_EQ(info.width, 3u);
  EXPECT_EQ(info.height, 2u);
  EXPECT_EQ(info.fields.size(), 7u);
  EXPECT_EQ(c.points[1], Eigen::Vector4f(4, 5, 6, 1));
  ASSERT_TRUE(c.hasRing());
  EXPECT_EQ(c.ring[1], 7);
  ASSERT_TRUE(c.hasTimeOffset());
  EXPECT_FLOAT_EQ(c.time_offset[3], 5e-6f);  // 5000 ns
  EXPECT_FALSE(c.hasIntensity());
  // The same layout in binary: write the records by hand.
  std::string b = "VERSION 0.7\nFIELDS x y z _ ring t\nSIZE 8 8 8 1 2 4\nTYPE F F F U U U\nCOUNT 1 1 1 3 1 1\n"
                  "WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary\n";
  for (int i = 0; i < 2; ++i) {
    const double xyz[3] = {1.5 + i, -2.25, 1e-3};
    b.append(reinterpret_cast<const char*>(xyz), 24);
    b.append(3, '\0');
    const std::uint16_t ring = static_cast<std::uint16_t>(40 + i);
    b.append(reinterpret_cast<const char*>(&ring), 2);
    const std::uint32_t t = 123456u;
    b.append(reinterpret_cast<const char*>(&t), 4);
  }
  const std::string qb = write("f8.pcd", b);
  const PointCloud cb = readPointCloud(qb);
  ASSERT_EQ(cb.size(), 2u);
  EXPECT_EQ(cb.points[1], Eigen::Vector4f(2.5f, -2.25f, 1e-3f, 1.f));
  EXPECT_EQ(cb.ring[1], 41);
  EXPECT_FLOAT_EQ(cb.time_offset[0], 123456e-9f);
  // A double beyond the float range becomes inf and is reported as non-finite (no UB cast).
  std::string big = b;
  const double huge = 1e300;
  std::memcpy(big.data() + big.find("DATA binary\n") + 12 + 8, &huge, 8);
  const std::string qh = write("f8big.pcd", big);
  expectIoError([&] { readPointCloud(qh); }, qh, "point 0 is not finite");
}

TEST_F(IoBadInput, PlyVariants) {
  // Binary big-endian PLY with double coordinates, a uchar property, and a face element with a list
  // *before* the vertices, which must be walked to find them.
  std::string h = "ply\nformat binary_big_endian 1.0\nelement face 1\nproperty list uchar int vertex_indices\n"
                  "element vertex 2\nproperty double x\nproperty double y\nproperty double z\n"
                  "property uchar intensity\nend_header\n";
  auto be = [&](const void* p, std::size_t n) {
    std::string s(static_cast<const char*>(p), n);
    std::reverse(s.begin(), s.end());
    h += s;
  };
  h += static_cast<char>(3);
  for (std::int32_t k : {0, 1, 1}) be(&k, 4);
  for (int i = 0; i < 2; ++i) {
    for (double v : {0.5 * i, -1.0, 2.0 + i}) be(&v, 8);
    h += static_cast<char>(200 + i);
  }
  const std::string q = write("be.ply", h);
  const PointCloud c = readPointCloud(q);
  ASSERT_EQ(c.size(), 2u);
  EXPECT_EQ(c.points[1], Eigen::Vector4f(0.5f, -1.f, 3.f, 1.f));
  EXPECT_EQ(c.intensity[1], 201.f);
  // A list count that runs past the end is "truncated", not a read past the buffer.
  std::string bad = h.substr(0, h.find("end_header\n") + 11);
  bad += static_cast<char>(250);
  const std::string qb = write("be2.ply", bad + std::string(8, '\0'));
  expectIoError([&] { readPointCloud(qb); }, qb, "truncated");
}
