// KNN scan-matching localization: room experiment accuracy floor, stages, reference I/O.
#include <gtest/gtest.h>

#include <fstream>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/twod/knn.hpp"

using namespace vdbloc;
using namespace vdbloc::twod;

TEST(TwodKnn, SimulatorHitsTheRoomWalls) {
  const auto w = World2::knnRoom();
  EXPECT_NEAR(w.cast(6.0, 2.0, M_PI / 2), 2.0, 1e-9);      // no furniture above (6, 2)
  EXPECT_NEAR(w.cast(6.0, 2.0, 0.0), 6.0, 1e-9);           // far wall at x = 12
  EXPECT_NEAR(w.cast(3.0, 2.0, -M_PI / 2), 1.4, 1e-9);     // desk top at y = 0.6
  auto s = SensorModel::preset("rplidar");
  std::mt19937_64 rng(1);
  const auto scan = simulateScan(w, Pose2(6.0, 2.0, 0.0), s, ScanNoise{}, rng);
  ASSERT_EQ(scan.ranges.size(), 360u);
  int valid = 0;
  for (float r : scan.ranges) valid += std::isfinite(r);
  EXPECT_GT(valid, 250);   // beams beyond 6 m (towards the room ends) and dropouts are invalid
  EXPECT_LT(valid, 360);
}

TEST(TwodKnn, RoomExperimentAccuracyFloor) {
  KnnRoomSetup su;
  su.reference_scans = 10;
  su.reference_tests = 3;
  su.nonref_tests = 4;
  su.seed = 3;
  const auto ex = runKnnRoomExperiment(su, KnnSettings{}, SensorModel::preset("rplidar"), ScanNoise{});
  ASSERT_EQ(ex.localizer.nodes().size(), 10u);
  ASSERT_EQ(ex.rows.size(), 9u);  // 3 sets x 3 metrics
  for (const auto& r : ex.rows) {
    SCOPED_TRACE(r.set + " / " + r.metric);
    if (r.set == "reference") {
      EXPECT_EQ(r.classification, 1.0);
      EXPECT_GE(r.within_refined[1], 0.99);  // within 2 cm
    } else if (r.set == "non-reference near") {
      EXPECT_EQ(r.classification, 1.0);
      EXPECT_GE(r.within_refined[3], 0.99);  // within 4 cm: the target (seed 93 %)
      EXPECT_GE(r.within_original[5], 0.9);  // original stage 4 within 10 cm
    } else {
      // anywhere between the nodes: measured 99.5 % (Euclidean) within 4 cm with 20 samples/node
      if (r.metric != "mahalanobis") {
        EXPECT_GE(r.within_refined[3], 0.9);
      }
      EXPECT_GE(r.classification, 0.6);
    }
  }
}

TEST(TwodKnn, RotationSearchRecoversHeading) {
  const auto w = World2::knnRoom();
  auto s = SensorModel::preset("rplidar");
  std::mt19937_64 rng(5);
  KnnLocalizer loc;
  for (int k = 0; k < 4; ++k) {
    std::vector<RangeScan> refs;
    for (int i = 0; i < 5; ++i) refs.push_back(simulateScan(w, Pose2(3.0 + 2.0 * k, 2.0, 0.0), s, ScanNoise{}, rng));
    loc.addNode(KnnLocalizer::buildNode(Pose2(3.0 + 2.0 * k, 2.0, 0.0), refs));
  }
  const Pose2 truth(5.02, 1.97, 0.5);  // 28.6 deg: needs the rotation search
  const auto scan = simulateScan(w, truth, s, ScanNoise{}, rng);
  const auto r = loc.localize(scan, KnnMetric::Euclidean);
  EXPECT_EQ(r.node, 1);
  EXPECT_NEAR(r.rotation_rad, 0.5, 2.0 * M_PI / 180.0);
  EXPECT_NEAR(r.pose_refined.x, truth.x, 0.02);
  EXPECT_NEAR(r.pose_refined.y, truth.y, 0.02);
  EXPECT_NEAR(r.pose_refined.theta, truth.theta, 0.01);
  EXPECT_GT(r.icp_fitness, 0.8);
  // reference I/O round trip
  const auto dir = test::scratchDir("twod_knn");
  loc.save((dir / "ref.json").string());
  const auto l2 = KnnLocalizer::load((dir / "ref.json").string());
  ASSERT_EQ(l2.nodes().size(), 4u);
  const auto r2 = l2.localize(scan, KnnMetric::Mahalanobis);
  EXPECT_EQ(r2.node, 1);
  std::ofstream(dir / "bad.json") << "{\"format\": \"something\"}";
  EXPECT_THROW(KnnLocalizer::load((dir / "bad.json").string()), IoError);
  std::ofstream(dir / "bad2.json") << "{not json";
  EXPECT_THROW(KnnLocalizer::load((dir / "bad2.json").string()), IoError);
}

TEST(TwodKnn, BadInput) {
  EXPECT_THROW(KnnLocalizer::buildNode(Pose2(), {}), InvalidInput);
  RangeScan a, b;
  a.ranges.assign(10, 1.f);
  b.ranges.assign(12, 1.f);
  EXPECT_THROW(KnnLocalizer::buildNode(Pose2(), {a, b}), InvalidInput);
  KnnLocalizer empty;
  EXPECT_THROW(empty.localize(a, KnnMetric::Euclidean), InvalidInput);
  EXPECT_THROW(knnMetricFromString("cosine"), InvalidInput);
  // knn room with nonsense counts or noise (exited 0, or ran for hours with --nodes 100000)
  const SensorModel rp = SensorModel::preset("rplidar");
  KnnRoomSetup small;
  small.nodes = 2;
  small.reference_scans = small.reference_tests = small.nonref_tests = 1;
  KnnRoomSetup room = small;
  room.nodes = 13;  // 12 m of centre line: the last node would stand in the end wall
  EXPECT_THROW(runKnnRoomExperiment(room, KnnSettings{}, rp, ScanNoise{}), InvalidInput);
  room = small;
  room.nonref_tests = -1;
  EXPECT_THROW(runKnnRoomExperiment(room, KnnSettings{}, rp, ScanNoise{}), InvalidInput);
  for (double sr : {-1.0, std::nan("")}) {
    ScanNoise nz;
    nz.sigma_rel = sr;
    EXPECT_THROW(runKnnRoomExperiment(small, KnnSettings{}, rp, nz), InvalidInput) << sr;
  }
  EXPECT_NO_THROW(runKnnRoomExperiment(small, KnnSettings{}, rp, ScanNoise{}));
  // knn log with a nonsense --spacing / --max-range / --max-samples (exited 0 before)
  CarmenLog log;
  log.path = "tiny.log";
  LaserScan2D s;
  s.ranges.assign(180, 2.f);
  s.has_pose = true;
  log.scans = {s, s};
  log.scans[1].laser_pose.x = 0.3;
  for (double spacing : {0.0, -1.0, std::nan("")}) {
    KnnLogSetup su;
    su.spacing_m = spacing;
    EXPECT_THROW(runKnnLogExperiment(log, su, KnnSettings{}), InvalidInput) << spacing;
  }
  KnnLogSetup su;
  su.max_samples = -1;
  EXPECT_THROW(runKnnLogExperiment(log, su, KnnSettings{}), InvalidInput);
  for (double r : {0.0, -5.0, std::nan("")}) {
    KnnSettings st;
    st.max_range_m = r;
    EXPECT_THROW(runKnnLogExperiment(log, KnnLogSetup{}, st), InvalidInput) << r;
  }
}
