// Scan preprocessing: the shared per-point math (vdbloc/core/kernels/voxel_math.hpp) against the
// CPU reference rangeFilter + voxelDownsample, the device algorithm emulated on the CPU (same keys,
// stable sort, run reduction as kernels/preprocess.cu), and the ScanPreprocessor dispatch.
#include <gtest/gtest.h>

#include <algorithm>
#include <limits>
#include <numeric>
#include <random>
#include <tuple>
#include <vector>

#include "localization_scene.hpp"
#include "preprocess_clouds.hpp"
#include "preprocess_localizer_check.hpp"
#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/filters.hpp"
#include "vdbloc/core/kernels/voxel_math.hpp"
#include "vdbloc/core/preprocess.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/localization/localizer.hpp"

using namespace vdbloc;

namespace {

/// kernels/preprocess.cu step by step on the CPU: keys (sentinel for dropped points), a stable
/// sort of (key, index), run heads, kern::reduceVoxelRun per run.
PointCloud emulateDevice(const PointCloud& scan, double lo, double hi, double leaf) {
  kern::VoxelKeyLayout L;
  if (!kern::voxelKeyLayoutFor(hi, leaf, &L)) throw std::runtime_error("layout");
  const std::size_t n = scan.size();
  const double inv = 1.0 / leaf;
  std::vector<std::uint64_t> key(n);
  for (std::size_t i = 0; i < n; ++i) {
    const auto& p = scan.points[i];
    key[i] = L.sentinel();
    if (!kern::keepInRange(p.x(), p.y(), p.z(), lo * lo, hi * hi)) continue;
    std::uint64_t k = 0;
    if (!kern::packVoxelKey(kern::voxelIndex(p.x(), inv), kern::voxelIndex(p.y(), inv), kern::voxelIndex(p.z(), inv), L, &k))
      throw std::runtime_error("outside the layout");
    key[i] = k;
  }
  std::vector<std::uint32_t> order(n);
  std::iota(order.begin(), order.end(), 0u);
  std::stable_sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) { return key[a] < key[b]; });
  std::vector<std::uint32_t> starts;
  std::uint32_t valid = 0;
  for (std::uint32_t k = 0; k < n; ++k) {
    const std::uint64_t kk = key[order[k]];
    if (kk == L.sentinel()) break;
    if (k == 0 || key[order[k - 1]] != kk) starts.push_back(k);
    valid = k + 1;
  }
  PointCloud out;
  out.stamp = scan.stamp;
  out.frame_id = scan.frame_id;
  const std::size_t m = starts.size();
  out.points.resize(m);
  kern::VoxelRunSource src;
  kern::VoxelRunSink sink;
  src.xyzw = scan.points.empty() ? nullptr : scan.points[0].data();
  sink.xyzw = m ? out.points[0].data() : nullptr;
  if (scan.hasIntensity()) out.intensity.resize(m), src.intensity = scan.intensity.data(), sink.intensity = out.intensity.data();
  if (scan.hasTimeOffset()) out.time_offset.resize(m), src.time_offset = scan.time_offset.data(), sink.time_offset = out.time_offset.data();
  if (scan.hasNormals()) out.normals.resize(m), src.normals = scan.normals[0].data(), sink.normals = m ? out.normals[0].data() : nullptr;
  if (scan.hasRing()) out.ring.resize(m), src.ring = scan.ring.data(), sink.ring = out.ring.data();
  for (std::size_t j = 0; j < m; ++j)
    kern::reduceVoxelRun(src, order.data(), starts[j], j + 1 < m ? starts[j + 1] : valid, sink, std::uint32_t(j));
  return out;
}

}  // namespace

TEST(PreprocessMath, RangeTestMatchesRangeFilter) {
  PointCloud c = test::os0LikeScan(3, false);
  // Points a rounding away from the bounds on both sides.
  for (float r : {0.5f, 80.f}) {
    for (int s = -3; s <= 3; ++s) {
      const float v = s < 0 ? std::nextafter(r, 0.f) : s > 0 ? std::nextafter(r, 1e9f) : r;
      c.push_back({v / std::sqrt(3.f), v / std::sqrt(3.f), v / std::sqrt(3.f)});
      c.push_back({0.f, 0.f, -v});
    }
  }
  const PointCloud ref = rangeFilter(c, 0.5, 80.0);
  std::vector<std::size_t> kept;
  for (std::size_t i = 0; i < c.size(); ++i)
    if (kern::keepInRange(c.points[i].x(), c.points[i].y(), c.points[i].z(), 0.25, 6400.0)) kept.push_back(i);
  EXPECT_EQ(test::bitwiseDifference(c.select(kept), ref), "");
  EXPECT_LT(ref.size(), c.size() - 2000);  // NaN, Inf, near and far points were dropped
}

TEST(PreprocessMath, VoxelIndexIsFloor) {
  const double inv = 1.0 / 0.25;
  EXPECT_EQ(kern::voxelIndex(0.f, inv), 0);
  EXPECT_EQ(kern::voxelIndex(-0.f, inv), 0);
  EXPECT_EQ(kern::voxelIndex(0.25f, inv), 1);
  EXPECT_EQ(kern::voxelIndex(std::nextafter(0.25f, 0.f), inv), 0);
  EXPECT_EQ(kern::voxelIndex(-0.25f, inv), -1);
  EXPECT_EQ(kern::voxelIndex(std::nextafter(-0.25f, 0.f), inv), -1);
  EXPECT_EQ(kern::voxelIndex(std::nextafter(-0.25f, -1.f), inv), -2);
  EXPECT_EQ(kern::voxelIndex(-80.f, inv), -320);
  EXPECT_EQ(kern::voxelIndex(1e-30f, inv), 0);
  EXPECT_EQ(kern::voxelIndex(-1e-30f, inv), -1);
}

TEST(PreprocessMath, KeyLayoutAndOrder) {
  kern::VoxelKeyLayout L;
  ASSERT_TRUE(kern::voxelKeyLayoutFor(80.0, 0.25, &L));
  EXPECT_EQ(L.bits, 10);  // indices -322..322 + offset 322 < 1024
  EXPECT_EQ(L.sortBits(), 31);
  EXPECT_FALSE(kern::voxelKeyLayoutFor(std::numeric_limits<double>::infinity(), 0.25, &L));
  EXPECT_FALSE(kern::voxelKeyLayoutFor(80.0, std::numeric_limits<double>::quiet_NaN(), &L));
  EXPECT_FALSE(kern::voxelKeyLayoutFor(1e6, 0.25, &L));  // 4e6 voxels per axis: 3 x 23 bits do not fit
  ASSERT_TRUE(kern::voxelKeyLayoutFor(2.0e5, 0.25, &L));  // the largest kind that fits: 3 x 21 + 1 bits
  EXPECT_EQ(L.sortBits(), 64);

  ASSERT_TRUE(kern::voxelKeyLayoutFor(80.0, 0.25, &L));
  std::mt19937 rng(1);
  std::uniform_int_distribution<int> u(-322, 322);
  std::vector<std::tuple<std::int64_t, std::int64_t, std::int64_t>> t(5000);
  for (auto& [x, y, z] : t) x = u(rng), y = u(rng) / 50, z = u(rng);  // y clustered: many equal y
  for (std::size_t a = 0; a + 1 < t.size(); ++a) {
    std::uint64_t ka = 0, kb = 0;
    const auto& [ax, ay, az] = t[a];
    const auto& [bx, by, bz] = t[a + 1];
    ASSERT_TRUE(kern::packVoxelKey(ax, ay, az, L, &ka));
    ASSERT_TRUE(kern::packVoxelKey(bx, by, bz, L, &kb));
    EXPECT_EQ(ka < kb, t[a] < t[a + 1]);
    EXPECT_EQ(ka == kb, t[a] == t[a + 1]);
    EXPECT_LT(ka, L.sentinel());
  }
  std::uint64_t k = 0;
  EXPECT_FALSE(kern::packVoxelKey(-323, 0, 0, L, &k));
  EXPECT_FALSE(kern::packVoxelKey(0, 1024 - 322, 0, L, &k));
  EXPECT_TRUE(kern::packVoxelKey(0, 1023 - 322, 0, L, &k));
}

// The device algorithm, run on the CPU with the shared math, gives voxelDownsample's output bit for
// bit (positions, order, every attribute): what the CUDA parity test expects of the device.
TEST(PreprocessMath, DeviceAlgorithmMatchesReferenceBitwise) {
  for (bool attrs : {false, true}) {
    const PointCloud c = test::os0LikeScan(7, attrs);
    const PointCloud ref = test::referencePreprocess(c, 0.5, 80.0, 0.25);
    ASSERT_GT(ref.size(), 10000u);
    EXPECT_EQ(test::bitwiseDifference(emulateDevice(c, 0.5, 80.0, 0.25), ref), "") << "attributes " << attrs;
    const PointCloud ref2 = test::referencePreprocess(c, 1.0, 15.0, 0.1);
    EXPECT_EQ(test::bitwiseDifference(emulateDevice(c, 1.0, 15.0, 0.1), ref2), "") << "attributes " << attrs;
  }
}

TEST(PreprocessMath, DeviceAlgorithmMatchesReferenceOnRealScans) {
  VDBLOC_REQUIRE_DATA("kitti_pair");
  VDBLOC_REQUIRE_DATA("balm_seq");
  VDBLOC_REQUIRE_DATA("room_scans");
  for (const char* f : {"kitti_pair/source.ply", "balm_seq/scan_000.pcd", "room_scans/room_scan1.pcd"}) {
    const PointCloud c = readPointCloud((test::dataDir() / f).string());
    const PointCloud ref = test::referencePreprocess(c, 0.5, 80.0, 0.25);
    ASSERT_GT(ref.size(), 1000u) << f;
    EXPECT_EQ(test::bitwiseDifference(emulateDevice(c, 0.5, 80.0, 0.25), ref), "") << f;
  }
}

TEST(ScanPreprocessor, CpuAndVulkanRunTheReference) {
  const PointCloud c = test::os0LikeScan(11, true);
  for (Backend b : {Backend::Cpu, Backend::Vulkan}) {
    ScanPreprocessor pre(b);
    EXPECT_EQ(pre.backend(), Backend::Cpu);
    ScanPreprocessSettings s;  // 0.5 .. 80 m, 0.25 m
    EXPECT_EQ(test::bitwiseDifference(pre.process(c, s), test::referencePreprocess(c, 0.5, 80.0, 0.25)), "");
    EXPECT_EQ(pre.lastBackend(), Backend::Cpu);
    s.voxel_m = 0;  // range filter only
    EXPECT_EQ(test::bitwiseDifference(pre.process(c, s), rangeFilter(c, 0.5, 80.0)), "");
  }
  Backend ran = Backend::Auto;
  const PointCloud one = preprocessScan(c, 2.0, 30.0, 0.5, Backend::Cpu, &ran);
  EXPECT_EQ(ran, Backend::Cpu);
  EXPECT_EQ(test::bitwiseDifference(one, test::referencePreprocess(c, 2.0, 30.0, 0.5)), "");
  EXPECT_TRUE(preprocessScan(PointCloud{}, 0.5, 80.0, 0.25).empty());
}

TEST(ScanPreprocessor, BadInput) {
  const PointCloud c = test::os0LikeScan(2, false);
  EXPECT_THROW(preprocessScan(c, -1.0, 80.0, 0.25), InvalidInput);
  EXPECT_THROW(preprocessScan(c, 5.0, 1.0, 0.25), InvalidInput);
  EXPECT_THROW(preprocessScan(c, 0.5, 80.0, std::numeric_limits<double>::infinity()), InvalidInput);
  PointCloud w = c;
  w.points[100].w() = 0.f;
  EXPECT_THROW(preprocessScan(w, 0.5, 80.0, 0.25), InvalidInput);  // a kept point with w != 1
}

TEST(ScanPreprocessor, CudaWithoutDeviceIsUnavailable) {
  if (cudaStatus().available) GTEST_SKIP() << "a CUDA device answers (tests/gpu/test_preprocess_cuda.cpp covers it)";
  EXPECT_THROW(ScanPreprocessor{Backend::Cuda}, BackendUnavailable);
  EXPECT_THROW(preprocessScan(PointCloud{}, 0.5, 80.0, 0.25, Backend::Cuda), BackendUnavailable);
  EXPECT_EQ(ScanPreprocessor(Backend::Auto).backend(), Backend::Cpu);
}

// The localizer's step 2 on the CPU is the reference (tests/gpu/test_preprocess_cuda.cpp checks
// the same with backend cuda on an OS0-128).
TEST(ScanPreprocessor, LocalizerStepMatchesTheReference) {
  test::expectLocalizerStepMatchesReference("vlp16", Backend::Cpu, 4);
}

TEST(ScanPreprocessor, LocalizerWithCudaWithoutDeviceIsUnavailable) {
  if (cudaStatus().available) GTEST_SKIP() << "a CUDA device answers";
  test::RoomScene scene;
  auto map = std::make_shared<LocalizationMap>(LocalizationMap::fromPoints(scene.mapCloud(0.2), false, 0.2));
  LocalizerConfig cfg;
  cfg.submap = SubmapMode::Radius;  // no level set: the scan preprocessing is what asks for the device
  cfg.backend = Backend::Cuda;
  EXPECT_THROW(Localizer(map, SensorModel::preset("vlp16"), cfg), BackendUnavailable);
  cfg.backend = Backend::Auto;  // no CUDA device: the CPU path
  EXPECT_NO_THROW(Localizer(map, SensorModel::preset("vlp16"), cfg));
}
