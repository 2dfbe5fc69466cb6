// sim::Primitive / sim::Scene: exact ray intersection against analytic answers, BVH == brute force,
// distances, and the procedural site's determinism and walkability.
#include <cmath>
#include <random>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/sim/scene.hpp"
#include "vdbloc/sim/site.hpp"
#include "vdbloc/sim/spot.hpp"

using namespace vdbloc;
using namespace vdbloc::sim;
using Eigen::Vector3d;

namespace {
constexpr double kExact = 1e-9;  // analytic answers are exact up to double rounding
}

TEST(SimScene, BoxAnalytic) {
  const Primitive b = Primitive::box({1, -1, -2}, {3, 1, 2});
  double t;
  Vector3d n;
  ASSERT_TRUE(b.intersect({0, 0, 0}, {1, 0, 0}, 0, 100, t, n));
  EXPECT_NEAR(t, 1.0, kExact);
  EXPECT_NEAR((n - Vector3d(-1, 0, 0)).norm(), 0.0, kExact);
  // non-unit direction: t in units of |dir|
  ASSERT_TRUE(b.intersect({0, 0, 0}, {2, 0, 0}, 0, 100, t, n));
  EXPECT_NEAR(t, 0.5, kExact);
  // diagonal ray enters through the y = -1 face at x = 2
  ASSERT_TRUE(b.intersect({2, -3, 0}, Vector3d(0, 1, 0), 0, 100, t, n));
  EXPECT_NEAR(t, 2.0, kExact);
  EXPECT_NEAR(n.y(), -1.0, kExact);
  // misses, t_max and behind the origin
  EXPECT_FALSE(b.intersect({0, 2, 0}, {1, 0, 0}, 0, 100, t, n));
  EXPECT_FALSE(b.intersect({0, 0, 0}, {1, 0, 0}, 0, 0.9, t, n));
  EXPECT_FALSE(b.intersect({0, 0, 0}, {-1, 0, 0}, 0, 100, t, n));
  // from inside: the exit face
  ASSERT_TRUE(b.intersect({2, 0, 0}, {0, 0, 1}, 1e-9, 100, t, n));
  EXPECT_NEAR(t, 2.0, kExact);
  EXPECT_NEAR(n.z(), 1.0, kExact);
  // rotated box: 45 deg about z, half 1: the corner along x is at sqrt(2)
  const Primitive r = Primitive::boxYaw({0, 0, 0}, {1, 1, 1}, M_PI / 4);
  ASSERT_TRUE(r.intersect({-5, 0, 0}, {1, 0, 0}, 0, 100, t, n));
  EXPECT_NEAR(t, 5.0 - std::sqrt(2.0), 1e-12);
  EXPECT_NEAR(r.distance({3, 0, 0}), 3.0 - std::sqrt(2.0), 1e-12);
}

TEST(SimScene, CylinderSphereQuadAnalytic) {
  double t;
  Vector3d n;
  // vertical cylinder radius 1 from z=0 to z=2 at the origin
  const Primitive c = Primitive::cylinder({0, 0, 0}, {0, 0, 2}, 1.0);
  ASSERT_TRUE(c.intersect({-5, 0, 1}, {1, 0, 0}, 0, 100, t, n));
  EXPECT_NEAR(t, 4.0, kExact);
  EXPECT_NEAR((n - Vector3d(-1, 0, 0)).norm(), 0.0, kExact);
  // off-centre chord: y = 0.6 -> x = -0.8
  ASSERT_TRUE(c.intersect({-5, 0.6, 1}, {1, 0, 0}, 0, 100, t, n));
  EXPECT_NEAR(t, 4.2, kExact);
  // cap from above
  ASSERT_TRUE(c.intersect({0.3, 0.2, 5}, {0, 0, -1}, 0, 100, t, n));
  EXPECT_NEAR(t, 3.0, kExact);
  EXPECT_NEAR(n.z(), 1.0, kExact);
  // passes above the top cap
  EXPECT_FALSE(c.intersect({-5, 0, 2.1}, {1, 0, 0}, 0, 100, t, n));
  // tilted pipe along x: radius 0.5 around the line y=0,z=3
  const Primitive pipe = Primitive::cylinder({-10, 0, 3}, {10, 0, 3}, 0.5);
  ASSERT_TRUE(pipe.intersect({2, 0, 0}, {0, 0, 1}, 0, 100, t, n));
  EXPECT_NEAR(t, 2.5, kExact);
  EXPECT_NEAR(n.z(), -1.0, kExact);
  EXPECT_NEAR(pipe.distance({2, 0, 5}), 1.5, kExact);
  // sphere radius 2 at (0,0,10): ray along z from origin
  const Primitive s = Primitive::sphere({0, 0, 10}, 2.0);
  ASSERT_TRUE(s.intersect({0, 0, 0}, {0, 0, 1}, 0, 100, t, n));
  EXPECT_NEAR(t, 8.0, kExact);
  // tangent-ish chord at x = 1: z = 10 - sqrt(3)
  ASSERT_TRUE(s.intersect({1, 0, 0}, {0, 0, 1}, 0, 100, t, n));
  EXPECT_NEAR(t, 10.0 - std::sqrt(3.0), kExact);
  EXPECT_NEAR(s.distance({0, 0, 0}), 8.0, kExact);
  // quad 2x2 in the plane z = 1
  const Primitive q = Primitive::quad({0, 0, 1}, {1, 0, 0}, {0, 1, 0});
  ASSERT_TRUE(q.intersect({0.5, -0.5, 0}, Vector3d(0, 0, 1), 0, 100, t, n));
  EXPECT_NEAR(t, 1.0, kExact);
  EXPECT_NEAR(n.z(), -1.0, kExact);  // facing the origin
  EXPECT_FALSE(q.intersect({1.5, 0, 0}, {0, 0, 1}, 0, 100, t, n));
  EXPECT_NEAR(q.distance({2, 0, 1}), 1.0, kExact);
}

TEST(SimScene, BvhEqualsBruteForce) {
  std::mt19937 gen(7);
  std::uniform_real_distribution<double> u(-20, 20), e(0.1, 2.0), a(-M_PI, M_PI);
  std::vector<Primitive> prims;
  for (int i = 0; i < 400; ++i) {
    const Vector3d c(u(gen), u(gen), u(gen) * 0.2);
    switch (i % 4) {
      case 0: prims.push_back(Primitive::box(c, c + Vector3d(e(gen), e(gen), e(gen)))); break;
      case 1: prims.push_back(Primitive::boxYaw(c, {e(gen), e(gen), e(gen)}, a(gen))); break;
      case 2: prims.push_back(Primitive::cylinder(c, c + Vector3d(u(gen), u(gen), u(gen)) * 0.1, e(gen) * 0.3)); break;
      default: prims.push_back(Primitive::sphere(c, e(gen))); break;
    }
  }
  const Scene scene(prims);
  EXPECT_GT(scene.nodeCount(), 100u);
  std::vector<Vector3d> origins, dirs;
  for (int i = 0; i < 3000; ++i) {
    origins.emplace_back(u(gen), u(gen), u(gen) * 0.2);
    dirs.push_back(Vector3d(u(gen), u(gen), u(gen) * 0.3).normalized());
  }
  const auto hits = scene.intersect(origins, dirs, 60.0);
  int n_hit = 0;
  for (std::size_t i = 0; i < dirs.size(); ++i) {
    Hit ref;
    for (std::size_t p = 0; p < prims.size(); ++p) {
      double t;
      Vector3d n;
      if (prims[p].intersect(origins[i], dirs[i], 1e-9, ref.hit ? ref.t : 60.0, t, n)) {
        ref.hit = true;
        ref.t = t;
        ref.primitive = static_cast<std::int32_t>(p);
      }
    }
    ASSERT_EQ(hits[i].hit, ref.hit) << "ray " << i;
    if (ref.hit) {
      ++n_hit;
      EXPECT_NEAR(hits[i].t, ref.t, 1e-9) << "ray " << i;
      EXPECT_NEAR(hits[i].normal.norm(), 1.0, 1e-9);
      EXPECT_EQ(scene.occluded(origins[i], dirs[i], ref.t + 1e-6), true);
    } else {
      EXPECT_FALSE(scene.occluded(origins[i], dirs[i], 60.0));
    }
    if (i % 10 == 0) {
      double dref = std::numeric_limits<double>::infinity();
      for (const auto& p : prims) dref = std::min(dref, p.distance(origins[i]));
      EXPECT_NEAR(scene.distance(origins[i]), dref, 1e-12);
    }
  }
  EXPECT_GT(n_hit, 300);  // the test exercises hits, not only misses
}

TEST(SimScene, DeepSkewedSceneStaysCorrect) {
  // Geometrically spaced spheres push a SAH build towards a deep, skewed tree; the depth guard
  // keeps traversal stacks bounded and the answers equal to brute force.
  std::vector<Primitive> prims;
  double x = 1.0;
  for (int i = 0; i < 3000; ++i, x *= 1.004) prims.push_back(Primitive::sphere({x, 0, 0}, 0.2 * (x - x / 1.004) + 1e-4));
  prims.push_back(Primitive::box({-1, -1, -1}, {-0.5, 1, 1}));
  const Scene scene(prims);
  for (double y : {0.0, 1e-5, 0.3}) {
    const Hit h = scene.intersect({-5, y, 0}, {1, 0, 0});
    ASSERT_TRUE(h.hit);
    EXPECT_NEAR(h.t, 4.0, kExact);  // the box in front of all spheres
    const Hit s = scene.intersect({0, y * 1e-3, 0}, {1, 0, 0});
    double tref = std::numeric_limits<double>::infinity();
    for (const auto& p : prims) {
      double t;
      Vector3d n;
      if (p.intersect({0, y * 1e-3, 0}, {1, 0, 0}, 1e-9, tref, t, n)) tref = t;
    }
    ASSERT_TRUE(s.hit);
    EXPECT_NEAR(s.t, tref, kExact);
  }
  for (int i = 0; i < 3000; i += 97) {
    const Vector3d q = prims[static_cast<std::size_t>(i)].center + Vector3d(0, 0.5, 0);
    double dref = std::numeric_limits<double>::infinity();
    for (const auto& p : prims) dref = std::min(dref, p.distance(q));
    EXPECT_NEAR(scene.distance(q), dref, 1e-12);
  }
}

TEST(SimScene, RejectsDegeneratePrimitives) {
  EXPECT_THROW(Scene({Primitive::box({0, 0, 0}, {1, 0, 1})}), InvalidInput);
  EXPECT_THROW(Scene({Primitive::sphere({0, 0, NAN}, 1.0)}), InvalidInput);
  const Scene empty;
  EXPECT_FALSE(empty.intersect({0, 0, 0}, {1, 0, 0}).hit);
  EXPECT_TRUE(std::isinf(empty.distance({0, 0, 0})));
}

TEST(SimSite, DeterministicAndSeedDependent) {
  const Site a = generateSite(5), b = generateSite(5), c = generateSite(6);
  ASSERT_EQ(a.primitives.size(), b.primitives.size());
  for (std::size_t i = 0; i < a.primitives.size(); ++i) {
    ASSERT_EQ(a.primitives[i].center, b.primitives[i].center);
    ASSERT_EQ(a.primitives[i].half, b.primitives[i].half);
  }
  ASSERT_EQ(a.path.size(), b.path.size());
  bool differs = a.primitives.size() != c.primitives.size();
  for (std::size_t i = 0; !differs && i < a.primitives.size(); ++i) differs = a.primitives[i].center != c.primitives[i].center;
  EXPECT_TRUE(differs);
  EXPECT_GT(a.stations.size(), 15u);
  EXPECT_GT(a.movable.size(), 5u);
  EXPECT_THROW(generateSite(1, SiteSettings{10.0, 10.0}), InvalidInput);
}

TEST(SimSite, RouteIsWalkable) {
  // For a few seeds: Spot's body (centre at body height) keeps clear of every obstacle, the route
  // climbs the stairs to the mezzanine and comes down, and stays inside the site.
  for (std::uint64_t seed : {1ull, 2ull, 3ull}) {
    const Site site = generateSite(seed);
    const Scene scene(site.primitives);
    const SpotMotion motion(site.path, SpotSettings{}, seed);
    double min_clear = 1e9, max_z = 0;
    for (double t = 0; t < motion.duration(); t += 0.1) {
      const Pose3 T = motion.T_world_base(t);
      min_clear = std::min(min_clear, scene.distance(T.translation()));
      max_z = std::max(max_z, T.translation().z());
      ASSERT_FALSE(scene.inside(T.translation())) << "seed " << seed << " t " << t;
      ASSERT_GT(T.translation().x(), 0.5);
      ASSERT_LT(T.translation().x(), site.settings.size_x_m - 0.5);
    }
    EXPECT_GT(min_clear, 0.25) << "seed " << seed;
    EXPECT_NEAR(max_z, site.mezzanine_z + SpotSettings{}.body_height_m, 0.05) << "seed " << seed;
    for (const auto& s : site.stations) EXPECT_FALSE(scene.inside(s)) << "station inside an object, seed " << seed;
    EXPECT_GT(motion.length(), 150.0);
  }
}

TEST(SimSpot, GaitSpeedAndStairs) {
  const Site site = generateSite(1);
  SpotSettings st;
  const SpotMotion m(site.path, st, 1);
  double max_roll = 0, dist_flat = 0, time_flat = 0;
  for (double t = 2.0; t < m.duration() - 2.0; t += 0.01) {
    const auto rpy = poseToXYZRPY(m.T_world_base(t));
    max_roll = std::max(max_roll, std::abs(rpy[3]));
  }
  EXPECT_NEAR(max_roll * 180 / M_PI, st.roll_amplitude_deg, 0.05);
  // average speed on the first straight (before the stairs) approaches 1 m/s
  dist_flat = m.distanceAt(5.0) - m.distanceAt(3.0);
  time_flat = 2.0;
  EXPECT_GT(dist_flat / time_flat, 0.8);
  EXPECT_LT(dist_flat / time_flat, 1.01);
  // pitch on the stairs follows the slope (nose up = negative pitch)
  double min_pitch = 0;
  for (double t = 0; t < 30; t += 0.05) min_pitch = std::min(min_pitch, poseToXYZRPY(m.T_world_base(t))[4]);
  const double slope = std::atan2(site.settings.stair_rise_m, site.settings.stair_run_m);
  EXPECT_NEAR(-min_pitch, slope, 0.12);
}

TEST(SimSpot, OdometryStartsAtTruthAndDrifts) {
  const Site site = generateSite(3);
  const SpotMotion m(site.path, SpotSettings{}, 3);
  std::vector<double> stamps;
  for (double t = 0; t < m.duration(); t += 0.1) stamps.push_back(t);
  const OdometrySettings os;
  const Trajectory odo = legOdometry(m, stamps, os, 3);
  ASSERT_EQ(odo.size(), stamps.size());
  EXPECT_TRUE(odo[0].T.isApprox(m.T_world_lidar(0.0), 1e-12));
  // after 10 m the error is small but non-zero; at the end it is a plausible fraction of the distance
  std::size_t k10 = 0;
  while (m.distanceAt(stamps[k10]) < 10.0) ++k10;
  const double e10 = (odo[k10].T.translation() - m.T_world_lidar(stamps[k10]).translation()).norm();
  EXPECT_GT(e10, 0.01);
  EXPECT_LT(e10, 0.6);
  const double dist = m.distanceAt(stamps.back());
  const double e_end = (odo.back().T.translation() - m.T_world_lidar(stamps.back()).translation()).norm();
  EXPECT_GT(e_end / dist, 0.003) << "odometry does not drift";
  EXPECT_LT(e_end / dist, 0.08) << "odometry drifts implausibly";
  // roll/pitch stay close to the truth (gravity-aligned IMU)
  const auto rpy_o = poseToXYZRPY(odo.back().T), rpy_t = poseToXYZRPY(m.T_world_lidar(stamps.back()));
  EXPECT_LT(std::abs(rpy_o[3] - rpy_t[3]), 0.01);
  EXPECT_LT(std::abs(rpy_o[4] - rpy_t[4]), 0.01);
  // deterministic
  const Trajectory again = legOdometry(m, stamps, os, 3);
  EXPECT_EQ((again.back().T.matrix() - odo.back().T.matrix()).cwiseAbs().maxCoeff(), 0.0);
}
