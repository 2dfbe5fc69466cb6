// CUDA parity of the scan preprocessing (range filter + voxel downsampling, kernels/preprocess.cu)
// with the CPU reference voxelDownsample(rangeFilter(...)) (label cuda; runs on the GPU machine).
//
// Expected: identical bit for bit. The device computes the same double sums in the same order
// (stable sort by the same voxel keys, input order inside a voxel, no FMA contraction: see
// vdbloc/core/kernels/voxel_math.hpp; tests/test_preprocess.cpp runs that algorithm on the CPU
// and gets the reference bitwise). The tolerances below only allow a last-bit difference should a
// compiler round one step differently; the count and order of the voxels must match exactly.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <limits>

#include "localization_scene.hpp"
#include "preprocess_clouds.hpp"
#include "preprocess_localizer_check.hpp"
#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/filters.hpp"
#include "vdbloc/core/preprocess.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/localization/localizer.hpp"

using namespace vdbloc;

#define VDBLOC_REQUIRE_CUDA() \
  if (!cudaStatus().available) GTEST_SKIP() << "CUDA unavailable: " << cudaStatus().reason

namespace {

// Centroids: one float ulp at the 80 m range bound is 7.6e-6 m; 1e-5 m allows one last-bit
// difference anywhere inside the range (a wrong voxel assignment moves a centroid by centimetres).
constexpr float kCentroidTolM = 1e-5f;
// Intensity (0..100 units in the synthetic scan, up to ~1 in the real one): one float ulp at 100 is 7.6e-6.
constexpr float kIntensityTol = 1e-5f;
// Time offsets up to 0.1 s: one ulp is 7.5e-9 s.
constexpr float kTimeTolS = 1e-8f;
// Unit normals: one float ulp at 1 is 1.2e-7.
constexpr float kNormalTol = 3e-7f;

/// Same size, order and attributes within the tolerances; reports how many points are bitwise equal.
void expectParity(const PointCloud& gpu, const PointCloud& cpu, const char* what) {
  ASSERT_EQ(gpu.size(), cpu.size()) << what;
  ASSERT_EQ(gpu.hasIntensity(), cpu.hasIntensity()) << what;
  ASSERT_EQ(gpu.hasTimeOffset(), cpu.hasTimeOffset()) << what;
  ASSERT_EQ(gpu.hasNormals(), cpu.hasNormals()) << what;
  ASSERT_EQ(gpu.hasRing(), cpu.hasRing()) << what;
  EXPECT_EQ(gpu.stamp, cpu.stamp) << what;
  EXPECT_EQ(gpu.frame_id, cpu.frame_id) << what;
  float dp = 0, di = 0, dt = 0, dn = 0;
  std::size_t ring_diff = 0, w_diff = 0;
  for (std::size_t i = 0; i < cpu.size(); ++i) {
    dp = std::max(dp, (gpu.points[i].head<3>() - cpu.points[i].head<3>()).cwiseAbs().maxCoeff());
    w_diff += gpu.points[i].w() != 1.f;
    if (cpu.hasIntensity()) di = std::max(di, std::abs(gpu.intensity[i] - cpu.intensity[i]));
    if (cpu.hasTimeOffset()) dt = std::max(dt, std::abs(gpu.time_offset[i] - cpu.time_offset[i]));
    if (cpu.hasNormals()) dn = std::max(dn, (gpu.normals[i] - cpu.normals[i]).cwiseAbs().maxCoeff());
    if (cpu.hasRing()) ring_diff += gpu.ring[i] != cpu.ring[i];
  }
  EXPECT_LE(dp, kCentroidTolM) << what;
  EXPECT_LE(di, kIntensityTol) << what;
  EXPECT_LE(dt, kTimeTolS) << what;
  EXPECT_LE(dn, kNormalTol) << what;
  EXPECT_EQ(ring_diff, 0u) << what;
  EXPECT_EQ(w_diff, 0u) << what;
  const std::string bitwise = test::bitwiseDifference(gpu, cpu);
  std::cout << "[ parity   ] " << what << ": " << cpu.size() << " points, max |d| " << dp << " m, "
            << (bitwise.empty() ? "bitwise identical" : "first bitwise difference: " + bitwise) << "\n";
}

}  // namespace

TEST(PreprocessCuda, SyntheticOs0ScanMatchesCpu) {
  VDBLOC_REQUIRE_CUDA();
  ScanPreprocessor pre(Backend::Cuda);
  EXPECT_EQ(pre.backend(), Backend::Cuda);
  ScanPreprocessSettings s;  // the localizer's defaults: 0.5 .. 80 m, 0.25 m voxels
  for (bool attrs : {false, true}) {
    const PointCloud c = test::os0LikeScan(attrs ? 21 : 20, attrs);
    ASSERT_EQ(c.size(), 131072u);
    const PointCloud gpu = pre.process(c, s);
    EXPECT_EQ(pre.lastBackend(), Backend::Cuda);
    expectParity(gpu, test::referencePreprocess(c, s), attrs ? "os0 synthetic, all attributes" : "os0 synthetic, xyz");
  }
  // Other settings on the same object (buffers reused).
  ScanPreprocessSettings t;
  t.min_range_m = 1.0;
  t.max_range_m = 12.0;
  t.voxel_m = 0.1;
  const PointCloud c = test::os0LikeScan(22, true);
  expectParity(pre.process(c, t), test::referencePreprocess(c, t), "os0 synthetic, 1..12 m, 0.1 m");
}

TEST(PreprocessCuda, RangeFilterOnlyIsExact) {
  VDBLOC_REQUIRE_CUDA();
  ScanPreprocessor pre(Backend::Cuda);
  ScanPreprocessSettings s;
  s.voxel_m = 0;
  const PointCloud c = test::os0LikeScan(23, true);
  const PointCloud gpu = pre.process(c, s);
  EXPECT_EQ(pre.lastBackend(), Backend::Cuda);
  EXPECT_EQ(test::bitwiseDifference(gpu, rangeFilter(c, s.min_range_m, s.max_range_m)), "");
}

TEST(PreprocessCuda, RealScansMatchCpu) {
  VDBLOC_REQUIRE_CUDA();
  VDBLOC_REQUIRE_DATA("kitti_pair");
  VDBLOC_REQUIRE_DATA("balm_seq");
  VDBLOC_REQUIRE_DATA("room_scans");
  ScanPreprocessor pre(Backend::Cuda);
  ScanPreprocessSettings s;
  // Sizes change from scan to scan: small, large, small again (grow-only buffers).
  const PointCloud kitti = readPointCloud((test::dataDir() / "kitti_pair/source.ply").string());
  const PointCloud balm = readPointCloud((test::dataDir() / "balm_seq/scan_000.pcd").string());
  const PointCloud room = readPointCloud((test::dataDir() / "room_scans/room_scan1.pcd").string());
  for (const auto* c : {&kitti, &balm, &room, &kitti}) {
    const PointCloud gpu = pre.process(*c, s);
    EXPECT_EQ(pre.lastBackend(), Backend::Cuda);
    expectParity(gpu, test::referencePreprocess(*c, s), c == &kitti ? "kitti_pair/source.ply" : c == &balm ? "balm_seq/scan_000.pcd" : "room_scans/room_scan1.pcd");
  }
}

TEST(PreprocessCuda, EdgeCases) {
  VDBLOC_REQUIRE_CUDA();
  ScanPreprocessor pre(Backend::Cuda);
  ScanPreprocessSettings s;
  // Empty scan, and a scan whose points are all dropped.
  EXPECT_TRUE(pre.process(PointCloud{}, s).empty());
  PointCloud dropped;
  dropped.stamp = 3.0;
  dropped.push_back({0.1f, 0.f, 0.f});
  dropped.push_back({std::numeric_limits<float>::quiet_NaN(), 1.f, 1.f});
  dropped.push_back({100.f, 0.f, 0.f});
  const PointCloud none = pre.process(dropped, s);
  EXPECT_TRUE(none.empty());
  EXPECT_EQ(none.stamp, 3.0);
  // One point, one voxel with many points.
  PointCloud few;
  for (int i = 0; i < 1000; ++i) few.push_back({1.01f + 1e-4f * float(i % 7), -2.2f, 0.3f});
  few.push_back({-3.f, 4.f, 5.f});
  expectParity(pre.process(few, s), test::referencePreprocess(few, s), "two voxels");
  // A kept point with w != 1 is an error (as voxelDownsample's validate); a dropped one is not.
  PointCloud w = few;
  w.points[5].w() = 0.f;
  EXPECT_THROW(pre.process(w, s), InvalidInput);
  PointCloud w2 = dropped;
  w2.points[0].w() = 0.f;
  EXPECT_NO_THROW(pre.process(w2, s));
  // Settings the device keys cannot hold: the CPU reference runs (same result), reported as Cpu.
  ScanPreprocessSettings far = s;
  far.max_range_m = std::numeric_limits<double>::infinity();
  const PointCloud c = test::os0LikeScan(24, false);
  EXPECT_EQ(test::bitwiseDifference(pre.process(c, far), test::referencePreprocess(c, far)), "");
  EXPECT_EQ(pre.lastBackend(), Backend::Cpu);
  // Bad settings: the reference's errors.
  ScanPreprocessSettings bad = s;
  bad.min_range_m = -1;
  EXPECT_THROW(pre.process(c, bad), InvalidInput);
  // The object still works after the errors.
  expectParity(pre.process(c, s), test::referencePreprocess(c, s), "after errors");
  EXPECT_EQ(pre.lastBackend(), Backend::Cuda);
}

TEST(PreprocessCuda, OneShotFunctionReportsCuda) {
  VDBLOC_REQUIRE_CUDA();
  const PointCloud c = test::os0LikeScan(25, false);
  Backend ran = Backend::Cpu;
  const PointCloud gpu = preprocessScan(c, 0.5, 80.0, 0.25, Backend::Cuda, &ran);
  EXPECT_EQ(ran, Backend::Cuda);
  expectParity(gpu, test::referencePreprocess(c, ScanPreprocessSettings{}), "preprocessScan");
  Backend ran_auto = Backend::Cpu;
  preprocessScan(c, 0.5, 80.0, 0.25, Backend::Auto, &ran_auto);
  EXPECT_EQ(ran_auto, Backend::Cuda);
}

// The localizer's step 2 runs on the device with backend cuda and gives it the same scan: the
// per-scan point count after preprocessing equals the CPU reference's, and tracking holds.
TEST(PreprocessCuda, LocalizerStepUsesTheDevicePath) {
  VDBLOC_REQUIRE_CUDA();
  test::expectLocalizerStepMatchesReference("os0-128", Backend::Cuda, 6);
}
