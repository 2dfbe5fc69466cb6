// Virtual scanner on the CPU: accuracy against analytic shapes, bad input, submaps.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iterator>
#include <random>
#include <utility>

#include "raycast/raycast_backends.hpp"
#include "raycast_maps.hpp"
#include "raycast_shapes.hpp"
#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/transform.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/raycast/virtual_scanner.hpp"

using namespace vdbloc;

namespace {

constexpr float kVoxel = 0.05f;
// Accuracy bounds, as fractions of a voxel, for rays within 60 deg of the surface normal (along-ray
// errors grow as 1/cos at grazing incidence, so those are bounded separately by the distance of the
// hit point from the surface). Measured (docs/raycast.md): median ~0.02-0.03 voxel.
constexpr float kMedianRangeErrVoxels = 0.1f;
constexpr float kP95RangeErrVoxels = 0.3f;
constexpr float kP95SurfaceDistVoxels = 0.3f;  // all hits, any incidence: |distance of hit to surface|
constexpr float kMedianNormalErrDeg = 4.0f;
constexpr float kP95NormalErrDeg = 12.0f;

float quantile(std::vector<float> v, double q) {
  if (v.empty()) return 0.f;
  for (float& x : v) x = std::abs(x);
  std::sort(v.begin(), v.end());
  return v[std::size_t(q * double(v.size() - 1))];
}

struct Stats {
  std::vector<float> range_err, surf_dist, normal_deg;
  std::size_t agree = 0, rays = 0;
};

const LevelSetMap& sphereMap() { return test::sphereTestMap(); }

}  // namespace

TEST(RaycastCpu, SphereRangesAndNormalsAreSubVoxel) {
  const Eigen::Vector3f c(0.2f, -0.1f, 0.3f);
  const float R = 1.5f;
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  std::vector<Eigen::Vector4f> O, D;
  for (int i = 0; i < 4000; ++i) {
    const Eigen::Vector3f o = c + Eigen::Vector3f(-4.f, 0.3f * u(rng), 0.3f * u(rng));
    const Eigen::Vector3f d = (c + Eigen::Vector3f(0.f, 1.6f * u(rng), 1.6f * u(rng)) - o).normalized();
    O.emplace_back(o.x(), o.y(), o.z(), 1.f);
    D.emplace_back(d.x(), d.y(), d.z(), 0.f);
  }
  VirtualScanner vs(sphereMap(), SensorModel::preset("vlp16"), Backend::Cpu);
  const ScanResult r = vs.castRays(O, D, 0.f, 100.f);
  ASSERT_EQ(r.size(), O.size());
  Stats st;
  for (std::size_t i = 0; i < O.size(); ++i) {
    const Eigen::Vector3f o = O[i].head<3>(), d = D[i].head<3>();
    const float ta = test::raySphere(o, d, c, R);
    const bool h = std::isfinite(ta);
    // rays within w/2 of the silhouette may go either way (the shell brush test)
    const float b = (o - c - (o - c).dot(d) * d).norm();
    if (std::abs(b - R) < 0.75f * kVoxel) continue;
    ++st.rays;
    st.agree += h == bool(r.hit[i]);
    if (!(h && r.hit[i])) continue;
    const Eigen::Vector3f nt = (o + ta * d - c).normalized();
    st.surf_dist.push_back((r.point_map[i].head<3>() - c).norm() - R);
    st.normal_deg.push_back(float(std::acos(std::min(1.f, nt.dot(r.normal_map[i].head<3>()))) * 180.0 / M_PI));
    if (-nt.dot(d) > 0.5f) st.range_err.push_back(r.range_m[i] - ta);
  }
  EXPECT_GE(double(st.agree) / double(st.rays), 0.995) << st.agree << " of " << st.rays;
  const float med = quantile(st.range_err, 0.5), p95 = quantile(st.range_err, 0.95);
  std::printf("sphere: %zu rays, range err median %.4f p95 %.4f m, surface dist p95 %.4f m, normal median %.2f p95 %.2f deg\n",
              st.rays, med, p95, quantile(st.surf_dist, 0.95), quantile(st.normal_deg, 0.5), quantile(st.normal_deg, 0.95));
  EXPECT_LT(med, kMedianRangeErrVoxels * kVoxel);
  EXPECT_LT(p95, kP95RangeErrVoxels * kVoxel);
  EXPECT_LT(quantile(st.surf_dist, 0.95), kP95SurfaceDistVoxels * kVoxel);
  EXPECT_LT(quantile(st.normal_deg, 0.5), kMedianNormalErrDeg);
  EXPECT_LT(quantile(st.normal_deg, 0.95), kP95NormalErrDeg);
  // normals face the ray origin
  for (std::size_t i = 0; i < O.size(); ++i) {
    if (r.hit[i]) {
      ASSERT_LT(r.normal_map[i].head<3>().dot(D[i].head<3>()), 0.f);
    }
  }
}

TEST(RaycastCpu, NaiveZeroCrossingIsBiasedShortAndRefinementRemovesIt) {
  const Eigen::Vector3f c(0.2f, -0.1f, 0.3f);
  std::vector<Eigen::Vector4f> O, D;
  for (int i = 0; i < 400; ++i) {  // near-normal incidence: rays through the centre region
    const float a = 0.3f * std::sin(0.7f * i), b = 0.3f * std::cos(1.3f * i);
    const Eigen::Vector3f o = c + Eigen::Vector3f(-4.f, 0.f, 0.f);
    const Eigen::Vector3f d = (c + Eigen::Vector3f(0.f, a, b) - o).normalized();
    O.emplace_back(o.x(), o.y(), o.z(), 1.f);
    D.emplace_back(d.x(), d.y(), d.z(), 0.f);
  }
  double bias_ref = 0, bias_naive = 0;
  int n = 0;
  RaycastSettings naive;
  naive.naive_zero_crossing = true;
  VirtualScanner a(sphereMap(), SensorModel::preset("vlp16"), Backend::Cpu);
  VirtualScanner b(sphereMap(), SensorModel::preset("vlp16"), Backend::Cpu, naive);
  const ScanResult ra = a.castRays(O, D, 0.f, 100.f), rb = b.castRays(O, D, 0.f, 100.f);
  for (std::size_t i = 0; i < O.size(); ++i) {
    const float ta = test::raySphere(O[i].head<3>(), D[i].head<3>(), c, 1.5f);
    ASSERT_TRUE(ra.hit[i] && rb.hit[i]);
    bias_ref += ra.range_m[i] - ta;
    bias_naive += rb.range_m[i] - ta;
    ++n;
  }
  bias_ref /= n;
  bias_naive /= n;
  std::printf("mean range bias: refined %.4f m, naive ZeroCrossing %.4f m (voxel %.3f, shell w %.3f)\n", bias_ref,
              bias_naive, kVoxel, sphereMap().halfThickness());
  EXPECT_LT(std::abs(bias_ref), 0.05 * kVoxel);
  // the shell puts naive hits short by w, voxel-corner quantisation (+0.5 voxel on average) partly
  // offsets that: measured about -0.25 voxel
  EXPECT_LT(bias_naive, -0.15 * kVoxel);
}

TEST(RaycastCpu, TiltedPlaneRangesAndNormals) {
  const Eigen::Vector3f n = Eigen::Vector3f(0.3f, -0.2f, 1.f).normalized();
  const Eigen::Vector3f u = n.unitOrthogonal(), v = n.cross(u);
  LevelSetBuildSettings s;
  s.voxel_m = kVoxel;
  const LevelSetMap m = LevelSetMap::build(test::planeCloud({0.f, 0.f, 0.f}, u, v, 2.f, 2.f, 0.04f), s);
  SensorModel os = SensorModel::preset("os1-64");
  VirtualScanner vs(m, os, Backend::Cpu);
  const Pose3 T = poseFromXYZRPY(0.1, 0.2, 1.2, 0.0, 0.0, 0.4);
  const ScanResult r = vs.cast(T);
  std::vector<float> err, ang;
  std::size_t expect_hits = 0, hits_ok = 0;
  const auto dirs = os.directions();
  for (std::size_t i = 0; i < dirs.size(); ++i) {
    const Eigen::Vector3f o = T.translation().cast<float>(), d = T.rotation().cast<float>() * dirs[i];
    const float den = n.dot(d);
    float t = std::abs(den) > 1e-6f ? -n.dot(o) / den : -1.f;
    const Eigen::Vector3f q = o + t * d;
    const bool inside = t > 0 && std::abs(q.dot(u)) < 1.9f && std::abs(q.dot(v)) < 1.9f && t <= os.max_range_m;
    if (!inside) continue;
    ++expect_hits;
    if (!r.hit[i]) continue;
    ++hits_ok;
    if (-den > 0.5f) err.push_back(r.range_m[i] - t);
    ang.push_back(float(std::acos(std::min(1.f, r.normal_map[i].head<3>().dot(n))) * 180.0 / M_PI));
  }
  ASSERT_GT(expect_hits, 1000u);
  EXPECT_GE(double(hits_ok) / double(expect_hits), 0.99);
  std::printf("plane: %zu hits, range err median %.5f p95 %.5f m, normal median %.2f deg\n", hits_ok, quantile(err, 0.5),
              quantile(err, 0.95), quantile(ang, 0.5));
  EXPECT_LT(quantile(err, 0.5), kMedianRangeErrVoxels * kVoxel);
  EXPECT_LT(quantile(err, 0.95), kP95RangeErrVoxels * kVoxel);
  EXPECT_LT(quantile(ang, 0.5), kMedianNormalErrDeg);
}

TEST(RaycastCpu, BoxRoomFromInside) {
  const Eigen::Vector3f c(1.f, 0.5f, 1.2f), h(2.5f, 1.8f, 1.3f);
  LevelSetBuildSettings s;
  s.voxel_m = kVoxel;
  const LevelSetMap m = LevelSetMap::build(test::boxCloud(c, h, 0.04f), s);
  const SensorModel sm = SensorModel::preset("vlp16");
  VirtualScanner vs(m, sm, Backend::Cpu);
  const Pose3 T = poseFromXYZRPY(1.3, 0.2, 1.0, 0.05, -0.03, 0.7);
  const ScanResult r = vs.cast(T);
  const auto dirs = sm.directions();
  std::vector<float> err;
  std::size_t hits = 0, near_edge = 0;
  for (std::size_t i = 0; i < dirs.size(); ++i) {
    const Eigen::Vector3f o = T.translation().cast<float>(), d = T.rotation().cast<float>() * dirs[i];
    int axis = -1;
    const float t = test::rayBoxInside(o, d, c, h, &axis);
    const Eigen::Vector3f q = o + t * d;
    // distance of the analytic hit from the nearest box edge: edges/corners are rounded by the shell
    float edge = 1e9f;
    for (int a = 0; a < 3; ++a)
      if (a != axis) edge = std::min(edge, h[a] - std::abs(q[a] - c[a]));
    if (edge < 3 * kVoxel) {
      ++near_edge;
      continue;
    }
    ASSERT_TRUE(r.hit[i]) << "ray " << i << " expected at " << t;
    ++hits;
    if (std::abs(d[axis]) > 0.5f) err.push_back(r.range_m[i] - t);
  }
  std::printf("box: %zu hits (%zu near edges skipped), range err median %.5f p95 %.5f m\n", hits, near_edge,
              quantile(err, 0.5), quantile(err, 0.95));
  EXPECT_LT(quantile(err, 0.5), kMedianRangeErrVoxels * kVoxel);
  EXPECT_LT(quantile(err, 0.95), kP95RangeErrVoxels * kVoxel);
}

TEST(RaycastCpu, SampleDistanceAndGradientNearAPlane) {
  LevelSetBuildSettings s;
  s.voxel_m = kVoxel;
  const LevelSetMap m = LevelSetMap::build(
      test::planeCloud({0.f, 0.f, 0.f}, Eigen::Vector3f::UnitX(), Eigen::Vector3f::UnitY(), 1.f, 1.f, 0.04f), s);
  for (float z : {0.06f, 0.1f, 0.15f, -0.08f}) {
    Eigen::Vector3f g;
    const float d = m.sampleDistance(Eigen::Vector3f(0.13f, -0.27f, z), &g);
    EXPECT_NEAR(d, std::abs(z), 0.1f * kVoxel) << z;
    EXPECT_GT(std::abs(g.normalized().z()), 0.98f) << z;
    EXPECT_GT(g.z() * z, 0.f) << "gradient points away from the surface";
    EXPECT_TRUE(m.inBand(Eigen::Vector3f(0.13f, -0.27f, z)));
  }
  Eigen::Vector3f g;
  EXPECT_FLOAT_EQ(m.sampleDistance(Eigen::Vector3f(0.f, 0.f, 5.f), &g), float(m.bandWidth() + m.halfThickness()));
  EXPECT_EQ(g.squaredNorm(), 0.f);
  EXPECT_FALSE(m.inBand(Eigen::Vector3f(0.f, 0.f, 5.f)));
  EXPECT_EQ(m.nearestPoint(Eigen::Vector3f(0.f, 0.f, 5.f)), -1);
  const std::int64_t k = m.nearestPoint(Eigen::Vector3f(0.41f, 0.2f, 0.02f));
  ASSERT_GE(k, 0);
  EXPECT_LT((m.points().point(std::size_t(k)) - Eigen::Vector3f(0.41f, 0.2f, 0.f)).norm(), 0.05f);
}

TEST(RaycastCpu, BadRaysNeverHitAndNeverCrash) {
  VirtualScanner vs(sphereMap(), SensorModel::preset("vlp16"), Backend::Cpu);
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  std::vector<Eigen::Vector4f> O = {
      {-4, 0, 0, 1}, {-4, 0, 0, 1}, {-4, 0, 0, 1}, {nan, 0, 0, 1}, {-4, 0, 0, 1}, {-400, 0, 0, 1}, {-400, 0, 0, 1},
      {1e7f, 1e7f, 0, 1}, {0.2f, -0.1f, 0.3f, 1}};
  std::vector<Eigen::Vector4f> D = {
      {0, 0, 0, 0}, {nan, 1, 0, 0}, {inf, 0, 0, 0}, {1, 0, 0, 0}, {-1, 0, 0, 0}, {1, 0, 0, 0}, {0, 1, 0, 0},
      {-1, -1, 0, 0}, {0, 0, 1, 0}};
  const ScanResult r = vs.castRays(O, D, 0.f, 1000.f);
  const std::vector<int> expect = {0, 0, 0, 0, 0, 1, 0, 0, 1};  // far-outside origin still hits; inside hits the wall
  for (std::size_t i = 0; i < O.size(); ++i) EXPECT_EQ(int(r.hit[i]), expect[i]) << "ray " << i;
  const Eigen::Vector3f c(0.2f, -0.1f, 0.3f);
  // ray from 400 m away: still sub-voxel
  EXPECT_NEAR(r.range_m[5], test::raySphere(O[5].head<3>(), D[5].head<3>(), c, 1.5f), 0.1f * kVoxel);
  EXPECT_NEAR(r.range_m[8], 1.5f, 0.1f * kVoxel);
  // a non-normalised direction is normalised (ranges stay metric)
  const ScanResult r2 = vs.castRays({{-4, 0, 0, 1}}, {{7, 0, 0, 0}}, 0.f, 100.f);
  EXPECT_NEAR(r2.range_m[0], test::raySphere({-4, 0, 0}, {1, 0, 0}, c, 1.5f), 0.1f * kVoxel);
  EXPECT_THROW(vs.castRays(O, {}, 0.f, 1.f), InvalidInput);
  EXPECT_THROW(vs.castRays({}, {}, 2.f, 1.f), InvalidInput);
  Pose3 bad = Pose3::Identity();
  bad.translation().x() = std::nan("");
  EXPECT_THROW(vs.cast(bad), InvalidInput);
  EXPECT_EQ(vs.castBatch({}).size(), 0u);
}

TEST(RaycastCpu, RangeWindowAndMinRangeBlocking) {
  VirtualScanner vs(sphereMap(), SensorModel::preset("vlp16"), Backend::Cpu);
  std::vector<Eigen::Vector4f> O = {{-4, 0, 0, 1}}, D = {{1, 0, 0, 0}};
  EXPECT_EQ(vs.castRays(O, D, 0.f, 2.0f).hitCount(), 0u);   // beyond max range
  EXPECT_EQ(vs.castRays(O, D, 3.0f, 9.0f).hitCount(), 0u);  // the front wall is closer than min range: blocked
  EXPECT_EQ(vs.castRays(O, D, 0.f, 9.0f).hitCount(), 1u);
}

TEST(RaycastCpu, EmptyMapAndHugeBatch) {
  VirtualScanner empty(LevelSetMap(), SensorModel::preset("vlp16"), Backend::Cpu);
  const ScanResult r = empty.cast(Pose3::Identity());
  EXPECT_EQ(r.size(), SensorModel::preset("vlp16").numRays());
  EXPECT_EQ(r.hitCount(), 0u);
  EXPECT_TRUE(empty.extractSubmap(Pose3::Identity()).indices.empty());
  // 16,385 poses x 131,072 rays > 2^31: refused before anything is allocated
  VirtualScanner vs(sphereMap(), SensorModel::preset("os0-128"), Backend::Cpu);
  EXPECT_THROW(vs.castBatch(std::vector<Pose3>(16385, Pose3::Identity())), InvalidInput);
}

TEST(RaycastCpu, BatchEqualsSinglePoseCasts) {
  VirtualScanner vs(sphereMap(), SensorModel::preset("vlp16"), Backend::Cpu);
  std::vector<Pose3> poses = {poseFromXYZRPY(-3, 0, 0.3, 0, 0, 0.1), poseFromXYZRPY(0.2, 3, 0, 0.1, 0, -1.6),
                              poseFromXYZRPY(0.2, -0.1, 0.3, 0, 0.2, 0)};
  const ScanResult b = vs.castBatch(poses);
  ASSERT_EQ(b.num_poses, 3u);
  for (std::size_t p = 0; p < poses.size(); ++p) {
    const ScanResult s = vs.cast(poses[p]);
    ASSERT_GT(s.hitCount(), 100u);
    for (std::size_t i = 0; i < s.size(); ++i) {
      ASSERT_EQ(s.hit[i], b.hit[p * b.rays_per_pose + i]);
      ASSERT_EQ(s.range_m[i], b.range_m[p * b.rays_per_pose + i]);
    }
  }
  // sensor-frame points are the map-frame points moved by the inverse pose
  const ScanResult s = vs.cast(poses[1]);
  for (std::size_t i = 0; i < s.size(); ++i)
    if (s.hit[i]) {
      const Eigen::Vector3f pm = (poses[1] * s.point_sensor[i].head<3>().cast<double>()).cast<float>();
      ASSERT_LT((pm - s.point_map[i].head<3>()).norm(), 1e-4f);
      ASSERT_NEAR(s.point_sensor[i].head<3>().norm(), s.range_m[i], 1e-4f);
    }
}

TEST(RaycastCpu, SubmapOnTheRealMap) {
  VDBLOC_REQUIRE_DATA("hdl_map/map2.pcd");
  const LevelSetMap& m = test::hdlTestMap();
  const double voxel = m.voxelSize();
  VirtualScanner vs(m, SensorModel::preset("vlp16"), Backend::Cpu);
  const Pose3 T = poseFromXYZRPY(0.5, 1.0, 0.0, 0, 0, 0.4);
  const Submap sub = vs.extractSubmap(T);
  const ScanResult r = vs.cast(T);
  ASSERT_GT(sub.hits, 5000u);
  EXPECT_EQ(sub.hits, r.hitCount());
  ASSERT_GT(sub.indices.size(), 1000u);
  EXPECT_LT(sub.indices.size(), m.points().size() / 2);
  EXPECT_TRUE(std::is_sorted(sub.indices.begin(), sub.indices.end()));
  EXPECT_EQ(std::adjacent_find(sub.indices.begin(), sub.indices.end()), sub.indices.end());
  EXPECT_EQ(sub.cloud.size(), sub.indices.size());
  EXPECT_TRUE(sub.cloud.hasNormals());
  // every submap point is the nearest surfel of some hit: within a surfel radius + a voxel of it
  std::vector<std::uint8_t> seen(m.points().size(), 0);
  for (std::size_t i = 0; i < r.size(); ++i)
    if (r.hit[i]) {
      ASSERT_GE(r.map_point[i], 0);
      const float dd = (m.points().point(std::size_t(r.map_point[i])) - r.point_map[i].head<3>()).norm();
      // grazing hits may sit up to w / min_cos = 4 voxels along the ray from the surface point
      ASSERT_LT(dd, m.surfelRadii()[std::size_t(r.map_point[i])] + 5.f * float(voxel));
      seen[std::size_t(r.map_point[i])] = 1;
    }
  for (auto k : sub.indices) ASSERT_TRUE(seen[k]);
  // the radius crop at the sensor's max range contains the raycast submap
  const Submap crop = radiusCropSubmap(m, T, SensorModel::preset("vlp16").max_range_m + 1.f);
  EXPECT_TRUE(std::includes(crop.indices.begin(), crop.indices.end(), sub.indices.begin(), sub.indices.end()));
  const Submap small = radiusCropSubmap(m, T, 5.f);
  for (auto k : small.indices) ASSERT_LE((m.points().point(k) - T.translation().cast<float>()).norm(), 5.f);
}

// RaycastSettings::refine = false holds for the submap too: the nearest map points of each ray's
// first shell voxel, the same points the voxel-level cast gives per ray. It differs from the
// refined submap (grazing rays end at their first brush instead of the surface they reach; near
// the ground most of them within the minimum range, so they are misses).
TEST(RaycastCpu, VoxelLevelSubmapIsTheVoxelLevelCastsMapPoints) {
  VDBLOC_REQUIRE_DATA("hdl_map/map2.pcd");
  const LevelSetMap& m = test::hdlTestMap();
  RaycastSettings voxel;
  voxel.refine = false;
  VirtualScanner vr(m, SensorModel::preset("vlp16"), Backend::Cpu), vv(m, SensorModel::preset("vlp16"), Backend::Cpu, voxel);
  const Pose3 T = poseFromXYZRPY(0.5, 1.0, 0.0, 0, 0, 0.4);
  const Submap sv = vv.extractSubmap(T), sr = vr.extractSubmap(T);
  const ScanResult r = vv.cast(T);
  std::vector<std::uint32_t> expect;
  for (std::size_t i = 0; i < r.size(); ++i)
    if (r.hit[i] && r.map_point[i] >= 0) expect.push_back(std::uint32_t(r.map_point[i]));
  std::sort(expect.begin(), expect.end());
  expect.erase(std::unique(expect.begin(), expect.end()), expect.end());
  ASSERT_GT(expect.size(), 100u);
  EXPECT_EQ(sv.hits, r.hitCount());
  EXPECT_EQ(sv.indices, expect);
  EXPECT_NE(sv.indices, sr.indices);
  EXPECT_LT(sv.hits, sr.hits);
}

// The CPU march reads bit masks (kern::MarchMasks) instead of leaf headers and voxel values; the
// CUDA kernel reads the grid. Both paths must give bit-identical results (same voxels, same math).
namespace {
void expectMasksMatchGridReads(const LevelSetMap& m, const SensorModel& s, const Pose3& T) {
  const auto* grid = static_cast<const nanovdb::FloatGrid*>(m.gridData());
  detail::MarchMaskStore store, vstore;
  detail::buildMarchMasks(m.gridData(), store, m.indexGridData());
  // with the voxel distances in leaves (the CUDA and Vulkan default): the march jumps over empty
  // cubes of voxels inside leaves that may hold the shell, with the same results
  detail::buildMarchMasks(m.gridData(), vstore, m.indexGridData(), true, true);
  ASSERT_NE(store.masks.leaf_neg, nullptr);
  ASSERT_NE(store.masks.lower_dist, nullptr);
  ASSERT_EQ(store.masks.leaf_dist, nullptr);
  ASSERT_NE(vstore.masks.leaf_dist, nullptr);
  // the index grid is built over the float grid's voxels: the map points come through its leaves
  ASSERT_NE(store.masks.index_first_leaf, nullptr);
  const kern::CastParams p = detail::castParamsOf(m);
  const kern::Rigid3f R = toRigid3f(T);
  auto acc = grid->getAccessor();
  auto iacc = static_cast<const nanovdb::Int32Grid*>(m.indexGridData())->getAccessor();
  std::size_t hits = 0, with_point = 0;
  for (const Eigen::Vector3f& d : s.directions()) {
    const float dir[3] = {d.x(), d.y(), d.z()};
    kern::RayOut a, b, v;
    kern::castSensorRay(*grid, acc, &iacc, p, kern::kCastShell, R, dir, s.min_range_m, s.max_range_m, a, nullptr);
    kern::castSensorRay(*grid, acc, &iacc, p, kern::kCastShell, R, dir, s.min_range_m, s.max_range_m, b, &store.masks);
    kern::castSensorRay(*grid, acc, &iacc, p, kern::kCastShell, R, dir, s.min_range_m, s.max_range_m, v, &vstore.masks);
    for (const kern::RayOut* o : {&b, &v}) {
      ASSERT_EQ(a.hit, o->hit);
      ASSERT_EQ(a.range, o->range);
      for (int k = 0; k < 3; ++k) ASSERT_EQ(a.n_map[k], o->n_map[k]);
      ASSERT_EQ(a.map_point, o->map_point);
    }
    hits += std::size_t(a.hit);
    with_point += std::size_t(a.hit && a.map_point >= 0);
  }
  EXPECT_GT(hits, s.directions().size() / 10);
  EXPECT_GT(with_point, hits * 9 / 10);
}
}  // namespace

namespace {
/// Hit flag, range, normal and map-frame point of two casts of a ray equal bit for bit.
bool sameRay(const kern::RayOut& a, const kern::RayOut& b) {
  bool same = a.hit == b.hit && a.range == b.range;
  for (int k = 0; k < 3; ++k) same = same && a.n_map[k] == b.n_map[k] && a.p_map[k] == b.p_map[k];
  return same;
}
}  // namespace

// The CUDA wavefront cast runs the march and the refinement as separate passes over queues of
// parked rays (kern::ParkedRay: only the voxel, its time, the skip time and the brush count survive
// between the passes; setupRay recomputes the rest). The same passes on the CPU must end every ray
// exactly as the fused cast does, and the resume path must be exercised (rays that brush the shell
// go back to the march). No ray goes back to the march after kern::kMaxBrushes brushes; returns
// how many rays reached that limit. exitq (the CUDA wavefront's exitq=1): each refinement pass
// resolves its candidates' first stage (kern::resolveStart) and leaves the grazing crossings to an
// exit pass of their own (kern::resolveGrazing on the ray set up again from its parked state, as
// waveExitKernel does; exit_batch: its exit search's samples read that many at a time); the
// results must not change, and some crossings must take that path.
namespace {
std::size_t expectWavefrontMatchesFused(const LevelSetMap& m, const SensorModel& s, const Pose3& T, bool masks,
                                        bool exitq = false, int exit_batch = 1) {
  const auto* grid = static_cast<const nanovdb::FloatGrid*>(m.gridData());
  detail::MarchMaskStore store;
  if (masks) detail::buildMarchMasks(m.gridData(), store);
  const kern::MarchMasks* mm = masks ? &store.masks : nullptr;
  const kern::CastParams p = detail::castParamsOf(m);
  const kern::Rigid3f R = toRigid3f(T);
  auto acc = grid->getAccessor();
  using AccT = decltype(acc);
  const auto& dirs = s.directions();
  const std::size_t n = dirs.size();
  std::vector<kern::RayOut> fused(n), wave(n);
  for (std::size_t i = 0; i < n; ++i) {
    const float dir[3] = {dirs[i].x(), dirs[i].y(), dirs[i].z()};
    kern::castSensorRay(*grid, acc, static_cast<const AccT*>(nullptr), p, kern::kCastShell, R, dir, s.min_range_m,
                        s.max_range_m, fused[i], mm);
  }
  struct Ray {
    float dir[3];
    nanovdb::Vec3f o, d;
    kern::RaySetup S;
    kern::MarchState st;
  };
  auto setup = [&](std::uint32_t i, Ray& r) {
    for (int a = 0; a < 3; ++a) r.dir[a] = dirs[i][a];
    kern::sensorRay(R, r.dir, r.o, r.d);
    return kern::setupRay(p, r.o, r.d, s.max_range_m, r.S, r.st);
  };
  std::vector<kern::ParkedRay> to_refine, to_march;
  for (std::uint32_t i = 0; i < n; ++i) {
    Ray r;
    if (setup(i, r) && kern::marchRay(acc, r.S, r.st, mm)) to_refine.push_back(kern::parkRay(i, r.st));
  }
  std::size_t rounds = 0, resumed = 0, at_limit = 0, exits = 0;
  std::vector<kern::ExitRay> to_exit;
  // a resolved candidate: the ray ends at a surface (a hit inside the range window) or marches on
  auto finish = [&](std::uint32_t ray, const Ray& r, bool end, float t, const nanovdb::Vec3f& nrm) {
    if (end) {
      if (t >= s.min_range_m && t <= s.max_range_m) kern::sensorHit(r.dir, r.o, r.d, t, nrm, wave[ray]);
    } else {
      at_limit += r.st.brushes == kern::kMaxBrushes;
      to_march.push_back(kern::parkRay(ray, r.st));
    }
  };
  while (!to_refine.empty()) {
    to_march.clear();
    to_exit.clear();
    for (const kern::ParkedRay& e : to_refine) {
      Ray r;
      EXPECT_TRUE(setup(e.ray, r));
      EXPECT_LT(e.brushes, kern::kMaxBrushes) << "ray " << e.ray << " refined again after the brush limit";
      kern::unparkRay(e, false, r.st);
      float t = 0.f, tw = 0.f, c = 0.f;
      nanovdb::Vec3f nrm(0.f);
      bool end;
      if (exitq) {
        const int stage = kern::resolveStart(acc, p, r.S, r.st, t, nrm, tw, c);
        if (stage == kern::kResolvedGrazing) {
          to_exit.push_back({e, tw, c, nrm});
          continue;
        }
        end = stage == kern::kResolvedHit;
      } else {
        end = kern::resolveCandidate(acc, p, r.S, r.st, t, nrm);
      }
      finish(e.ray, r, end, t, nrm);
    }
    exits += to_exit.size();
    for (const kern::ExitRay& x : to_exit) {
      Ray r;
      EXPECT_TRUE(setup(x.e.ray, r));
      kern::unparkRay(x.e, false, r.st);
      float t = 0.f;
      const bool end = exit_batch == 4   ? kern::resolveGrazing<4>(acc, p, r.S, r.st, x.tw, x.c, t)
                       : exit_batch == 2 ? kern::resolveGrazing<2>(acc, p, r.S, r.st, x.tw, x.c, t)
                                         : kern::resolveGrazing(acc, p, r.S, r.st, x.tw, x.c, t);
      finish(x.e.ray, r, end, t, x.n);
    }
    resumed += to_march.size();
    to_refine.clear();
    for (const kern::ParkedRay& e : to_march) {
      Ray r;
      EXPECT_TRUE(setup(e.ray, r));
      kern::unparkRay(e, true, r.st);
      if (kern::marchRay(acc, r.S, r.st, mm)) to_refine.push_back(kern::parkRay(e.ray, r.st));
    }
    EXPECT_LT(++rounds, 10000u);
    if (rounds >= 10000u) break;
  }
  std::size_t hits = 0, mismatches = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (!sameRay(fused[i], wave[i]) && mismatches++ < 5) ADD_FAILURE() << "ray " << i << ": fused and wavefront passes differ";
    hits += std::size_t(fused[i].hit);
  }
  EXPECT_EQ(mismatches, 0u);
  EXPECT_GT(hits, n / 10);
  EXPECT_GT(resumed, 0u) << "no ray went back to the march: the resume path was not tested";
  if (exitq) {
    EXPECT_GT(exits, 0u) << "no grazing crossing: the exit pass was not tested";
  }
  return at_limit;
}
}  // namespace

TEST(RaycastCpu, WavefrontPassesMatchTheFusedCastOnTheSphere) {
  // from outside: the silhouette rays brush the shell
  // fused refinement, exit pass, exit pass with the samples 4 at a time
  for (const auto& [exitq, batch] : {std::pair{false, 1}, {true, 1}, {true, 4}})
    expectWavefrontMatchesFused(sphereMap(), SensorModel::preset("vlp16"), poseFromXYZRPY(-3.0, 0.2, 0.3, 0, 0.1, 0.1),
                                false, exitq, batch);
}

TEST(RaycastCpu, WavefrontPassesMatchTheFusedCastOnTheRealMap) {
  VDBLOC_REQUIRE_DATA("hdl_map/map2.pcd");
  // fused refinement, exit pass with the samples 1, 2 and 4 at a time
  for (const auto& [exitq, batch] : {std::pair{false, 1}, {true, 1}, {true, 2}, {true, 4}}) {
    const std::size_t at_limit = expectWavefrontMatchesFused(test::hdlTestMap(), SensorModel::preset("os0-128"),
                                                             poseFromXYZRPY(0.5, 1.0, 0.0, 0, 0, 0.4), true, exitq, batch);
    std::printf("exitq=%d exit_batch=%d: rays that reached the brush limit: %zu\n", int(exitq), batch, at_limit);
    EXPECT_GT(at_limit, 0u) << "no ray reached kern::kMaxBrushes: the limit was not exercised";
  }
}

// The shell exit search with its samples read 2 or 4 at a time (kern::findExitBatched; the CUDA
// tuning exit_batch) casts every ray as one sample at a time does, bit for bit: the same samples
// are tested in the same order.
namespace {
void expectBatchedExitChangesNothing(const LevelSetMap& m, const SensorModel& s, const Pose3& T) {
  const auto* grid = static_cast<const nanovdb::FloatGrid*>(m.gridData());
  detail::MarchMaskStore store;
  detail::buildMarchMasks(m.gridData(), store);
  const kern::CastParams p = detail::castParamsOf(m);
  const kern::Rigid3f R = toRigid3f(T);
  auto acc = grid->getAccessor();
  using AccT = decltype(acc);
  const auto& dirs = s.directions();
  std::size_t hits = 0, mismatches = 0;
  for (std::size_t i = 0; i < dirs.size(); ++i) {
    const float dir[3] = {dirs[i].x(), dirs[i].y(), dirs[i].z()};
    kern::RayOut one, two, four;
    const AccT* none = nullptr;
    kern::castSensorRay(*grid, acc, none, p, kern::kCastShell, R, dir, s.min_range_m, s.max_range_m, one, &store.masks);
    kern::castSensorRay<2>(*grid, acc, none, p, kern::kCastShell, R, dir, s.min_range_m, s.max_range_m, two, &store.masks);
    kern::castSensorRay<4>(*grid, acc, none, p, kern::kCastShell, R, dir, s.min_range_m, s.max_range_m, four, &store.masks);
    for (const kern::RayOut* b : {&two, &four})
      if (!sameRay(one, *b) && mismatches++ < 5) ADD_FAILURE() << "ray " << i << ": batched exit samples change the cast";
    hits += std::size_t(one.hit);
  }
  EXPECT_EQ(mismatches, 0u);
  EXPECT_GT(hits, dirs.size() / 10);
}
}  // namespace

TEST(RaycastCpu, BatchedExitSamplesChangeNothingOnTheSphere) {
  // from outside: the silhouette rays graze the shell
  expectBatchedExitChangesNothing(sphereMap(), SensorModel::preset("vlp16"), poseFromXYZRPY(-3.0, 0.2, 0.3, 0, 0.1, 0.1));
}

TEST(RaycastCpu, BatchedExitSamplesChangeNothingOnTheRealMap) {
  VDBLOC_REQUIRE_DATA("hdl_map/map2.pcd");
  expectBatchedExitChangesNothing(test::hdlTestMap(), SensorModel::preset("os0-128"), poseFromXYZRPY(0.5, 1.0, 0.0, 0, 0, 0.4));
}

TEST(RaycastCpu, MarchMasksMatchGridReadsOnTheSphere) {
  expectMasksMatchGridReads(sphereMap(), SensorModel::preset("vlp16"), poseFromXYZRPY(-3.0, 0.2, 0.3, 0, 0.1, 0.1));
}

TEST(RaycastCpu, MarchMasksMatchGridReadsOnTheRealMap) {
  VDBLOC_REQUIRE_DATA("hdl_map/map2.pcd");
  expectMasksMatchGridReads(test::hdlTestMap(), SensorModel::preset("vlp16"), poseFromXYZRPY(0.5, 1.0, 0.0, 0, 0, 0.4));
}

// The march's cell distances (kern::MarchMasks::lower_dist) are, per lower node, the Chebyshev
// distance from each child slot to the nearest slot whose lower_neg bit is set (255 in a node
// without one): checked against brute force on every lower node.
namespace {
void expectCellDistancesAreChebyshev(const LevelSetMap& m) {
  detail::MarchMaskStore store;
  detail::buildMarchMasks(m.gridData(), store);
  const std::size_t n_lower = store.lower_neg.size() / 64;
  ASSERT_EQ(store.lower_dist.size(), 4096 * n_lower);
  std::size_t checked = 0, far = 0;
  for (std::size_t l = 0; l < n_lower; ++l) {
    std::vector<int> set;
    for (int n = 0; n < 4096; ++n)
      if ((store.lower_neg[64 * l + std::size_t(n >> 6)] >> (n & 63)) & 1u) set.push_back(n);
    for (int n = 0; n < 4096; ++n) {
      int best = 255;
      for (int q : set)
        best = std::min(best, std::max({std::abs((n >> 8) - (q >> 8)), std::abs(((n >> 4) & 15) - ((q >> 4) & 15)),
                                        std::abs((n & 15) - (q & 15))}));
      ASSERT_EQ(int(store.lower_dist[4096 * l + std::size_t(n)]), best) << "lower node " << l << " slot " << n;
      far += best >= 2 && best < 255;
    }
    checked += set.empty() ? 0 : 1;
  }
  EXPECT_GT(checked, 0u);
  EXPECT_GT(far, 0u) << "no slot two or more cells from the shell: the jumps are not exercised";
}
}  // namespace

TEST(RaycastCpu, CellDistancesAreChebyshevDistancesOnTheSphere) { expectCellDistancesAreChebyshev(sphereMap()); }

TEST(RaycastCpu, CellDistancesAreChebyshevDistancesOnTheRealMap) {
  VDBLOC_REQUIRE_DATA("hdl_map/map2.pcd");
  expectCellDistancesAreChebyshev(test::hdlTestMap());
}

// The march's two loop structures (kern::kFlatMarch: one step per iteration on CUDA, per-level
// inner loops on the CPU) visit the same voxels: every candidate of every ray (march state after
// each call, the ray resumed past each candidate until it leaves its window) is the same, with the
// masks and cell distances, with the masks alone, and reading the grid.
namespace {
void expectFlatMarchMatchesNested(const LevelSetMap& m, const SensorModel& s, const Pose3& T) {
  const auto* grid = static_cast<const nanovdb::FloatGrid*>(m.gridData());
  detail::MarchMaskStore store;
  detail::buildMarchMasks(m.gridData(), store);
  kern::MarchMasks no_dist = store.masks;
  no_dist.lower_dist = nullptr;
  const kern::CastParams p = detail::castParamsOf(m);
  const kern::Rigid3f R = toRigid3f(T);
  auto acc = grid->getAccessor();
  using AccT = decltype(acc);
  const auto& dirs = s.directions();
  const kern::MarchMasks* variants[] = {&store.masks, &no_dist, nullptr};
  for (const kern::MarchMasks* mm : variants) {
    std::size_t candidates = 0, differ = 0;
    for (std::size_t i = 0; i < dirs.size(); ++i) {
      const float dir[3] = {dirs[i].x(), dirs[i].y(), dirs[i].z()};
      nanovdb::Vec3f o, d;
      kern::sensorRay(R, dir, o, d);
      kern::RaySetup S;
      kern::MarchState a, b;
      if (!kern::setupRay(p, o, d, s.max_range_m, S, a)) continue;
      b = a;
      kern::MarchCursor<AccT> ca(&acc.root(), mm), cb(&acc.root(), mm);
      for (int k = 0; k < 100000; ++k) {
        const bool ra = kern::marchRay<AccT, false>(acc, S, a, ca);
        const bool rb = kern::marchRay<AccT, true>(acc, S, b, cb);
        const bool same = ra == rb && (!ra || (a.c[0] == b.c[0] && a.c[1] == b.c[1] && a.c[2] == b.c[2] &&
                                               a.t == b.t && a.armed == b.armed));
        if (!same && differ++ < 5) ADD_FAILURE() << "ray " << i << ", candidate " << k << ": the two marches differ";
        if (!ra || !same) break;
        ++candidates;
        a.resume = b.resume = 1;  // step past the candidate, as after a brush
      }
    }
    EXPECT_EQ(differ, 0u);
    EXPECT_GT(candidates, dirs.size() / 4) << (mm ? "masks" : "grid reads");
  }
}
}  // namespace

TEST(RaycastCpu, FlatMarchMatchesNestedMarchOnTheSphere) {
  expectFlatMarchMatchesNested(sphereMap(), SensorModel::preset("vlp16"), poseFromXYZRPY(-3.0, 0.2, 0.3, 0, 0.1, 0.1));
}

TEST(RaycastCpu, FlatMarchMatchesNestedMarchOnTheRealMap) {
  VDBLOC_REQUIRE_DATA("hdl_map/map2.pcd");
  expectFlatMarchMatchesNested(test::hdlTestMap(), SensorModel::preset("os0-128"), poseFromXYZRPY(0.5, 1.0, 0.0, 0, 0, 0.4));
}

// RaycastSettings::max_brushes (docs/raycast.md, session 11): a lower brush limit only ends grazing
// rays sooner; bad limits are refused.
TEST(RaycastCpu, LowerBrushLimitOnlyEndsRaysSooner) {
  VDBLOC_REQUIRE_DATA("hdl_map/map2.pcd");
  test::expectLowerBrushLimitOnlyEndsRaysSooner(Backend::Cpu);
}

// The march restarts along the ray (kern::marchStateAt): cut each ray's window into segments of at
// least kSegment voxels, march each from the voxel at its start to the next one's, and the
// segments list the negative voxels (armed, no skip) of the march from the origin, the same voxels
// at the same times bit for bit. An ordered pass over that list then gives the fused cast's result
// bit for bit: each voxel from t_skip on is resolved on its own (kern::resolveCandidate with only
// t_skip and the brush count carried over). Together they are what a warp per slow ray would rest
// on (docs/raycast.md, session 17); voxels from later segments and voxels that t_skip passes over
// before a ray ends must both occur.
namespace {
void expectMarchRestartsAlongTheRay(const LevelSetMap& m, const SensorModel& s, const Pose3& T, int segments) {
  constexpr float kSegment = 16.0f;  // index units: segments shorter than a few voxels start inside the first one
  const auto* grid = static_cast<const nanovdb::FloatGrid*>(m.gridData());
  detail::MarchMaskStore store;
  detail::buildMarchMasks(m.gridData(), store);
  const kern::MarchMasks* mm = &store.masks;
  const kern::CastParams p = detail::castParamsOf(m);
  const kern::Rigid3f R = toRigid3f(T);
  auto acc = grid->getAccessor();
  using AccT = decltype(acc);
  const auto& dirs = s.directions();
  struct Voxel {
    int c[3];
    float t;
  };
  std::size_t rays = 0, list_diff = 0, cast_diff = 0, later = 0, passed_over = 0, resolved = 0;
  for (std::size_t i = 0; i < dirs.size(); ++i) {
    const float dir[3] = {dirs[i].x(), dirs[i].y(), dirs[i].z()};
    nanovdb::Vec3f o, d;
    kern::sensorRay(R, dir, o, d);
    kern::RaySetup S;
    kern::MarchState st;
    if (!kern::setupRay(p, o, d, s.max_range_m, S, st)) continue;
    ++rays;
    auto list = [&](const kern::RaySetup& Sw, kern::MarchState a, float before, std::vector<Voxel>& out) {
      kern::MarchCursor<AccT> cur(&acc.root(), mm);
      for (int k = 0; k < 100000 && kern::marchRay(acc, Sw, a, cur) && a.t < before; ++k) {
        out.push_back({{a.c[0], a.c[1], a.c[2]}, a.t});
        a.resume = 1;  // step past it, nothing skipped
      }
    };
    std::vector<Voxel> whole, split;
    list(S, st, 3.0e38f, whole);
    // the segments' starts: the origin, then the voxels at t0 + k L that lie on the ray
    std::vector<kern::MarchState> starts = {st};
    const float L = std::max(kSegment, (S.t1 - S.t0) / float(segments));
    for (int k = 1; k < segments; ++k) {
      kern::MarchState b;
      if (kern::marchStateAt(S, S.t0 + L * float(k), b) && b.t > starts.back().t) starts.push_back(b);
    }
    for (std::size_t k = 0; k < starts.size(); ++k) {
      const float end = k + 1 < starts.size() ? starts[k + 1].t : 3.0e38f;
      kern::RaySetup Sk = S;
      if (k + 1 < starts.size()) Sk.t1 = end;
      const std::size_t before = split.size();
      list(Sk, starts[k], end, split);
      if (k > 0) later += split.size() - before;
    }
    bool same = whole.size() == split.size();
    for (std::size_t q = 0; same && q < whole.size(); ++q)
      same = whole[q].c[0] == split[q].c[0] && whole[q].c[1] == split[q].c[1] && whole[q].c[2] == split[q].c[2] &&
             whole[q].t == split[q].t;
    if (!same && list_diff++ < 5)
      ADD_FAILURE() << "ray " << i << ": the segments list " << split.size() << " voxels, the march " << whole.size();
    // the ordered pass over the segments' voxels
    kern::RayOut fused, ordered;
    kern::castSensorRay(*grid, acc, static_cast<const AccT*>(nullptr), p, kern::kCastShell, R, dir, s.min_range_m,
                        s.max_range_m, fused, mm);
    float t_skip = st.t_skip;
    int brushes = 0;
    for (const Voxel& v : split) {
      if (!(v.t >= t_skip)) {
        ++passed_over;
        continue;
      }
      kern::MarchState x;  // the ray stopped at v, as the march would leave it there
      kern::unparkRay(kern::ParkedRay{0, {v.c[0], v.c[1], v.c[2]}, v.t, t_skip, brushes}, false, x);
      float t_m = 0.f;
      nanovdb::Vec3f nrm(0.f);
      ++resolved;
      if (kern::resolveCandidate(acc, p, S, x, t_m, nrm)) {
        if (t_m >= s.min_range_m && t_m <= s.max_range_m) kern::sensorHit(dir, o, d, t_m, nrm, ordered);
        break;
      }
      t_skip = x.t_skip;
      brushes = x.brushes;
      if (!(t_skip <= S.t1)) break;  // the brush limit
    }
    if (!sameRay(fused, ordered) && cast_diff++ < 5) ADD_FAILURE() << "ray " << i << ": the ordered pass and the fused cast differ";
  }
  std::printf("%zu rays, up to %d segments: %zu voxels from later segments, %zu resolved, %zu passed over by t_skip\n",
              rays, segments, later, resolved, passed_over);
  EXPECT_EQ(list_diff, 0u);
  EXPECT_EQ(cast_diff, 0u);
  EXPECT_GT(later, rays / 10) << "few voxels came from later segments: the restart was not tested";
  EXPECT_GT(passed_over, 0u) << "t_skip passed over no voxel before a ray's end: the ordered pass was not tested";
}
}  // namespace

TEST(RaycastCpu, MarchRestartsAlongTheRayOnTheSphere) {
  for (int k : {2, 8})
    expectMarchRestartsAlongTheRay(sphereMap(), SensorModel::preset("vlp16"), poseFromXYZRPY(-3.0, 0.2, 0.3, 0, 0.1, 0.1), k);
}

TEST(RaycastCpu, MarchRestartsAlongTheRayOnTheRealMap) {
  VDBLOC_REQUIRE_DATA("hdl_map/map2.pcd");
  for (int k : {2, 8, 32})
    expectMarchRestartsAlongTheRay(test::hdlTestMap(), SensorModel::preset("os0-128"), poseFromXYZRPY(0.5, 1.0, 0.0, 0, 0, 0.4), k);
}
