// AMCL: motion model statistics, KLD / resampling, convergence on a synthetic map and on real aces,
// semi-occupied cells, settings YAML.
#include <gtest/gtest.h>

#include <fstream>
#include <random>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/twod/amcl.hpp"

using namespace vdbloc;
using namespace vdbloc::twod;

TEST(TwodAmcl, MotionModelStatistics) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> n01;
  const double a1 = 0.05, a2 = 0.01, a3 = 0.04, a4 = 0.02;
  const Pose2 o0(2, 3, 0.3), o1 = o0 * Pose2(1.0, 0.0, 0.0);  // 1 m straight ahead
  const Pose2 start(-1, 1, 1.0);
  const int N = 40000;
  double sd = 0, sd2 = 0, st = 0, st2 = 0;
  for (int i = 0; i < N; ++i) {
    const Pose2 p = sampleMotionOdometry(start, o0, o1, a1, a2, a3, a4, n01(rng), n01(rng), n01(rng));
    const Pose2 d = between(start, p);
    const double dist = std::hypot(d.x, d.y);
    sd += dist;
    sd2 += dist * dist;
    st += d.theta;
    st2 += d.theta * d.theta;
  }
  const double md = sd / N, vd = sd2 / N - md * md, mt = st / N, vt = st2 / N - mt * mt;
  EXPECT_NEAR(md, 1.0, 0.005);
  EXPECT_NEAR(vd, a3 * 1.0, 0.004);        // translation variance a3 trans^2 (+ a4 rot^2 = 0)
  EXPECT_NEAR(mt, 0.0, 0.003);
  EXPECT_NEAR(vt, 2 * a2 * 1.0, 0.002);    // rot1 and rot2 each a2 trans^2
  // zero noise reproduces the odometry increment in the particle's frame
  const Pose2 p = sampleMotionOdometry(start, o0, o1, a1, a2, a3, a4, 0, 0, 0);
  const Pose2 want = start * between(o0, o1);
  EXPECT_NEAR(p.x, want.x, 1e-12);
  EXPECT_NEAR(p.y, want.y, 1e-12);
  EXPECT_NEAR(p.theta, want.theta, 1e-12);
}

TEST(TwodAmcl, KldBoundAndLowVarianceResampling) {
  EXPECT_EQ(kldBound(1, 0.01, 2.33, 100, 5000), 100);
  // Fox 2003 eq. 9 by hand: k = 100, eps 0.01, z 2.33: 99/0.02 * (1 - 2/891 + sqrt(2/891) 2.33)^3 = 6736
  const int n = kldBound(100, 0.01, 2.33, 10, 100000);
  EXPECT_NEAR(n, 6736, 2);
  EXPECT_EQ(kldBound(100000, 0.01, 2.33, 10, 5000), 5000);
  const std::vector<double> w{0.1, 0.0, 0.6, 0.3};
  const auto idx = lowVarianceResample(w, 10, 0.5);
  std::vector<int> c(4, 0);
  for (int i : idx) ++c[static_cast<std::size_t>(i)];
  EXPECT_EQ(c[0], 1);
  EXPECT_EQ(c[1], 0);
  EXPECT_EQ(c[2], 6);
  EXPECT_EQ(c[3], 3);
  EXPECT_THROW(lowVarianceResample({0.0, 0.0}, 3, 0.2), InvalidInput);
}

namespace {
// An asymmetric 12 m x 8 m floor with rooms and boxes.
std::shared_ptr<OccupancyGrid> syntheticMap() {
  auto g = std::make_shared<OccupancyGrid>(240, 160, 0.05, 0.0, 0.0, CellClass::Free);
  auto box = [&](double x0, double y0, double x1, double y1, CellClass c) {
    for (int iy = 0; iy < g->height(); ++iy)
      for (int ix = 0; ix < g->width(); ++ix) {
        double x, y;
        g->cellToWorld(ix, iy, x, y);
        if (x >= x0 && x <= x1 && y >= y0 && y <= y1) g->set(ix, iy, c);
      }
  };
  box(0, 0, 12, 0.1, CellClass::Occupied);
  box(0, 7.9, 12, 8, CellClass::Occupied);
  box(0, 0, 0.1, 8, CellClass::Occupied);
  box(11.9, 0, 12, 8, CellClass::Occupied);
  box(4, 0, 4.1, 5, CellClass::Occupied);
  box(8, 3, 8.1, 8, CellClass::Occupied);
  box(1.5, 5.5, 2.5, 6.0, CellClass::Occupied);
  box(6, 1, 6.4, 1.6, CellClass::Occupied);
  box(9.5, 1.0, 10.0, 1.2, CellClass::Occupied);
  box(5.0, 6.0, 6.5, 7.0, CellClass::SemiOccupied);  // a planter: not standable
  return g;
}

LaserScan2D simScan(const OccupancyGrid& g, const Pose2& T, std::mt19937_64& rng) {
  LaserScan2D s;
  s.angle_min_rad = -M_PI / 2;
  s.angle_increment_rad = M_PI / 180;
  std::normal_distribution<double> n(0, 0.01);
  // castRay stops at the near face of the first occupied cell; + half a cell puts the endpoint on
  // the cell centre line, as for maps rendered from scan endpoints (the distance field is to centres)
  for (int i = 0; i < 180; ++i)
    s.ranges.push_back(static_cast<float>(g.castRay(T.x, T.y, T.theta + s.angle(static_cast<std::size_t>(i)), 20.0, false) +
                                          0.5 * g.resolution() + n(rng)));
  return s;
}
}  // namespace

TEST(TwodAmcl, GlobalLocalizationConvergesOnSyntheticMapAndAvoidsSemiCells) {
  auto map = syntheticMap();
  AmclSettings s;
  s.global_particles = 20000;
  s.max_particles = 3000;
  s.update_min_d = 0.1;
  s.update_min_a_deg = 10;
  s.seed = 5;
  Amcl amcl(map, s);
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n01;
  // drive a loop through the first rooms
  std::vector<Pose2> path;
  for (int i = 0; i <= 40; ++i) path.push_back({1.0 + 0.06 * i, 1.0 + 0.08 * i, std::atan2(0.08, 0.06)});
  for (int i = 1; i <= 40; ++i) path.push_back({3.4 + 0.1 * i, 4.2 + 0.05 * i, std::atan2(0.05, 0.1)});
  Pose2 odom(10, -3, 2.0);  // odometry frame differs from the map frame
  Pose2 prev = path[0];
  double final_err = 1e9, final_yaw = 1e9;
  for (std::size_t k = 0; k < path.size(); ++k) {
    const Pose2 d = between(prev, path[k]);
    odom = odom * Pose2(d.x * (1 + 0.02 * n01(rng)), d.y + 0.005 * n01(rng), d.theta + 0.005 * n01(rng));
    prev = path[k];
    amcl.update(odom, simScan(*map, path[k], rng));
    for (const auto& p : amcl.particles())
      ASSERT_NE(map->classAt(p.pose.x, p.pose.y), CellClass::SemiOccupied) << "particle in a semi-occupied cell";
    const Pose2 e = between(path[k], amcl.estimate());
    final_err = std::hypot(e.x, e.y);
    final_yaw = std::abs(e.theta);
  }
  EXPECT_TRUE(amcl.converged());
  EXPECT_LT(final_err, 0.05);
  EXPECT_LT(final_yaw, 0.02);
  EXPECT_LE(static_cast<int>(amcl.particles().size()), s.max_particles);
  EXPECT_GE(static_cast<int>(amcl.particles().size()), s.min_particles);
  const auto C = amcl.covariance();
  EXPECT_GT(C(0, 0), 0.0);
  EXPECT_LT(C(0, 0) + C(1, 1), 0.3 * 0.3);
}

TEST(TwodAmcl, InitAndRecoveryNeverSampleSemiCells) {
  auto map = std::make_shared<OccupancyGrid>(100, 100, 0.05, 0, 0, CellClass::SemiOccupied);
  for (int iy = 40; iy < 60; ++iy)
    for (int ix = 40; ix < 60; ++ix) map->set(ix, iy, CellClass::Free);
  for (int ix = 0; ix < 100; ++ix) map->set(ix, 99, CellClass::Occupied);
  AmclSettings s;
  s.recovery_alpha_slow = 0.05;
  s.recovery_alpha_fast = 0.5;
  s.global_particles = 4000;
  s.update_min_d = 0.0;
  Amcl amcl(map, s);
  amcl.initGlobal();
  LaserScan2D scan;
  scan.ranges.assign(90, 3.f);
  std::mt19937_64 rng(1);
  Pose2 odom;
  for (int k = 0; k < 15; ++k) {
    odom = odom * Pose2(0.1, 0.0, 0.3);  // the motion model pushes particles towards the semi cells
    amcl.update(odom, scan);
    for (const auto& p : amcl.particles()) {
      ASSERT_NE(map->classAt(p.pose.x, p.pose.y), CellClass::SemiOccupied);
      ASSERT_EQ(map->classAt(p.pose.x, p.pose.y), CellClass::Free);
    }
  }
}

TEST(TwodAmcl, BeamAndLikelihoodModelsPreferTheTruePose) {
  auto map = syntheticMap();
  AmclSettings s;
  Amcl amcl(map, s);
  std::mt19937_64 rng(2);
  const Pose2 truth(2.0, 2.5, 0.4);
  const auto scan = simScan(*map, truth, rng);
  std::vector<Pose2> poses{truth, truth * Pose2(0.3, 0, 0), truth * Pose2(0, 0.3, 0), truth * Pose2(0, 0, 0.2)};
  for (auto m : {LaserModel::LikelihoodField, LaserModel::Beam}) {
    Backend used = Backend::Auto;
    const auto ll = amcl.logLikelihoods(poses, scan, m, Backend::Cpu, &used);
    EXPECT_EQ(used, Backend::Cpu);
    for (std::size_t i = 1; i < ll.size(); ++i) EXPECT_GT(ll[0], ll[i]) << "model " << static_cast<int>(m) << " pose " << i;
  }
  // an explicit CUDA request without a device is an error, not a silent CPU run
  if (!cudaStatus().available) {
    EXPECT_THROW(amcl.logLikelihoods(poses, scan, LaserModel::Beam, Backend::Cuda), BackendUnavailable);
  }
  EXPECT_THROW(amcl.logLikelihoods(poses, scan, LaserModel::Beam, Backend::Vulkan), BackendUnavailable);
}

TEST(TwodAmcl, SettingsYaml) {
  const auto dir = test::scratchDir("twod_amcl_cfg");
  std::ofstream(dir / "a.yaml") << "max_particles: 800\nlaser_model: beam\nalpha1: 0.1\n";
  const auto s = AmclSettings::fromYaml((dir / "a.yaml").string());
  EXPECT_EQ(s.max_particles, 800);
  EXPECT_EQ(s.laser_model, "beam");
  EXPECT_DOUBLE_EQ(s.alpha1, 0.1);
  std::ofstream(dir / "b.yaml") << "max_particle: 800\n";
  try {
    AmclSettings::fromYaml((dir / "b.yaml").string());
    ADD_FAILURE();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("max_particle"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("b.yaml"), std::string::npos);
  }
  std::ofstream(dir / "c.yaml") << "min_particles: 900\nmax_particles: 800\n";
  EXPECT_THROW(AmclSettings::fromYaml((dir / "c.yaml").string()), ConfigError);
  std::ofstream(dir / "d.yaml") << "alpha1: abc\n";
  EXPECT_THROW(AmclSettings::fromYaml((dir / "d.yaml").string()), ConfigError);
  // amcl --set global_particles=1000000000 was std::bad_alloc at the allocation
  AmclSettings big;
  big.global_particles = 1000000000;
  EXPECT_THROW(big.validate(), ConfigError);
  big = AmclSettings{};
  big.max_particles = kMaxAmclParticles + 1;
  EXPECT_THROW(big.validate(), ConfigError);
  // round trip of every field
  const auto r = AmclSettings::fromYamlText(s.toYaml(), "rt", AmclSettings{});
  EXPECT_EQ(r.toYaml(), s.toYaml());
}

TEST(TwodAmcl, RealAcesSliceFromUniformStart) {
  VDBLOC_REQUIRE_DATA("carmen2d/aces.clf.bz2");
  const auto D = test::dataDir() / "carmen2d";
  auto map = std::make_shared<const OccupancyGrid>(OccupancyGrid::load((D / "maps/aces-corrected.yaml").string()));
  const auto log = readCarmenLog((D / "aces.clf.bz2").string());
  const auto rel = readRelations((D / "aces.relations").string());
  AmclSettings s;  // defaults: global localization from a uniform start
  const auto res = runAmcl(map, log, s, nullptr, nullptr, 1500);
  ASSERT_EQ(res.trajectory.size(), 1500u);
  ASSERT_GE(res.converged_scan, 0) << "global localization did not converge";
  std::vector<Relation> post;
  for (const auto& r : rel)
    if (r.t_i >= res.converged_stamp && r.t_j <= res.trajectory.back().stamp) post.push_back(r);
  const auto e = scoreRelations(res.trajectory, post);
  ASSERT_GT(e.n, 100u);
  // measured 0.042 m / 0.29 deg on this slice (full log: docs/twod.md)
  EXPECT_LT(e.trans_mean_m, 0.08);
  EXPECT_LT(e.rot_mean_deg, 1.0);
  // absolute check against the corrected poses (same frame as the map)
  const auto cor = readCarmenLog((D / "corrected/aces-corrected.log.gz").string());
  const auto a = absoluteErrors(res.trajectory, cor, matchScansByRanges(log, cor), res.converged_scan);
  ASSERT_GT(a.n, 20u);
  EXPECT_LT(a.trans_mean_m, 0.1);
}

namespace {
// A 16 m x 6 m hall with a hedge (semi-occupied) along its middle; the hedge returns a beam with
// probability 0.5 (else the beam passes through to what lies behind).
struct HedgeWorld {
  std::shared_ptr<OccupancyGrid> map;
  std::shared_ptr<OccupancyGrid> solid;  // the hedge as occupied, for the simulator's first hit
};
HedgeWorld hedgeWorld() {
  HedgeWorld w;
  w.map = std::make_shared<OccupancyGrid>(320, 120, 0.05, 0.0, 0.0, CellClass::Free);
  auto box = [&](OccupancyGrid& g, double x0, double y0, double x1, double y1, CellClass c) {
    for (int iy = 0; iy < g.height(); ++iy)
      for (int ix = 0; ix < g.width(); ++ix) {
        double x, y;
        g.cellToWorld(ix, iy, x, y);
        if (x >= x0 && x <= x1 && y >= y0 && y <= y1) g.set(ix, iy, c);
      }
  };
  for (auto* g : {w.map.get()}) {
    box(*g, 0, 0, 16, 0.1, CellClass::Occupied);
    box(*g, 0, 5.9, 16, 6, CellClass::Occupied);
    box(*g, 0, 0, 0.1, 6, CellClass::Occupied);
    box(*g, 15.9, 0, 16, 6, CellClass::Occupied);
    box(*g, 3, 4.5, 3.5, 5.9, CellClass::Occupied);
    box(*g, 9, 0.1, 9.4, 1.0, CellClass::Occupied);
    box(*g, 12, 4.8, 12.6, 5.9, CellClass::Occupied);
    box(*g, 2, 2.9, 14, 3.3, CellClass::SemiOccupied);  // the hedge
  }
  w.solid = std::make_shared<OccupancyGrid>(*w.map);
  for (int iy = 0; iy < w.solid->height(); ++iy)
    for (int ix = 0; ix < w.solid->width(); ++ix)
      if (w.solid->at(ix, iy) == CellClass::SemiOccupied) w.solid->set(ix, iy, CellClass::Occupied);
  return w;
}
double runHedge(const HedgeWorld& w, double z_semi, double& max_err) {
  AmclSettings s;
  s.global_localization = false;
  s.init_x = 1.0;
  s.init_y = 1.5;
  s.init_theta = 0.0;
  s.z_semi = z_semi;
  s.update_min_d = 0.1;
  s.seed = 9;
  Amcl amcl(w.map, s);
  std::mt19937_64 rng(21);
  std::normal_distribution<double> n01;
  std::bernoulli_distribution returns(0.5);
  Pose2 odom, prev(1.0, 1.5, 0.0);
  double sum = 0;
  max_err = 0;
  int n = 0;
  for (int k = 0; k <= 120; ++k) {
    const Pose2 truth(1.0 + 0.1 * k, 1.5 + 0.6 * std::sin(0.05 * k), 0.03 * std::cos(0.05 * k));
    const Pose2 d = between(prev, truth);
    odom = odom * Pose2(d.x * (1 + 0.02 * n01(rng)), d.y + 0.005 * n01(rng), d.theta + 0.005 * n01(rng));
    prev = truth;
    LaserScan2D scan;
    scan.angle_min_rad = -M_PI / 2;
    scan.angle_increment_rad = M_PI / 180;
    for (int i = 0; i < 180; ++i) {
      const double a = truth.theta + scan.angle(static_cast<std::size_t>(i));
      CellClass hit;
      double r = w.solid->castRay(truth.x, truth.y, a, 20.0, true, hit);
      if (hit == CellClass::Occupied && w.map->classAt(truth.x + (r + 0.03) * std::cos(a), truth.y + (r + 0.03) * std::sin(a)) ==
                                            CellClass::SemiOccupied && !returns(rng))
        r = w.map->castRay(truth.x, truth.y, a, 20.0, false, hit);  // through the hedge
      scan.ranges.push_back(static_cast<float>(r + 0.025 + 0.01 * n01(rng)));
    }
    amcl.update(odom, scan);
    for (const auto& p : amcl.particles())
      if (w.map->classAt(p.pose.x, p.pose.y) == CellClass::SemiOccupied) ADD_FAILURE() << "particle in the hedge";
    if (k >= 20) {
      const Pose2 e = between(truth, amcl.estimate());
      sum += std::hypot(e.x, e.y);
      max_err = std::max(max_err, std::hypot(e.x, e.y));
      ++n;
    }
  }
  return sum / n;
}
}  // namespace

TEST(TwodAmcl, SemiOccupiedHedgeTracking) {
  const auto w = hedgeWorld();
  double max_semi, max_plain;
  const double e_semi = runHedge(w, 0.3, max_semi);   // hedge returns explained by the z_semi component
  const double e_plain = runHedge(w, 0.0, max_plain); // hedge returns scored as clutter (z_rand)
  std::printf("[ hedge ] mean error with semi model %.4f m (max %.3f), without %.4f m (max %.3f)\n", e_semi, max_semi,
              e_plain, max_plain);
  EXPECT_LT(e_semi, 0.05);
  EXPECT_LT(max_semi, 0.2);
}
