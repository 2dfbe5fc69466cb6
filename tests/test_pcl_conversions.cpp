// vdbloc <-> PCL conversions: exact round trips, attribute handling, NaN rules, organized clouds.
#include "vdbloc/pcl/conversions.hpp"

#include <limits>

#include "test_support.hpp"

using namespace vdbloc;

namespace {
PointCloud sample(std::size_t n) {
  PointCloud c;
  for (std::size_t i = 0; i < n; ++i) c.push_back(Eigen::Vector3f(0.1f * i, -0.2f * i, 1.f + 0.01f * i));
  c.intensity.resize(n);
  c.normals.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    c.intensity[i] = static_cast<float>(i) * 0.5f;
    c.normals[i] = Eigen::Vector4f(0.f, 0.6f, 0.8f, 0.f);
  }
  c.frame_id = "lidar";
  c.stamp = 1630577758.569490;
  return c;
}
}  // namespace

TEST(PclConversions, RoundTripXYZAndXYZI) {
  const PointCloud c = sample(100);
  const auto p = toPcl<pcl::PointXYZ>(c);
  EXPECT_EQ(p.width, 100u);
  EXPECT_EQ(p.height, 1u);
  EXPECT_TRUE(p.is_dense);
  EXPECT_EQ(p.header.frame_id, "lidar");
  const PointCloud back = fromPcl(p);
  ASSERT_EQ(back.size(), c.size());
  for (std::size_t i = 0; i < c.size(); ++i) EXPECT_EQ(back.points[i], c.points[i]);
  EXPECT_FALSE(back.hasIntensity());  // PointXYZ has none
  EXPECT_NEAR(back.stamp, c.stamp, 1e-6);  // microsecond stamps

  const auto pi = toPcl<pcl::PointXYZI>(c);
  const PointCloud bi = fromPcl(pi);
  EXPECT_EQ(bi.intensity, c.intensity);
  const auto pn = toPcl<pcl::PointXYZINormal>(c);
  const PointCloud bn = fromPcl(pn);
  ASSERT_TRUE(bn.hasNormals());
  EXPECT_EQ(bn.normals[5], c.normals[5]);
  // A cloud without intensity converts with intensity 0.
  PointCloud plain;
  plain.push_back({1.f, 2.f, 3.f});
  EXPECT_EQ(toPcl<pcl::PointXYZI>(plain)[0].intensity, 0.f);
}

TEST(PclConversions, NonFiniteRules) {
  // An organized 3 x 2 cloud with NaN holes, as sensors and keep_organized filters produce.
  pcl::PointCloud<pcl::PointXYZI> o(3, 2);
  for (std::size_t i = 0; i < o.size(); ++i) {
    o[i].x = static_cast<float>(i);
    o[i].y = 0.f;
    o[i].z = 1.f;
    o[i].intensity = 10.f * i;
  }
  o[1].x = std::numeric_limits<float>::quiet_NaN();
  o[4].z = std::numeric_limits<float>::infinity();
  o.is_dense = false;
  EXPECT_THROW(fromPcl(o), InvalidInput);
  const PointCloud d = fromPcl(o, {PclNonFinite::Drop});
  ASSERT_EQ(d.size(), 4u);  // flattened row by row, holes removed, attributes follow
  EXPECT_EQ(d.points[1].x(), 2.f);
  EXPECT_EQ(d.intensity[1], 20.f);
  const PointCloud k = fromPcl(o, {PclNonFinite::Keep});
  EXPECT_EQ(k.size(), 6u);
  EXPECT_EQ(k.firstNonFinite(), 1u);
  // is_dense is not trusted: a stale "true" with a NaN inside is still caught.
  o.is_dense = true;
  EXPECT_THROW(fromPcl(o), InvalidInput);
  // toPcl reports is_dense=false for a cloud holding NaN.
  EXPECT_FALSE(toPcl<pcl::PointXYZ>(k).is_dense);
  EXPECT_EQ(toPcl<pcl::PointXYZ>(k).size(), 6u);
}
