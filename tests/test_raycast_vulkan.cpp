// Vulkan (lavapipe in CI) virtual scanner against the CPU reference: hit flags, ranges, normals,
// map points and submaps; the grid split over several storage buffers; the too-large-map error.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "raycast/raycast_backends.hpp"
#include "raycast_maps.hpp"
#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/raycast/virtual_scanner.hpp"

using namespace vdbloc;

namespace {
// Parity tolerances. The GLSL twin performs the same operations in the same order as the C++
// (raycast_math.hpp), but the shader compiler may contract a*b+c into FMAs and reassociate, so
// a crossing that lies within float rounding of a voxel-level threshold can flip (a hit flag
// changes) and refined ranges differ in the last bits.
constexpr double kMaxFlagMismatchFraction = 0.002;  // hit flags that may differ (boundary rays)
constexpr float kRangeTolM = 1e-3f;                 // |range_cpu - range_vk| for common hits [m]
constexpr double kMaxRangeOutlierFraction = 0.002;  // common hits allowed beyond kRangeTolM
constexpr float kNormalTolDeg = 1.0f;
// The map point is the nearest surfel of the voxel the hit rounds into: a hit within float rounding
// of a voxel boundary picks the neighbouring voxel's surfel (the real map is sparser than the test
// shapes, neighbouring voxels often name different points).
constexpr double kMaxMapPointDiffFraction = 0.01;

struct Parity {
  std::size_t rays = 0, flag_diff = 0, both = 0, range_out = 0, normal_out = 0, mp_diff = 0;
};
Parity compare(const ScanResult& a, const ScanResult& b) {
  Parity p;
  p.rays = a.size();
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (a.hit[i] != b.hit[i]) {
      ++p.flag_diff;
      continue;
    }
    if (!a.hit[i]) continue;
    ++p.both;
    if (std::abs(a.range_m[i] - b.range_m[i]) > kRangeTolM) ++p.range_out;
    if (a.normal_map[i].head<3>().dot(b.normal_map[i].head<3>()) < std::cos(kNormalTolDeg * M_PI / 180.0)) ++p.normal_out;
    if (a.map_point[i] != b.map_point[i]) ++p.mp_diff;
  }
  return p;
}
/// The Vulkan cast of `poses` by a scanner made while environment variable `env` is `value` (unset
/// after, also on a throw; it must be unset before); other poses are cast first, so that a ray the
/// variant leaves uncast cannot show an earlier cast's output.
ScanResult castVulkanWithEnv(const LevelSetMap& m, const SensorModel& s, const std::vector<Pose3>& poses,
                             const char* env, const char* value) {
  ::setenv(env, value, 1);
  ScanResult r;
  try {
    VirtualScanner vk(m, s, Backend::Vulkan);
    test::castOtherPosesFirst(vk);
    r = vk.castBatch(poses);
  } catch (...) {
    ::unsetenv(env);
    throw;
  }
  ::unsetenv(env);
  return r;
}
/// Every output of a and b equal, bit for bit.
void expectIdentical(const ScanResult& a, const ScanResult& b, const std::string& what) {
  ASSERT_GT(a.hitCount(), a.size() / 20) << what;
  EXPECT_EQ(a.hit, b.hit) << what;
  EXPECT_EQ(a.range_m, b.range_m) << what;
  EXPECT_EQ(a.map_point, b.map_point) << what;
  EXPECT_EQ(a.normal_map, b.normal_map) << what;
  EXPECT_EQ(a.point_map, b.point_map) << what;
}

/// Calls check(map, poses, name) for the sphere and, where the data is, for hdl_map (two poses each).
template <typename F>
void onSphereAndRealMap(const F& check) {
  check(test::sphereTestMap(), {poseFromXYZRPY(-3.5, 0.2, 0.3, 0, 0.05, 0.1), poseFromXYZRPY(0.2, -0.1, 0.3, 0, 0, 0)}, "sphere");
  if (std::filesystem::exists(test::dataDir() / "hdl_map/map2.pcd"))
    check(test::hdlTestMap(), {poseFromXYZRPY(0.5, 1.0, 0.0, 0, 0, 0.4), poseFromXYZRPY(-6, 3, 0.5, 0.02, -0.01, 2.0)}, "hdl_map");
}

void expectParity(const Parity& p, const char* what) {
  std::printf("%s: %zu rays, %zu flag diffs, %zu common hits, %zu range outliers, %zu normal outliers, %zu map-point diffs\n",
              what, p.rays, p.flag_diff, p.both, p.range_out, p.normal_out, p.mp_diff);
  ASSERT_GT(p.both, p.rays / 20) << what;
  EXPECT_LE(double(p.flag_diff), kMaxFlagMismatchFraction * double(p.rays)) << what;
  EXPECT_LE(double(p.range_out), kMaxRangeOutlierFraction * double(p.both)) << what;
  EXPECT_LE(double(p.normal_out), kMaxRangeOutlierFraction * double(p.both)) << what;
  EXPECT_LE(double(p.mp_diff), kMaxMapPointDiffFraction * double(p.both)) << what;
}
}  // namespace

TEST(RaycastVulkan, SphereParityWithCpu) {
  VDBLOC_REQUIRE_VULKAN();
  const SensorModel s = test::smallLidar();
  VirtualScanner cpu(test::sphereTestMap(), s, Backend::Cpu), vk(test::sphereTestMap(), s, Backend::Vulkan);
  EXPECT_EQ(vk.backend(), Backend::Vulkan);
  const std::vector<Pose3> poses = {poseFromXYZRPY(-3.5, 0.2, 0.3, 0, 0.05, 0.1), poseFromXYZRPY(0.2, -0.1, 0.3, 0, 0, 0)};
  const ScanResult a = cpu.castBatch(poses), b = vk.castBatch(poses);
  EXPECT_EQ(b.backend, Backend::Vulkan);
  expectParity(compare(a, b), "sphere");
  for (std::size_t i = 0; i < a.size(); ++i)
    if (a.hit[i] && b.hit[i]) {
      ASSERT_LT((a.point_sensor[i] - b.point_sensor[i]).norm(), 2 * kRangeTolM + 1e-5f);
    }
}

TEST(RaycastVulkan, RealMapParityAndSubmap) {
  VDBLOC_REQUIRE_VULKAN();
  VDBLOC_REQUIRE_DATA("hdl_map/map2.pcd");
  const LevelSetMap& m = test::hdlTestMap();
  const SensorModel s = test::smallLidar();
  VirtualScanner cpu(m, s, Backend::Cpu), vk(m, s, Backend::Vulkan);
  const std::vector<Pose3> poses = {poseFromXYZRPY(0.5, 1.0, 0.0, 0, 0, 0.4), poseFromXYZRPY(-6, 3, 0.5, 0.02, -0.01, 2.0)};
  expectParity(compare(cpu.castBatch(poses), vk.castBatch(poses)), "hdl_map");
  const Submap sa = cpu.extractSubmap(poses[0]), sb = vk.extractSubmap(poses[0]);
  ASSERT_GT(sa.indices.size(), 100u);
  // the same map points up to the rays whose map point differs (kMaxRangeOutlierFraction)
  std::vector<std::uint32_t> common;
  std::set_intersection(sa.indices.begin(), sa.indices.end(), sb.indices.begin(), sb.indices.end(), std::back_inserter(common));
  EXPECT_GE(double(common.size()), 0.995 * double(sa.indices.size()));
  EXPECT_EQ(sb.backend, Backend::Vulkan);
  // the voxel-level submap (RaycastSettings::refine = false): the same on both, and not the refined one
  RaycastSettings voxel;
  voxel.refine = false;
  VirtualScanner cpu_v(m, s, Backend::Cpu, voxel), vk_v(m, s, Backend::Vulkan, voxel);
  const Submap va = cpu_v.extractSubmap(poses[0]), vb = vk_v.extractSubmap(poses[0]);
  ASSERT_GT(va.indices.size(), 100u);
  EXPECT_NE(va.indices, sa.indices);
  common.clear();
  std::set_intersection(va.indices.begin(), va.indices.end(), vb.indices.begin(), vb.indices.end(), std::back_inserter(common));
  EXPECT_GE(double(common.size()), 0.995 * double(va.indices.size()));
  EXPECT_EQ(va.hits, vb.hits);
}

TEST(RaycastVulkan, GridSplitOverSeveralBuffersGivesIdenticalResults) {
  VDBLOC_REQUIRE_VULKAN();
  const LevelSetMap& m = test::sphereTestMap();
  const SensorModel s = test::smallLidar();
  const Pose3 T = poseFromXYZRPY(-3.5, 0.2, 0.3, 0, 0.05, 0.1);
  // one binding: the raycast_one shader variant (no per-read buffer selection); split: raycast
  VirtualScanner one(m, s, Backend::Vulkan);
  const ScanResult a = one.cast(T);
  // emulate a small maxStorageBufferRange: the grids (about 6.7 MB) go into 4 buffers of 2 MiB
  const std::size_t total = m.gridBytes() + m.indexGridBytes();
  std::size_t chunk = 1;
  while (chunk * 4 < total) chunk *= 2;
  ASSERT_GT(total, 2 * chunk) << "the test needs at least 3 buffers";
  ::setenv("VDBLOC_VK_MAX_BINDING_BYTES", std::to_string(chunk).c_str(), 1);
  ScanResult b;
  try {
    VirtualScanner split(m, s, Backend::Vulkan);
    b = split.cast(T);
  } catch (...) {
    ::unsetenv("VDBLOC_VK_MAX_BINDING_BYTES");
    throw;
  }
  // too small: more than 4 buffers needed -> a typed error naming the sizes
  ::setenv("VDBLOC_VK_MAX_BINDING_BYTES", std::to_string(chunk / 4).c_str(), 1);
  try {
    VirtualScanner too_small(m, s, Backend::Vulkan);
    ADD_FAILURE() << "expected BackendUnavailable";
  } catch (const BackendUnavailable& e) {
    EXPECT_NE(std::string(e.what()).find("storage buffers"), std::string::npos) << e.what();
  }
  ::unsetenv("VDBLOC_VK_MAX_BINDING_BYTES");
  ASSERT_GT(a.hitCount(), 100u);
  EXPECT_EQ(a.hit, b.hit);
  EXPECT_EQ(a.range_m, b.range_m);
  EXPECT_EQ(a.map_point, b.map_point);
}

// The march masks (kern::MarchMasks as one more storage buffer) only replace reads of leaf values,
// leaf minima and lower-node children by bit tests of the same predicates: with and without them
// (VDBLOC_VK_RAYCAST_MASKS=0) the shader visits the same voxels and computes the same floats.
TEST(RaycastVulkan, MarchMasksGiveIdenticalResults) {
  VDBLOC_REQUIRE_VULKAN();
  const SensorModel s = test::smallLidar();
  // the default masks (with the cell and voxel distances) against no masks and against the masks
  // without the voxel distances
  auto check = [&](const LevelSetMap& m, const std::vector<Pose3>& poses, const char* what) {
    VirtualScanner with(m, s, Backend::Vulkan);
    const ScanResult a = with.castBatch(poses);
    for (const char* env : {"VDBLOC_VK_RAYCAST_MASKS", "VDBLOC_VK_RAYCAST_VDIST"})
      expectIdentical(a, castVulkanWithEnv(m, s, poses, env, "0"), std::string(what) + " " + env + "=0");
  };
  onSphereAndRealMap(check);
}

// The two-pass cast (VDBLOC_VK_RAYCAST_PASSES=2: the march to each ray's first candidate, then the
// rest from there; specialization constant 2 of the shader) gives the one-pass results bit for bit:
// on the sphere (one candidate per ray) and on hdl_map, whose grazing rays go on past brushes.
TEST(RaycastVulkan, TwoPassCastGivesTheOnePassResults) {
  VDBLOC_REQUIRE_VULKAN();
  const SensorModel s = test::smallLidar();
  auto check = [&](const LevelSetMap& m, const std::vector<Pose3>& poses, const char* what) {
    const char* env = "VDBLOC_VK_RAYCAST_PASSES";
    expectIdentical(castVulkanWithEnv(m, s, poses, env, "1"), castVulkanWithEnv(m, s, poses, env, "2"), what);
  };
  onSphereAndRealMap(check);
}

// Which invocation casts which ray (VDBLOC_VK_RAYCAST_ORDER=G interleaves each dispatch's rays in G
// groups; unset: 8 groups for dispatches up to 2^22 rays), how many rays one dispatch takes
// (VDBLOC_VK_RAYCAST_SLICE), in how many pieces the outputs come back (VDBLOC_VK_RAYCAST_UNPACK)
// the workgroup width (VDBLOC_VK_RAYCAST_WG, the shader's specialization constant 0) and the
// two-leaf corner reads (VDBLOC_VK_RAYCAST_STRADDLE, specialization constant 1) change nothing: the same shader code per ray, each ray writing its own slot. 7 does not divide the rays
// (the last invocations map past the end and cast nothing); slices of 1000 rays split the poses
// mid-scan, pieces of 777 rays split the dispatches.
TEST(RaycastVulkan, RayOrderAndSlicesChangeNothing) {
  VDBLOC_REQUIRE_VULKAN();
  const SensorModel s = test::smallLidar();
  const std::vector<Pose3> poses = {poseFromXYZRPY(-3.5, 0.2, 0.3, 0, 0.05, 0.1), poseFromXYZRPY(0.2, -0.1, 0.3, 0, 0, 0)};
  const char* names[5] = {"VDBLOC_VK_RAYCAST_ORDER", "VDBLOC_VK_RAYCAST_SLICE", "VDBLOC_VK_RAYCAST_UNPACK",
                          "VDBLOC_VK_RAYCAST_WG", "VDBLOC_VK_RAYCAST_STRADDLE"};
  std::string saved[5];
  bool had[5];
  for (int k = 0; k < 5; ++k) {
    const char* v = std::getenv(names[k]);
    had[k] = v != nullptr;
    saved[k] = v ? v : "";
  }
  auto restore = [&] {
    for (int k = 0; k < 5; ++k) {
      if (had[k]) ::setenv(names[k], saved[k].c_str(), 1);
      else ::unsetenv(names[k]);
    }
  };
  // values: nullptr = unset (the default)
  auto castWith = [&](const char* order, const char* slice, const char* unpack, const char* wg = nullptr,
                      const char* straddle = nullptr) {
    const char* values[5] = {order, slice, unpack, wg, straddle};
    for (int k = 0; k < 5; ++k) {
      if (values[k]) ::setenv(names[k], values[k], 1);
      else ::unsetenv(names[k]);
    }
    ScanResult r;
    try {
      VirtualScanner vk(test::sphereTestMap(), s, Backend::Vulkan);
      test::castOtherPosesFirst(vk);
      r = vk.castBatch(poses);
    } catch (...) {
      restore();
      throw;
    }
    restore();
    return r;
  };
  const ScanResult a = castWith("1", "16777216", nullptr);
  ASSERT_GT(a.hitCount(), a.size() / 20);
  ASSERT_GT(a.size(), 2000u);
  struct Variant {
    const char *order, *slice, *unpack, *wg, *straddle;
  };
  const Variant variants[] = {{nullptr, nullptr, nullptr, nullptr, nullptr}, {"32", "16777216", nullptr, nullptr, nullptr},
                              {"7", "16777216", nullptr, nullptr, nullptr}, {"1", "1000", nullptr, nullptr, nullptr},
                              {"7", "1000", nullptr, nullptr, nullptr},     {"1", "16777216", "777", nullptr, nullptr},
                              {nullptr, "1000", "777", nullptr, nullptr},   {nullptr, nullptr, nullptr, "256", nullptr},
                              {"7", "1000", nullptr, "32", nullptr},        {nullptr, nullptr, nullptr, nullptr, "0"},
                              {"7", "1000", nullptr, "128", "1"}};
  auto str = [](const char* v) { return std::string(v ? v : "default"); };
  for (const Variant& v : variants) {
    const ScanResult b = castWith(v.order, v.slice, v.unpack, v.wg, v.straddle);
    const std::string what = "order " + str(v.order) + ", slice " + str(v.slice) + ", unpack " + str(v.unpack) +
                             ", workgroup " + str(v.wg) + ", straddle " + str(v.straddle);
    EXPECT_EQ(a.hit, b.hit) << what;
    EXPECT_EQ(a.range_m, b.range_m) << what;
    EXPECT_EQ(a.map_point, b.map_point) << what;
    EXPECT_EQ(a.normal_map, b.normal_map) << what;
    EXPECT_EQ(a.point_map, b.point_map) << what;
    EXPECT_EQ(a.point_sensor, b.point_sensor) << what;
  }
}

// The naive baseline shader (raycast_naive.comp: pnanovdb_hdda_zero_crossing, the twin of
// nanovdb::ZeroCrossing) binds the same buffers as the refined one; it agrees with the CPU's naive
// cast within the parity tolerances above (voxel-quantised ranges, same rounding caveats).
TEST(RaycastVulkan, NaiveBaselineMatchesCpu) {
  VDBLOC_REQUIRE_VULKAN();
  RaycastSettings rs;
  rs.naive_zero_crossing = true;
  const SensorModel s = test::smallLidar();
  VirtualScanner cpu(test::sphereTestMap(), s, Backend::Cpu, rs), vk(test::sphereTestMap(), s, Backend::Vulkan, rs);
  const Pose3 T = poseFromXYZRPY(-3.5, 0.2, 0.3, 0, 0.05, 0.1);
  const ScanResult a = cpu.cast(T), b = vk.cast(T);
  ASSERT_GT(a.hitCount(), a.size() / 20);
  std::size_t flag_diff = 0, range_out = 0, both = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (a.hit[i] != b.hit[i]) {
      ++flag_diff;
    } else if (a.hit[i]) {
      ++both;
      range_out += std::abs(a.range_m[i] - b.range_m[i]) > kRangeTolM;
    }
  }
  EXPECT_LE(double(flag_diff), kMaxFlagMismatchFraction * double(a.size()));
  EXPECT_LE(double(range_out), kMaxRangeOutlierFraction * double(both));
}

// Rays that stress the march's termination and its boundary arithmetic: bad directions and
// origins (never hit), axis-aligned rays from voxel corners and node boundaries (every crossing on
// a voxel plane), tiny and negative-zero direction components, origins far outside the grid and
// inside the solid. The shader must finish (the run completing is part of the test), agree with the
// CPU on the bad rays exactly and elsewhere within the parity tolerances; a hit has a finite range
// inside the window and a unit normal.
TEST(RaycastVulkan, DegenerateRaysTerminateAndMatchCpu) {
  VDBLOC_REQUIRE_VULKAN();
  const LevelSetMap& m = test::sphereTestMap();
  const SensorModel s = test::smallLidar();
  VirtualScanner cpu(m, s, Backend::Cpu), vk(m, s, Backend::Vulkan);
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  std::vector<Eigen::Vector4f> O = {{-4, 0, 0, 1}, {-4, 0, 0, 1}, {-4, 0, 0, 1}, {nan, 0, 0, 1}, {1e7f, 1e7f, 0, 1}};
  std::vector<Eigen::Vector4f> D = {{0, 0, 0, 0}, {nan, 1, 0, 0}, {inf, 0, 0, 0}, {1, 0, 0, 0}, {-1, -1, 0, 0}};
  const std::size_t n_bad = O.size();
  const float vox = float(m.voxelSize());
  const Eigen::Vector3f dirs[] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1},
                                  {1, 1e-30f, -0.f}, {-0.f, 1, 1e-38f}, {1e-20f, 1e-20f, -1}, {1, 1, 1}, {-1, 0.5f, 1e-7f}};
  // origins: voxel corners (k * voxel) on a line through the sphere centre region, half-voxel
  // offsets, a lower-node boundary (128 voxels), far outside, and the sphere centre (inside the solid)
  std::vector<Eigen::Vector3f> origins;
  for (int k = -40; k <= 40; k += 8)
    for (float off : {0.f, 0.5f})
      origins.emplace_back((float(k) + off) * vox, (float(k / 2) + off) * vox, 0.3f + off * vox);
  origins.emplace_back(128 * vox, 0.f, 0.f);
  origins.emplace_back(-128 * vox, -128 * vox, 0.3f);
  origins.emplace_back(-400.f, -0.1f, 0.3f);
  origins.emplace_back(0.2f, -0.1f, 0.3f);
  for (const auto& o : origins)
    for (const auto& d : dirs) {
      O.emplace_back(o.x(), o.y(), o.z(), 1.f);
      D.emplace_back(d.x(), d.y(), d.z(), 0.f);
    }
  const ScanResult a = cpu.castRays(O, D, 0.f, 1000.f), b = vk.castRays(O, D, 0.f, 1000.f);
  ASSERT_EQ(b.size(), O.size());
  for (std::size_t i = 0; i < n_bad; ++i) {
    EXPECT_EQ(a.hit[i], 0) << "ray " << i;
    EXPECT_EQ(b.hit[i], 0) << "ray " << i;
  }
  std::size_t flag_diff = 0, both = 0, range_out = 0;
  for (std::size_t i = n_bad; i < O.size(); ++i) {
    if (b.hit[i]) {
      EXPECT_TRUE(std::isfinite(b.range_m[i]) && b.range_m[i] >= 0.f && b.range_m[i] <= 1000.f) << "ray " << i;
      EXPECT_NEAR(b.normal_map[i].head<3>().norm(), 1.f, 1e-4f) << "ray " << i;
    }
    if (a.hit[i] != b.hit[i]) {
      ++flag_diff;
    } else if (a.hit[i]) {
      ++both;
      range_out += std::abs(a.range_m[i] - b.range_m[i]) > kRangeTolM;
    }
  }
  std::printf("degenerate rays: %zu, %zu flag diffs, %zu common hits, %zu range outliers\n", O.size() - n_bad, flag_diff,
              both, range_out);
  ASSERT_GT(both, (O.size() - n_bad) / 10);
  // these rays sit on voxel planes by construction, where float rounding decides more often than for
  // sensor rays: one flag or range outlier is allowed on top of the sensor-ray fractions
  EXPECT_LE(double(flag_diff), kMaxFlagMismatchFraction * double(O.size()) + 1.0);
  EXPECT_LE(double(range_out), kMaxRangeOutlierFraction * double(both) + 1.0);
}

// Regression: nanovdb::HDDA's update (the GLSL port's, before the fix) recomputed the voxel as
// floor(position) on a level change, which on a face crossed downwards is the voxel being left; at
// a voxel edge the march then bounced between two cells at one t0, alternating levels. This ray
// (VLP-16 ray 27,225 from (0.5, 1, 0), yaw 0, hdl_map at 5 cm) took 9,332 loop iterations on
// lavapipe, 9,293 of them level changes at one t0 (on a GPU with other rounding it need not end).
TEST(RaycastVulkan, MarchDoesNotBounceBetweenCellsAtAnEdge) {
  VDBLOC_REQUIRE_VULKAN();
  VDBLOC_REQUIRE_DATA("hdl_map/map2.pcd");
#if VDBLOC_WITH_VULKAN
  LevelSetBuildSettings bs;
  bs.voxel_m = 0.05;
  const LevelSetMap m = LevelSetMap::build(readPointCloud((test::dataDir() / "hdl_map/map2.pcd").string()), bs);
  const Eigen::Vector3f dir = SensorModel::preset("vlp16").direction(27225);
  auto dev = detail::makeVulkanRaycast(m.gridData(), m.gridBytes(), m.indexGridData(), m.indexGridBytes(), m.points().size());
  kern::Rigid3f T;
  for (float& x : T.m) x = 0.f;
  T.m[0] = T.m[5] = T.m[10] = 1.f;
  T.m[3] = 0.5f;
  T.m[7] = 1.0f;
  const float d4[4] = {dir.x(), dir.y(), dir.z(), 0.f};
  detail::RayBatch b;
  b.poses = &T;
  b.n_poses = 1;
  b.dirs = d4;
  b.n_rays = 1;
  b.min_range = 0.f;
  b.max_range = 100.f;
  b.params = detail::castParamsOf(m);
  std::uint8_t hit = 0;
  float range = 0.f, steps = 0.f;
  detail::RayOutputs o;
  o.hit = &hit;
  o.range = &range;
  o.steps = &steps;
  dev->cast(b, o);
  // the same ray on the CPU reference
  VirtualScanner cpu(m, SensorModel::preset("vlp16"), Backend::Cpu);
  const ScanResult r = cpu.castRays({Eigen::Vector4f(0.5f, 1.f, 0.f, 1.f)}, {Eigen::Vector4f(d4[0], d4[1], d4[2], 0.f)}, 0.f, 100.f);
  std::printf("edge ray: %.0f loop iterations, hit %d range %.4f m (cpu: hit %d range %.4f m)\n", steps, int(hit), range,
              int(r.hit[0]), r.range_m[0]);
  EXPECT_GT(steps, 0.f);
  // the ray crosses ~600 voxels of the map's box: a march visits each face once (and may change
  // level there); 2,000 leaves room for its refinements, the bouncing march needed 9,332
  EXPECT_LT(steps, 2000.f);
  EXPECT_EQ(int(hit), int(r.hit[0]));
  if (hit && r.hit[0]) {
    EXPECT_NEAR(range, r.range_m[0], kRangeTolM);
  }
#else
  GTEST_SKIP() << "built without Vulkan (the test drives the Vulkan device object directly)";
#endif
}

// The direction table stays resident between calls: alternating the scanner's scan with ray lists
// of their own on one scanner gives what fresh scanners give (tests/raycast_maps.hpp).
TEST(RaycastVulkan, ResidentDirectionTableFollowsTheCalls) {
  VDBLOC_REQUIRE_VULKAN();
  test::expectResidentDirectionTableFollowsTheCalls(Backend::Vulkan);
}

// The brush limit reaches the shader (a push constant): the same properties as on the CPU, and
// with limit 2 the Vulkan cast agrees with the CPU's within the parity tolerances.
TEST(RaycastVulkan, LowerBrushLimitOnlyEndsRaysSoonerAndMatchesCpu) {
  VDBLOC_REQUIRE_VULKAN();
  VDBLOC_REQUIRE_DATA("hdl_map/map2.pcd");
  const ScanResult vk = test::expectLowerBrushLimitOnlyEndsRaysSooner(Backend::Vulkan);
  expectParity(compare(test::brushLimitCast(Backend::Cpu, 2), vk), "hdl_map, max_brushes 2");
}
