// Filters: voxelDownsample against a brute-force reference (std::map of integer voxel keys), the
// far-stray-point case where PCL's VoxelGrid overflows its 32-bit index and returns the input
// unfiltered (PEERS.md), and the range/NaN/box/radius filters.
#include <pcl/filters/voxel_grid.h>
#include <pcl/point_types.h>

#include <cmath>
#include <limits>
#include <map>
#include <random>
#include <tuple>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/filters.hpp"
#include "vdbloc/io/point_cloud_io.hpp"

using namespace vdbloc;

namespace {

PointCloud randomCloud(std::size_t n, float extent, unsigned seed, bool attrs) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-extent, extent);
  PointCloud c;
  for (std::size_t i = 0; i < n; ++i) c.push_back(Eigen::Vector3f(u(rng), u(rng), 0.2f * u(rng)));
  if (attrs) {
    c.intensity.resize(n);
    c.ring.resize(n);
    c.time_offset.resize(n);
    for (std::size_t i = 0; i < n; ++i) {
      c.intensity[i] = static_cast<float>(i % 100);
      c.ring[i] = static_cast<std::uint16_t>(i % 16);
      c.time_offset[i] = 1e-4f * static_cast<float>(i);
    }
  }
  return c;
}

struct RefVoxel {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  double isum = 0;
  std::size_t n = 0;
  std::size_t first = std::numeric_limits<std::size_t>::max();
};
using Key = std::tuple<long long, long long, long long>;

/// Straightforward reference: floor(p / leaf) as long long, std::map (ordered like ours).
std::map<Key, RefVoxel> referenceVoxels(const PointCloud& c, double leaf) {
  std::map<Key, RefVoxel> m;
  for (std::size_t i = 0; i < c.size(); ++i) {
    const auto& p = c.points[i];
    if (!std::isfinite(p.x()) || !std::isfinite(p.y()) || !std::isfinite(p.z())) continue;
    const Key k{static_cast<long long>(std::floor(p.x() / leaf)), static_cast<long long>(std::floor(p.y() / leaf)),
                static_cast<long long>(std::floor(p.z() / leaf))};
    auto& v = m[k];
    v.sum += p.head<3>().cast<double>();
    v.isum += c.hasIntensity() ? c.intensity[i] : 0.0;
    v.first = std::min(v.first, i);
    ++v.n;
  }
  return m;
}

// Centroids are summed in double in both; the only difference is summation order.
constexpr float kCentroidTol = 1e-5f;

void expectMatchesReference(const PointCloud& in, const PointCloud& out, double leaf) {
  const auto ref = referenceVoxels(in, leaf);
  ASSERT_EQ(out.size(), ref.size());
  std::size_t j = 0;
  for (const auto& [k, v] : ref) {
    const Eigen::Vector3f c = (v.sum / static_cast<double>(v.n)).cast<float>();
    ASSERT_LT((out.points[j].head<3>() - c).cwiseAbs().maxCoeff(), kCentroidTol * (1.f + c.cwiseAbs().maxCoeff())) << j;
    if (in.hasIntensity()) { EXPECT_NEAR(out.intensity[j], v.isum / static_cast<double>(v.n), 1e-4); }
    if (in.hasRing()) { EXPECT_EQ(out.ring[j], in.ring[v.first]); }
    ++j;
  }
}

}  // namespace

TEST(Filters, VoxelDownsampleMatchesReference) {
  const PointCloud c = randomCloud(20000, 10.f, 1, true);
  for (double leaf : {0.05, 0.3, 1.0, 25.0}) {
    const PointCloud d = voxelDownsample(c, leaf);
    expectMatchesReference(c, d, leaf);
    EXPECT_EQ(d.points.front().w(), 1.f);
  }
  // Deterministic.
  const PointCloud a = voxelDownsample(c, 0.3), b = voxelDownsample(c, 0.3);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) ASSERT_EQ(a.points[i], b.points[i]);
}

TEST(Filters, VoxelDownsampleFarStrayPointsPclOverflows) {
  // 10k points in a 2 m box plus stray points 400 km away. At 0.1 m leaves the grid spans 8e6
  // voxels in x and y: beyond PCL VoxelGrid's 32-bit index (8e6 * 8e6 * 5), so PCL warns and
  // returns the input unfiltered. (With spans whose product also overflows int64, PCL's own check
  // wraps and it filters with a wrapped index instead.)
  PointCloud c = randomCloud(10000, 1.f, 2, false);
  for (float s : {-4e5f, 4e5f}) {
    c.push_back(Eigen::Vector3f(s, 0.f, 0.f));
    c.push_back(Eigen::Vector3f(0.f, s, 0.f));
  }
  // With strays in z too, 1 cm voxels need 27 + 27 + 27 bits: more than one 63-bit key, so our
  // 64-bit tuple path runs; at 0.5 m (21 + 21 + 21 bits) and 0.1 m the packed radix path runs.
  PointCloud c3 = c;
  c3.push_back(Eigen::Vector3f(0.f, 0.f, 4e5f));
  c3.push_back(Eigen::Vector3f(0.f, 0.f, -4e5f));
  for (double l : {0.01, 0.1, 0.5}) {
    for (const PointCloud* in : {&c, &c3}) {
      const PointCloud d = voxelDownsample(*in, l);
      expectMatchesReference(*in, d, l);
      if (l >= 0.1) { EXPECT_LT(d.size(), in->size() / 4); }
    }
  }
  pcl::PointCloud<pcl::PointXYZ>::Ptr pc(new pcl::PointCloud<pcl::PointXYZ>);
  for (const auto& p : c.points) pc->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  pcl::VoxelGrid<pcl::PointXYZ> vg;
  vg.setInputCloud(pc);
  vg.setLeafSize(0.1f, 0.1f, 0.1f);
  pcl::PointCloud<pcl::PointXYZ> out;
  vg.filter(out);
  // The peer pitfall this test documents: PCL returned the input unchanged.
  EXPECT_EQ(out.size(), pc->size());
  EXPECT_LT(voxelDownsample(c, 0.1).size(), 1605u);  // 20 x 20 x 4 voxels + 4 strays
}

TEST(Filters, VoxelDownsampleRealBalmScanWithStrays) {
  // balm_seq/scan_089.pcd holds stray returns at -451 m / +128 m / +108 m
  // (tools/read_reference_values.py bounds).
  VDBLOC_REQUIRE_DATA("balm_seq");
  const PointCloud c = readPointCloud((test::dataDir() / "balm_seq/scan_089.pcd").string());
  const PointCloud d = voxelDownsample(c, 0.05);
  expectMatchesReference(c, d, 0.05);
  EXPECT_LT(d.size(), c.size() * 3 / 4);
  // PCL VoxelGrid at the same leaf: 9,220 x 2,900 x 2,220 voxels overflow its index -> unfiltered.
  pcl::PointCloud<pcl::PointXYZ>::Ptr pc(new pcl::PointCloud<pcl::PointXYZ>);
  for (const auto& p : c.points) pc->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  pcl::VoxelGrid<pcl::PointXYZ> vg;
  vg.setInputCloud(pc);
  vg.setLeafSize(0.05f, 0.05f, 0.05f);
  pcl::PointCloud<pcl::PointXYZ> out;
  vg.filter(out);
  EXPECT_EQ(out.size(), c.size());
}

TEST(Filters, VoxelDownsampleEdgeCases) {
  PointCloud c = randomCloud(1000, 1.f, 3, false);
  EXPECT_THROW(voxelDownsample(c, 0.0), InvalidInput);
  EXPECT_THROW(voxelDownsample(c, -1.0), InvalidInput);
  EXPECT_THROW(voxelDownsample(c, std::nan("")), InvalidInput);
  c.points[5].x() = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(voxelDownsample(c, 10.0).size(), 8u);  // NaN skipped; the others fill the 8 voxels around 0
  VoxelDownsampleSettings s;
  s.skip_non_finite = false;
  EXPECT_THROW(voxelDownsample(c, 10.0, s), InvalidInput);
  EXPECT_TRUE(voxelDownsample(PointCloud{}, 0.1).empty());
  PointCloud far;
  far.push_back(Eigen::Vector3f(3e38f, 0, 0));
  EXPECT_THROW(voxelDownsample(far, 1e-30), InvalidInput);
  // min_points_per_voxel drops sparse voxels.
  PointCloud two;
  two.push_back({0.1f, 0.1f, 0.1f});
  two.push_back({0.2f, 0.2f, 0.2f});
  two.push_back({5.1f, 0.1f, 0.1f});
  s = {};
  s.min_points_per_voxel = 2;
  const PointCloud d = voxelDownsample(two, 1.0, s);
  ASSERT_EQ(d.size(), 1u);
  EXPECT_NEAR(d.points[0].x(), 0.15f, 1e-6f);
  // Points exactly on a voxel boundary and negative coordinates: floor semantics.
  PointCloud b;
  b.push_back({-0.5f, 0.f, 0.f});
  b.push_back({0.f, 0.f, 0.f});
  b.push_back({-1.f, 0.f, 0.f});
  EXPECT_EQ(voxelDownsample(b, 1.0).size(), 2u);  // [-1,0) holds -1 and -0.5; [0,1) holds 0
  // Normals are averaged and re-normalised.
  PointCloud nrm;
  nrm.push_back({0.1f, 0.1f, 0.1f});
  nrm.push_back({0.2f, 0.1f, 0.1f});
  nrm.normals = {Eigen::Vector4f(1, 0, 0, 0), Eigen::Vector4f(0, 1, 0, 0)};
  const PointCloud dn = voxelDownsample(nrm, 1.0);
  EXPECT_NEAR(dn.normals[0].x(), std::sqrt(0.5f), 1e-6f);
  EXPECT_NEAR(dn.normals[0].head<3>().norm(), 1.f, 1e-6f);
}

TEST(Filters, RangeNanBoxRadius) {
  PointCloud c;
  for (int i = 0; i < 10; ++i) c.push_back(Eigen::Vector3f(static_cast<float>(i), 0.f, 0.f));
  c.intensity.assign(10, 0.f);
  for (int i = 0; i < 10; ++i) c.intensity[i] = static_cast<float>(10 * i);
  c.points[4].y() = std::numeric_limits<float>::infinity();
  const PointCloud f = removeNonFinite(c);
  ASSERT_EQ(f.size(), 9u);
  EXPECT_EQ(f.intensity[4], 50.f);  // attributes follow
  const PointCloud r = rangeFilter(c, 2.0, 6.0);  // 2,3,5,6 (4 is Inf)
  ASSERT_EQ(r.size(), 4u);
  EXPECT_EQ(r.points[2].x(), 5.f);
  EXPECT_THROW(rangeFilter(c, 3.0, 1.0), InvalidInput);
  EXPECT_THROW(rangeFilter(c, -1.0, 1.0), InvalidInput);
  const PointCloud b = cropBox(c, {1.5f, -1.f, -1.f}, {3.5f, 1.f, 1.f});
  ASSERT_EQ(b.size(), 2u);
  EXPECT_EQ(cropBox(c, {1.5f, -1.f, -1.f}, {3.5f, 1.f, 1.f}, true).size(), 7u);  // outside, finite only
  EXPECT_THROW(cropBox(c, {1.f, 0.f, 0.f}, {0.f, 1.f, 1.f}), InvalidInput);
  const PointCloud rc = radiusCrop(c, {8.f, 0.f, 0.f}, 1.0);
  EXPECT_EQ(rc.size(), 3u);  // 7, 8, 9
}

TEST(Filters, VoxelDownsampleAgreesWithPclOnRealScans) {
  // Where PCL's index does not overflow, both keep one point per occupied voxel: the counts agree
  // and every centroid matches PCL's to float rounding (PCL sums in float: kPclCentroidTol).
  VDBLOC_REQUIRE_DATA("kitti_pair");
  constexpr float kPclCentroidTol = 1e-4f;  // [m] float accumulation over up to ~100 points
  const PointCloud c = readPointCloud((test::dataDir() / "kitti_pair/source.ply").string());
  pcl::PointCloud<pcl::PointXYZ>::Ptr pc(new pcl::PointCloud<pcl::PointXYZ>);
  for (const auto& p : c.points) pc->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  pcl::VoxelGrid<pcl::PointXYZ> vg;
  vg.setInputCloud(pc);
  vg.setLeafSize(0.25f, 0.25f, 0.25f);
  pcl::PointCloud<pcl::PointXYZ> out;
  vg.filter(out);
  const PointCloud d = voxelDownsample(c, 0.25);
  ASSERT_EQ(d.size(), out.size());
  // Both are sorted by voxel, but in different axis orders: match through the voxel key.
  std::map<Key, Eigen::Vector3f> ours;
  for (const auto& p : d.points)
    ours[{static_cast<long long>(std::floor(p.x() / 0.25)), static_cast<long long>(std::floor(p.y() / 0.25)),
          static_cast<long long>(std::floor(p.z() / 0.25))}] = p.head<3>();
  std::size_t matched = 0;
  for (const auto& q : out) {
    const Key k{static_cast<long long>(std::floor(q.x / 0.25)), static_cast<long long>(std::floor(q.y / 0.25)),
                static_cast<long long>(std::floor(q.z / 0.25))};
    auto it = ours.find(k);
    if (it != ours.end() && (it->second - q.getVector3fMap()).cwiseAbs().maxCoeff() < kPclCentroidTol) ++matched;
  }
  EXPECT_EQ(matched, out.size());
}

// A per-point attribute with the wrong length is bad input for every filter: a typed error naming
// the attribute, never a read past the end of the short array.
TEST(Filters, MismatchedAttributeSizesAreInvalidInput) {
  PointCloud c;
  for (int i = 0; i < 100; ++i) c.push_back(Eigen::Vector3f(1.f + 0.01f * float(i), 0.f, 0.f));
  c.intensity.assign(10, 1.f);  // 10 entries for 100 points
  try {
    (void)rangeFilter(c, 0.0, 10.0);
    FAIL() << "rangeFilter accepted a 10-entry intensity array for 100 points";
  } catch (const InvalidInput& e) {
    EXPECT_NE(std::string(e.what()).find("intensity"), std::string::npos) << e.what();
  }
  EXPECT_THROW(radiusCrop(c, Eigen::Vector3f::Zero(), 5.0), InvalidInput);
  c.intensity.assign(100, 1.f);
  EXPECT_EQ(rangeFilter(c, 0.0, 10.0).intensity.size(), 100u);
}
