// CUDA virtual scanner against the CPU reference (label cuda; runs where a CUDA device answers).
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdlib>
#include <memory>
#include <string>

#ifndef VDBLOC_BINARY_DIR
#define VDBLOC_BINARY_DIR ""  // test_support.hpp's cliPath() is not used by the GPU tests
#endif
#include "../raycast_maps.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/raycast/virtual_scanner.hpp"

using namespace vdbloc;

namespace {
// CPU and CUDA compile the same raycast_math.hpp; nvcc contracts a*b+c into FMAs (g++ on x86-64
// without -mfma does not), so crossings within float rounding of a threshold may flip and ranges
// differ in the last bits.
constexpr double kMaxFlagMismatchFraction = 0.002;
constexpr float kRangeTolM = 1e-3f;
constexpr double kMaxRangeOutlierFraction = 0.002;

bool haveCuda() { return cudaStatus().available; }

/// Where a CPU cast a and a CUDA cast b of the same rays disagree: hit flags, and common hits whose
/// ranges differ by more than kRangeTolM.
struct Agreement {
  std::size_t flag = 0, both = 0, out = 0;
};
Agreement agreement(const ScanResult& a, const ScanResult& b) {
  Agreement g;
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (a.hit[i] != b.hit[i]) {
      ++g.flag;
    } else if (a.hit[i]) {
      ++g.both;
      g.out += std::abs(a.range_m[i] - b.range_m[i]) > kRangeTolM;
    }
  }
  return g;
}
}  // namespace

TEST(RaycastCuda, ParityWithCpuOnSphereAndRealMap) {
  if (!haveCuda()) GTEST_SKIP() << "no CUDA device: " << cudaStatus().reason;
  std::vector<const LevelSetMap*> maps = {&test::sphereTestMap()};
  if (std::filesystem::exists(test::dataDir() / "hdl_map/map2.pcd")) maps.push_back(&test::hdlTestMap());
  for (const LevelSetMap* m : maps) {
    for (const char* sensor : {"vlp16", "os0-128"}) {
      VirtualScanner cpu(*m, SensorModel::preset(sensor), Backend::Cpu), gpu(*m, SensorModel::preset(sensor), Backend::Cuda);
      ASSERT_EQ(gpu.backend(), Backend::Cuda);
      const std::vector<Pose3> poses = {poseFromXYZRPY(-3.5, 0.2, 0.3, 0, 0.05, 0.1), poseFromXYZRPY(0.5, 1.0, 0.0, 0, 0, 0.4)};
      const ScanResult a = cpu.castBatch(poses), b = gpu.castBatch(poses);
      ASSERT_EQ(a.size(), b.size());
      const auto [flag, both, out] = agreement(a, b);
      std::printf("%s/%s: %zu rays, %zu flag diffs, %zu common hits, %zu range outliers\n", m->info().source.c_str(), sensor,
                  a.size(), flag, both, out);
      EXPECT_LE(double(flag), kMaxFlagMismatchFraction * double(a.size()));
      EXPECT_LE(double(out), kMaxRangeOutlierFraction * double(both));
      // device submap: unique ascending indices, agreeing with the CPU submap
      const Submap sa = cpu.extractSubmap(poses[1]), sb = gpu.extractSubmap(poses[1]);
      EXPECT_TRUE(std::is_sorted(sb.indices.begin(), sb.indices.end()));
      EXPECT_EQ(std::adjacent_find(sb.indices.begin(), sb.indices.end()), sb.indices.end());
      std::vector<std::uint32_t> common;
      std::set_intersection(sa.indices.begin(), sa.indices.end(), sb.indices.begin(), sb.indices.end(),
                            std::back_inserter(common));
      EXPECT_GE(double(common.size()), 0.995 * double(sa.indices.size()));
      EXPECT_NEAR(double(sa.hits), double(sb.hits), kMaxFlagMismatchFraction * double(sa.rays));
      // the voxel-level submap (RaycastSettings::refine = false): the same on both, not the refined one
      RaycastSettings voxel;
      voxel.refine = false;
      VirtualScanner cpu_v(*m, SensorModel::preset(sensor), Backend::Cpu, voxel),
          gpu_v(*m, SensorModel::preset(sensor), Backend::Cuda, voxel);
      const Submap va = cpu_v.extractSubmap(poses[1]), vb = gpu_v.extractSubmap(poses[1]);
      EXPECT_NE(va.indices, sa.indices);
      common.clear();
      std::set_intersection(va.indices.begin(), va.indices.end(), vb.indices.begin(), vb.indices.end(),
                            std::back_inserter(common));
      EXPECT_GE(double(common.size()), 0.995 * double(va.indices.size()));
      EXPECT_NEAR(double(va.hits), double(vb.hits), kMaxFlagMismatchFraction * double(va.rays));
    }
  }
}

TEST(RaycastCuda, ResidentGridAcrossCallsAndBigBatch) {
  if (!haveCuda()) GTEST_SKIP() << "no CUDA device: " << cudaStatus().reason;
  RaycastSettings rs;
  rs.want_points = false;
  rs.want_map_points = false;
  VirtualScanner gpu(test::sphereTestMap(), SensorModel::preset("os0-128"), Backend::Cuda, rs);
  std::vector<Pose3> poses;
  for (int k = 0; k < 64; ++k) poses.push_back(poseFromXYZRPY(-3.0 - 0.01 * k, 0.2, 0.3, 0, 0, 0.01 * k));
  const ScanResult a = gpu.castBatch(poses), b = gpu.castBatch(poses);
  EXPECT_EQ(a.range_m, b.range_m);
  EXPECT_GT(a.hitCount(), 64u * 1000u);
  EXPECT_GT(a.kernel_ms, 0.0);
}

TEST(RaycastCuda, ResidentDirectionTableFollowsTheCalls) {
  if (!haveCuda()) GTEST_SKIP() << "no CUDA device: " << cudaStatus().reason;
  test::expectResidentDirectionTableFollowsTheCalls(Backend::Cuda);
}

// The wavefront cast (march and refinement as separate passes; the default from 2^19 rays up,
// VDBLOC_CUDA_RAYCAST=wave=1 forces it) and the fused kernel (wave=0) run the same per-ray
// functions in the same order: the same hits (also with the persistent march passes, wfetch=1).
// Both are compiled by nvcc, but inlined into different kernels, so a contraction into FMAs may
// differ between them; the tolerance is for that and far below the CPU parity's.
TEST(RaycastCuda, WavefrontMatchesFusedKernel) {
  if (!haveCuda()) GTEST_SKIP() << "no CUDA device: " << cudaStatus().reason;
  std::vector<const LevelSetMap*> maps = {&test::sphereTestMap()};
  if (std::filesystem::exists(test::dataDir() / "hdl_map/map2.pcd")) maps.push_back(&test::hdlTestMap());
  const char* old = std::getenv("VDBLOC_CUDA_RAYCAST");
  const std::string saved = old ? old : "";
  for (const LevelSetMap* m : maps) {
    for (int variant = 0; variant < 3; ++variant) {
      const bool refine = variant != 1;
      RaycastSettings rs;
      rs.refine = refine;
      // tail=0: every round as passes; wfetch=1: march passes with persistent threads
      ::setenv("VDBLOC_CUDA_RAYCAST", variant == 2 ? "wave=1,tail=0,wfetch=1" : "wave=1,tail=0", 1);
      VirtualScanner wave(*m, SensorModel::preset("os0-128"), Backend::Cuda, rs);
      ::setenv("VDBLOC_CUDA_RAYCAST", "wave=0", 1);
      VirtualScanner fused(*m, SensorModel::preset("os0-128"), Backend::Cuda, rs);
      if (old) ::setenv("VDBLOC_CUDA_RAYCAST", saved.c_str(), 1);
      else ::unsetenv("VDBLOC_CUDA_RAYCAST");
      const std::vector<Pose3> poses = {poseFromXYZRPY(-3.5, 0.2, 0.3, 0, 0.05, 0.1), poseFromXYZRPY(0.5, 1.0, 0.0, 0, 0, 0.4)};
      const ScanResult a = wave.castBatch(poses), b = fused.castBatch(poses);
      ASSERT_EQ(a.size(), b.size());
      std::size_t flag = 0, out = 0, mp = 0, hits = 0;
      for (std::size_t i = 0; i < a.size(); ++i) {
        if (a.hit[i] != b.hit[i]) {
          ++flag;
          continue;
        }
        if (!a.hit[i]) continue;
        ++hits;
        out += std::abs(a.range_m[i] - b.range_m[i]) > 1e-5f || (a.normal_map[i] - b.normal_map[i]).norm() > 1e-4f;
        mp += a.map_point[i] != b.map_point[i];
      }
      std::printf("%s refine=%d%s: %zu rays, %zu hits, %zu flag diffs, %zu range/normal diffs, %zu map-point diffs\n",
                  m->info().source.c_str(), int(refine), variant == 2 ? " wfetch=1" : "", a.size(), hits, flag, out, mp);
      EXPECT_GT(hits, a.size() / 10);
      EXPECT_LE(double(flag), 1e-4 * double(a.size()));
      EXPECT_LE(double(out + mp), 1e-4 * double(hits));
      const Submap sa = wave.extractSubmap(poses[1]), sb = fused.extractSubmap(poses[1]);
      EXPECT_NEAR(double(sa.hits), double(sb.hits), 1e-4 * double(sa.rays));
      EXPECT_NEAR(double(sa.indices.size()), double(sb.indices.size()), 1e-3 * double(sb.indices.size()) + 1);
    }
  }
}

// Which thread casts which ray (VDBLOC_CUDA_RAYCAST order=G interleaves the rays in G groups, also
// through the persistent threads' counter) changes nothing: every ray runs the same code of the same
// kernel and writes its own slot, so the results are equal bit for bit, including a group count
// that does not divide the rays (the last slots map past the end) and the submap. The launch shape
// (threads=128,minblocks=0 against the default 256 / 2) changes nothing either, nor the order of the
// wavefront's first march pass (wave_order=G, also with persistent march threads), nor the march
// without the voxel distances in leaves (vdist=0, fused and wavefront: the jumps over empty cubes of
// voxels visit no other candidate), nor the two-pass cast (passes=2: the march to the first
// candidate, then the rest from the ray's parked slot), nor the wavefront's exit passes (exitq=1:
// grazing crossings resolved in a pass of their own; exitq=0 resolves each candidate whole in the
// refinement pass; the default, exitq=-1, picks one by the last cast's grazing crossings; tail=0 runs every round as passes; exit_batch:
// the exit search's samples read 2 or 4 at a time, in the exit pass and in the fused kernel;
// exit_sync=0, the default: the exit pass walks the count the refinement pass left on the device;
// exit_sync=1: the host reads it first; overlap=1: each exit pass on a second stream alongside the
// next march, as the default does for these two scans; overlap=0 keeps the exit passes in the
// rounds; carve: the kernels' L1 / shared memory split, -2 the driver's choice, 0 the most L1, as
// the default gives the wavefront's kernels).
TEST(RaycastCuda, RayOrderChangesNothing) {
  if (!haveCuda()) GTEST_SKIP() << "no CUDA device: " << cudaStatus().reason;
  std::vector<const LevelSetMap*> maps = {&test::sphereTestMap()};
  if (std::filesystem::exists(test::dataDir() / "hdl_map/map2.pcd")) maps.push_back(&test::hdlTestMap());
  const char* old = std::getenv("VDBLOC_CUDA_RAYCAST");
  const std::string saved = old ? old : "";
  const std::vector<Pose3> poses = {poseFromXYZRPY(-3.5, 0.2, 0.3, 0, 0.05, 0.1), poseFromXYZRPY(0.5, 1.0, 0.0, 0, 0, 0.4)};
  for (const LevelSetMap* m : maps) {
    auto scanner = [&](const char* tuning) {
      ::setenv("VDBLOC_CUDA_RAYCAST", tuning, 1);
      auto s = std::make_unique<VirtualScanner>(*m, SensorModel::preset("os0-128"), Backend::Cuda, RaycastSettings{});
      if (old) ::setenv("VDBLOC_CUDA_RAYCAST", saved.c_str(), 1);
      else ::unsetenv("VDBLOC_CUDA_RAYCAST");
      return s;
    };
    auto ref = scanner("wave=0,order=1");
    const ScanResult a = ref->castBatch(poses);
    const Submap sa = ref->extractSubmap(poses[1]);
    // "wave=0": the default order and shape
    for (const char* v : {"wave=0", "wave=0,threads=128,minblocks=0", "wave=0,order=32", "wave=0,order=7",
                          "wave=0,order=128,persist=1", "wave=1,wave_order=32", "wave=1,wave_order=7,wfetch=1",
                          "wave=0,vdist=0", "wave=1,vdist=0", "wave=0,passes=2", "wave=0,passes=2,order=7",
                          "wave=1,exitq=0", "wave=1,exitq=1,tail=0,overlap=0", "wave=1,exitq=1,exit_batch=4,overlap=0",
                          "wave=1,exitq=1,exit_batch=2,tail=0,overlap=0", "wave=0,exit_batch=4", "wave=0,exit_batch=2,order=7",
                          "wave=1,exit_sync=1,overlap=0", "wave=1,exit_sync=0,exit_batch=2,tail=0,overlap=0",
                          "wave=1,exitq=1,overlap=1", "wave=1,exitq=1,overlap=1,tail=0", "wave=1,exitq=1",
                          "wave=1,carve=-2", "wave=0,carve=0", "wave=1,carve=100,overlap=0"}) {
      auto other = scanner(v);
      test::castOtherPosesFirst(*other);
      const ScanResult b = other->castBatch(poses);
      ASSERT_EQ(a.size(), b.size()) << v;
      std::size_t diff = 0, hits = 0;
      for (std::size_t i = 0; i < a.size(); ++i) {
        hits += a.hit[i];
        diff += a.hit[i] != b.hit[i] || a.range_m[i] != b.range_m[i] || a.normal_map[i] != b.normal_map[i] ||
                a.point_map[i] != b.point_map[i] || a.map_point[i] != b.map_point[i];
      }
      std::printf("%s %s: %zu rays, %zu hits, %zu rays differ\n", m->info().source.c_str(), v, a.size(), hits, diff);
      EXPECT_GT(hits, a.size() / 10) << v;
      EXPECT_EQ(diff, 0u) << v;
      const Submap sb = other->extractSubmap(poses[1]);
      EXPECT_EQ(sa.hits, sb.hits) << v;
      EXPECT_EQ(sa.indices, sb.indices) << v;
    }
  }
}

// The brush limit reaches the CUDA kernels (CastParams::max_brushes): the same properties as on the
// CPU, and with limit 2 results within the CPU parity tolerances of the CPU's cast with limit 2.
TEST(RaycastCuda, LowerBrushLimitOnlyEndsRaysSoonerAndMatchesCpu) {
  if (!haveCuda()) GTEST_SKIP() << "no CUDA device: " << cudaStatus().reason;
  VDBLOC_REQUIRE_DATA("hdl_map/map2.pcd");
  const ScanResult cu = test::expectLowerBrushLimitOnlyEndsRaysSooner(Backend::Cuda);
  const ScanResult cpu = test::brushLimitCast(Backend::Cpu, 2);
  ASSERT_EQ(cpu.size(), cu.size());
  const Agreement g = agreement(cpu, cu);
  EXPECT_LE(double(g.flag), kMaxFlagMismatchFraction * double(cpu.size()));
  EXPECT_LE(double(g.out), kMaxRangeOutlierFraction * double(g.both));
}
