// GPS particle filter: resampling, robust likelihood, shared path storage, simulated drive.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/fusion/gps_pf.hpp"

using namespace vdbloc;
using namespace vdbloc::gps;

TEST(FusionGpsPf, LowVarianceResampleIsSystematic) {
  // weights 0.5, 0.25, 0.25 with N = 4 and u = 0.1: targets 0.1, 0.35, 0.6, 0.85
  const auto idx = lowVarianceResample({2.0, 1.0, 1.0, 0.0}, 0.1);
  ASSERT_EQ(idx.size(), 4u);
  EXPECT_EQ(idx[0], 0u);
  EXPECT_EQ(idx[1], 0u);
  EXPECT_EQ(idx[2], 1u);
  EXPECT_EQ(idx[3], 2u);  // the zero-weight particle never survives
  EXPECT_THROW(lowVarianceResample({}, 0.1), InvalidInput);
  EXPECT_THROW(lowVarianceResample({0.0, 0.0}, 0.1), InvalidInput);
}

TEST(FusionGpsPf, HeavyTailKeepsOutlierFixesHarmless) {
  GpsPfSettings robust, gauss;
  gauss.gps_outlier_prob = 0.0;
  // Near the fix both agree closely; 40 m away the Gaussian likelihood ratio vs 5 m is astronomically
  // small (a multipath jump would wipe out the correct particles) while the mixture's is bounded.
  EXPECT_NEAR(gpsLogLikelihood(0.0, robust) - gpsLogLikelihood(0.0, gauss), std::log1p(-robust.gps_outlier_prob), 0.01);
  const double drop_gauss = gpsLogLikelihood(5.0, gauss) - gpsLogLikelihood(40.0, gauss);
  const double drop_robust = gpsLogLikelihood(5.0, robust) - gpsLogLikelihood(40.0, robust);
  EXPECT_GT(drop_gauss, 30.0);
  EXPECT_LT(drop_robust, 8.0);
  EXPECT_GT(drop_robust, 0.0);  // still monotone
}

TEST(FusionGpsPf, PathTreeCompactionDoesNotChangePaths) {
  GpsSimSettings sim;
  sim.duration_s = 120;
  sim.outages = 1;
  sim.jumps = 1;
  const GpsSimData d = simulateGpsDrive(sim);
  GpsPfSettings a, b;
  a.num_particles = b.num_particles = 100;
  a.compaction_interval = 1;        // compact every step
  b.compaction_interval = 1000000;  // never
  const auto ra = runGpsPfExperiment(d, a), rb = runGpsPfExperiment(d, b);
  ASSERT_EQ(ra.best_path.size(), d.stamps.size());
  ASSERT_EQ(rb.best_path.size(), d.stamps.size());
  for (std::size_t i = 0; i < ra.best_path.size(); ++i) {
    EXPECT_EQ(ra.best_path[i].x, rb.best_path[i].x);
    EXPECT_EQ(ra.best_path[i].y, rb.best_path[i].y);
  }
  EXPECT_LT(ra.stats.path_nodes, rb.stats.path_nodes);
  EXPECT_EQ(rb.stats.path_nodes, rb.stats.naive_path_nodes);
  EXPECT_GT(ra.stats.resamples, 0u);
}

TEST(FusionGpsPf, BeatsRawGpsAndOdometryOnSimulatedDrive) {
  GpsSimSettings sim;
  sim.duration_s = 400;
  sim.outages = 2;
  sim.jumps = 2;
  sim.seed = 3;
  GpsPfSettings pf;
  pf.num_particles = 200;
  const auto r = runGpsPfExperiment(sim, pf);
  EXPECT_GT(r.distance_m, 3000.0);
  // GPS is 5 m per axis (7 m 2D RMS) plus 35 m jumps; odometry drifts tens of metres.
  EXPECT_GT(r.raw_gps.rmse_m, 6.0);
  EXPECT_LT(r.pf_best_path.rmse_m, 0.5 * r.raw_gps.rmse_m);
  EXPECT_LT(r.pf_best_path.rmse_m, 0.2 * r.odometry_only.rmse_m);
  EXPECT_LT(r.pf_best_path.max_m, 15.0);  // the jumps did not drag the path off
  EXPECT_GT(r.pf_best_path.outage_rmse_m, 0.0);
  EXPECT_LT(r.pf_best_path.outage_rmse_m, 10.0);
  EXPECT_LT(r.pf_filtered.rmse_m, r.raw_gps.rmse_m);
}

TEST(FusionGpsPf, BadInputThrows) {
  GpsPfSettings s;
  s.num_particles = 0;
  EXPECT_THROW(GpsParticleFilter{s}, InvalidInput);
  s = GpsPfSettings{};
  s.gps_sigma_m = -1;
  EXPECT_THROW(GpsParticleFilter{s}, InvalidInput);
  s = GpsPfSettings{};
  s.num_particles = 2000000000;  // gpspf --particles 2000000000: std::bad_alloc before
  EXPECT_THROW(GpsParticleFilter{s}, InvalidInput);
  GpsParticleFilter f;
  EXPECT_THROW(f.predict(OdometryStep{0.1, 1.0, 0.0}), InvalidInput);
  EXPECT_THROW(f.update(GpsFix{0.0, 1.0, 1.0}), InvalidInput);
  EXPECT_THROW(f.initialize(Pose2D{std::nan(""), 0, 0}), InvalidInput);
  f.initialize(Pose2D{});
  EXPECT_THROW(f.predict(OdometryStep{0.1, std::nan(""), 0.0}), InvalidInput);
  EXPECT_THROW(f.predict(OdometryStep{0.1, -1.0, 0.0}), InvalidInput);
  EXPECT_THROW(f.update(GpsFix{0.0, std::nan(""), 1.0}), InvalidInput);
  GpsSimSettings sim;
  sim.dt_s = 0;
  EXPECT_THROW(simulateGpsDrive(sim), InvalidInput);
  sim = GpsSimSettings{};
  sim.duration_s = 1e12;  // was std::bad_alloc (vdbloc gpspf --duration 1e12)
  EXPECT_THROW(simulateGpsDrive(sim), InvalidInput);
}

TEST(FusionGpsPf, CliJson) {
  const std::string cmd = vdbloc::test::cliPath() + " gpspf --seed 4 --duration 120 --particles 100 --json > /dev/null";
  EXPECT_EQ(std::system(cmd.c_str()), 0);
  const std::string bad = vdbloc::test::cliPath() + " gpspf --particles 0 2> /dev/null";
  EXPECT_NE(std::system(bad.c_str()), 0);
}
