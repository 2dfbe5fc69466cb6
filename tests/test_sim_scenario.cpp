// Simulated sensors and the scenario folder: scan and survey points lie on the scene's surfaces,
// ground truth puts scans onto the map, the folder holds every file, generation is deterministic,
// and `vdbloc sim` behaves on the command line.
#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <unordered_map>

#include "test_support.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/io/trajectory_io.hpp"
#include "vdbloc/sim/scenario.hpp"

namespace fs = std::filesystem;
using namespace vdbloc;
using namespace vdbloc::sim;
using Eigen::Vector3d;

namespace {

/// Nearest-neighbour distance to a point set by a hash grid (cell >= the largest query radius).
class GridNN {
public:
  GridNN(const PointCloud& cloud, double cell) : cell_(cell) {
    for (std::size_t i = 0; i < cloud.size(); ++i) cells_[key(cloud.point(i).cast<double>())].push_back(cloud.point(i).cast<double>());
  }
  /// Distance to the nearest point within one cell (else `cell`).
  double nearest(const Vector3d& p) const {
    double best = cell_;
    const auto c = coords(p);
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -1; dz <= 1; ++dz) {
          const auto it = cells_.find(pack(c[0] + dx, c[1] + dy, c[2] + dz));
          if (it == cells_.end()) continue;
          for (const Vector3d& q : it->second) best = std::min(best, (q - p).norm());
        }
    return best;
  }

private:
  std::array<long, 3> coords(const Vector3d& p) const {
    return {static_cast<long>(std::floor(p.x() / cell_)), static_cast<long>(std::floor(p.y() / cell_)),
            static_cast<long>(std::floor(p.z() / cell_))};
  }
  static std::uint64_t pack(long x, long y, long z) {
    return (static_cast<std::uint64_t>(x + (1 << 20)) << 42) ^ (static_cast<std::uint64_t>(y + (1 << 20)) << 21) ^
           static_cast<std::uint64_t>(z + (1 << 20));
  }
  std::uint64_t key(const Vector3d& p) const {
    const auto c = coords(p);
    return pack(c[0], c[1], c[2]);
  }
  double cell_;
  std::unordered_map<std::uint64_t, std::vector<Vector3d>> cells_;
};

double quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1))];
}

/// A small scenario for tests: few scans, a coarse survey.
ScenarioSettings smallSettings(std::uint64_t seed) {
  ScenarioSettings s;
  s.seed = seed;
  s.scans = 6;
  s.stride = 10;  // one scan per second of walking
  s.survey.azimuth_step_deg = s.survey.elevation_step_deg = 1.0;
  s.survey.voxel_m = 0.1;
  return s;
}

std::string slurp(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

using vdbloc::test::CliRun;
using vdbloc::test::runCli;

/// One generated small dataset shared by the folder tests.
class SimDataset : public ::testing::Test {
protected:
  static void SetUpTestSuite() {
    dir_ = new fs::path(vdbloc::test::scratchDir("sim_dataset"));
    summary_ = new ScenarioSummary(generateScenario((*dir_ / "ds").string(), smallSettings(11)));
  }
  static void TearDownTestSuite() {
    fs::remove_all(*dir_);
    delete dir_;
    delete summary_;
  }
  static fs::path* dir_;
  static ScenarioSummary* summary_;
};
fs::path* SimDataset::dir_ = nullptr;
ScenarioSummary* SimDataset::summary_ = nullptr;

}  // namespace

TEST(SimSensors, ScanPointsLieOnSurfaces) {
  const Site site = generateSite(2);
  const Scene scene(site.primitives);
  const SpotMotion motion(site.path, SpotSettings{}, 2);
  for (const char* name : {"vlp16", "os0-128"}) {
    const SensorModel sensor = SensorModel::preset(name);
    auto pose = [&](double t) { return motion.T_world_lidar(t); };
    const double stamp = 12.0;  // on the stairs
    const PointCloud scan = simulateScan({&scene}, sensor, pose, stamp, ScanSettings{}, 99);
    ASSERT_GT(scan.size(), sensor.numRays() / 2) << name;
    ASSERT_EQ(scan.ring.size(), scan.size());
    ASSERT_EQ(scan.intensity.size(), scan.size());
    ASSERT_EQ(scan.time_offset.size(), scan.size());
    const Pose3 T = pose(stamp);
    std::vector<double> d;
    std::size_t prev_ring = 0;
    for (std::size_t i = 0; i < scan.size(); ++i) {
      const double r = scan.point(i).cast<double>().norm();
      ASSERT_GE(r, sensor.min_range_m - 1e-6);
      ASSERT_LE(r, sensor.max_range_m + 1e-6);
      ASSERT_GE(scan.ring[i], prev_ring);  // ray order: beam-major
      prev_ring = scan.ring[i];
      ASSERT_GE(scan.intensity[i], 0.f);
      ASSERT_LE(scan.intensity[i], 255.f);
      // the ring is the beam whose elevation matches the point's
      const double el = std::asin(scan.point(i).z() / r);
      if (i % 50 == 0) {
        EXPECT_NEAR(el, sensor.elevations_rad[scan.ring[i]], 0.02) << name;
      }
      d.push_back(scene.distance(T * scan.point(i).cast<double>()));
    }
    const double sigma = sensor.range_noise_sigma_m;
    EXPECT_LT(quantile(d, 0.5), 1.0 * sigma) << name;   // |N(0, s)| median is 0.67 s
    EXPECT_LT(quantile(d, 0.99), 3.5 * sigma) << name;  // (distance <= |range error|)
    // dropouts: about dropout_prob of the rays that hit are lost
    ScanSettings st;
    SensorModel nodrop = sensor;
    nodrop.dropout_prob = 0.f;
    nodrop.range_noise_sigma_m = 0.f;
    const PointCloud full = simulateScan({&scene}, nodrop, pose, stamp, st, 99);
    const double lost = 1.0 - static_cast<double>(scan.size()) / static_cast<double>(full.size());
    EXPECT_NEAR(lost, sensor.dropout_prob, 0.006) << name;
    // without noise the points are exactly on the surfaces
    double worst = 0;
    for (std::size_t i = 0; i < full.size(); i += 7) worst = std::max(worst, scene.distance(T * full.point(i).cast<double>()));
    EXPECT_LT(worst, 1e-4) << name;  // float storage of the points
  }
}

TEST(SimSensors, MotionDistortionAndDynamicObjects) {
  const Site site = generateSite(2);
  const Scene scene(site.primitives);
  const SpotMotion motion(site.path, SpotSettings{}, 2);
  auto pose = [&](double t) { return motion.T_world_lidar(t); };
  SensorModel sensor = SensorModel::preset("vlp16");
  sensor.range_noise_sigma_m = 0.f;
  sensor.dropout_prob = 0.f;
  ScanSettings st;
  st.motion_distortion = true;
  const double stamp = 4.0;  // walking at ~1 m/s
  const PointCloud scan = simulateScan({&scene}, sensor, pose, stamp, st, 5);
  double max_dt = 0, worst = 0, worst_el_fired = 0, worst_el_stamp = 0;
  for (std::size_t i = 0; i < scan.size(); ++i) {
    max_dt = std::max(max_dt, static_cast<double>(scan.time_offset[i]));
    // the reported point is in the sensor frame at the stamp: with the stamp pose it is the world hit
    const Vector3d w = pose(stamp) * scan.point(i).cast<double>();
    worst = std::max(worst, scene.distance(w));
    // seen from the pose at its firing time it lies exactly on its beam; from the stamp pose it does not
    const Vector3d fired = pose(stamp + scan.time_offset[i]).inverse() * w;
    const Vector3d at_stamp = scan.point(i).cast<double>();
    const double el = sensor.elevations_rad[scan.ring[i]];
    worst_el_fired = std::max(worst_el_fired, std::abs(std::asin(fired.z() / fired.norm()) - el));
    worst_el_stamp = std::max(worst_el_stamp, std::abs(std::asin(at_stamp.z() / at_stamp.norm()) - el));
  }
  EXPECT_GT(max_dt, 0.09);
  EXPECT_LT(max_dt, 0.1);
  EXPECT_LT(worst, 1e-4);
  EXPECT_LT(worst_el_fired, 1e-4);
  EXPECT_GT(worst_el_stamp, 1e-2);  // the sweep is distorted by the motion
  // with people in the scene, some rays hit them
  std::vector<Primitive> people;
  WalkingPerson p{Eigen::Vector2d(9.5, 8.0), Eigen::Vector2d(9.6, 8.0), 0.0, 0.1, 0.0};
  people = p.primitivesAt(0.0);
  const Scene dyn(people);
  const PointCloud with = simulateScan({&scene, &dyn}, sensor, pose, 1.0, ScanSettings{}, 5);
  std::size_t on_person = 0;
  for (std::size_t i = 0; i < with.size(); ++i)
    on_person += dyn.distance(pose(1.0) * with.point(i).cast<double>()) < 1e-3;
  EXPECT_GT(on_person, 20u);
}

TEST(SimSensors, SurveyPointsOnSurfacesAndThinned) {
  const Site site = generateSite(4);
  const Scene scene(site.primitives);
  SurveySettings s;
  s.azimuth_step_deg = s.elevation_step_deg = 1.0;
  const PointCloud st = simulateStation(scene, site.stations[0], s, 1);
  ASSERT_GT(st.size(), 30000u);
  std::vector<double> d;
  for (std::size_t i = 0; i < st.size(); i += 5) d.push_back(scene.distance(st.point(i).cast<double>()));
  EXPECT_LT(quantile(d, 0.5), s.range_noise_sigma_m);
  EXPECT_LT(quantile(d, 0.999), 4.5 * s.range_noise_sigma_m + 1e-5);
  // occlusion: nothing behind the first surface, every point is visible from the station
  for (std::size_t i = 0; i < st.size(); i += 97) {
    const Vector3d p = st.point(i).cast<double>();
    const Vector3d dir = (p - site.stations[0]).normalized();
    const double range = (p - site.stations[0]).norm();
    EXPECT_FALSE(scene.occluded(site.stations[0], dir, range - 0.02)) << "point " << i;
  }
  s.voxel_m = 0.2;
  const PointCloud merged = simulateSurvey(scene, {site.stations[0], site.stations[1]}, s, 1);
  EXPECT_GT(merged.size(), 1000u);
  EXPECT_LT(merged.size(), st.size());
  EXPECT_THROW(simulateSurvey(scene, {}, s, 1), InvalidInput);
  s.azimuth_step_deg = 0;
  EXPECT_THROW(simulateStation(scene, site.stations[0], s, 1), InvalidInput);
}

TEST_F(SimDataset, FolderHasEveryFile) {
  const fs::path ds = *dir_ / "ds";
  for (const char* f : {"map.pcd", "odometry.tum", "groundtruth.tum", "rig.yaml", "sensor.yaml", "scenario.yaml", "README.txt"})
    EXPECT_TRUE(fs::is_regular_file(ds / f)) << f;
  for (int k = 0; k < 6; ++k) {
    char name[32];
    std::snprintf(name, sizeof(name), "%06d.pcd", k);
    EXPECT_TRUE(fs::is_regular_file(ds / "scans" / name)) << name;
  }
  EXPECT_FALSE(fs::exists(ds / "scans" / "000006.pcd"));
  // no temporary folders left next to it
  for (const auto& e : fs::directory_iterator(*dir_)) EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos);
  // files read back with the project's readers
  const PointCloud map = readPointCloud((ds / "map.pcd").string());
  EXPECT_EQ(map.size(), summary_->map_points);
  EXPECT_TRUE(map.hasIntensity());
  const PointCloud scan = readPointCloud((ds / "scans" / "000003.pcd").string());
  EXPECT_TRUE(scan.hasIntensity() && scan.hasRing() && scan.hasTimeOffset());
  const Trajectory gt = readTrajectory((ds / "groundtruth.tum").string());
  const Trajectory od = readTrajectory((ds / "odometry.tum").string());
  ASSERT_EQ(gt.size(), 6u);
  ASSERT_EQ(od.size(), 6u);
  for (std::size_t k = 0; k < 6; ++k) {
    EXPECT_NEAR(gt[k].stamp, 1000.0 + static_cast<double>(k), 1e-9);
    EXPECT_EQ(gt[k].stamp, od[k].stamp);
  }
  EXPECT_TRUE(gt[0].T.isApprox(od[0].T, 1e-9));
  EXPECT_GT((gt[5].T.translation() - od[5].T.translation()).norm(), 1e-4);  // drifted
  // the sensor model round-trips through sensor.yaml, and rig.yaml carries it plus the extrinsic
  const SensorModel sm = SensorModel::fromYaml((ds / "sensor.yaml").string());
  EXPECT_EQ(sm.numRays(), SensorModel::preset("vlp16").numRays());
  const std::string rig = slurp(ds / "rig.yaml");
  EXPECT_NE(rig.find("T_base_lidar:"), std::string::npos);
  EXPECT_NE(rig.find("sensor:"), std::string::npos);
  EXPECT_NE(slurp(ds / "scenario.yaml").find("seed: 11"), std::string::npos);
}

TEST_F(SimDataset, GroundTruthPutsScansOnTheMap) {
  const fs::path ds = *dir_ / "ds";
  const PointCloud map = readPointCloud((ds / "map.pcd").string());
  const GridNN nn(map, 0.5);
  const Trajectory gt = readTrajectory((ds / "groundtruth.tum").string());
  for (std::size_t k : {0u, 5u}) {
    char name[32];
    std::snprintf(name, sizeof(name), "%06zu.pcd", k);
    const PointCloud scan = readPointCloud((ds / "scans" / name).string());
    std::vector<double> d, d_off;
    const Pose3 off = gt[k].T * Pose3(Eigen::Translation3d(0.3, -0.2, 0.0));
    for (std::size_t i = 0; i < scan.size(); i += 3) {
      const Vector3d p = scan.point(i).cast<double>();
      if (p.norm() > 15.0) continue;  // the coarse test survey is sparse far away
      d.push_back(nn.nearest(gt[k].T * p));
      d_off.push_back(nn.nearest(off * p));
    }
    ASSERT_GT(d.size(), 1000u);
    // the test map is thinned to 0.1 m: nearest map points lie within about half a voxel diagonal
    EXPECT_LT(quantile(d, 0.5), 0.06) << "scan " << k;
    EXPECT_LT(quantile(d, 0.9), 0.12) << "scan " << k;
    EXPECT_GT(quantile(d_off, 0.5), 1.5 * quantile(d, 0.5) + 0.02) << "a wrong pose must not fit as well";
  }
}

TEST(SimScenario, DeterministicAndSeedDependent) {
  const fs::path dir = vdbloc::test::scratchDir("sim_det");
  ScenarioSettings s = smallSettings(21);
  s.scans = 2;
  s.survey.azimuth_step_deg = s.survey.elevation_step_deg = 2.0;
  s.changes = true;  // the changed scene must be deterministic too
  generateScenario((dir / "a").string(), s);
  generateScenario((dir / "b").string(), s);
  s.seed = 22;
  generateScenario((dir / "c").string(), s);
  for (const char* f : {"map.pcd", "scans/000000.pcd", "scans/000001.pcd", "odometry.tum", "groundtruth.tum", "rig.yaml", "scenario.yaml"}) {
    EXPECT_EQ(slurp(dir / "a" / f), slurp(dir / "b" / f)) << f;
  }
  EXPECT_NE(slurp(dir / "a" / "map.pcd"), slurp(dir / "c" / "map.pcd"));
  EXPECT_NE(slurp(dir / "a" / "scans/000001.pcd"), slurp(dir / "c" / "scans/000001.pcd"));
  // an existing folder is refused unless overwrite, and replaced whole with it
  EXPECT_THROW(generateScenario((dir / "a").string(), s), IoError);
  s.overwrite = true;
  s.scans = 1;
  generateScenario((dir / "a").string(), s);
  EXPECT_FALSE(fs::exists(dir / "a" / "scans" / "000001.pcd"));
  // too many scans: an error before anything is written, and no folder appears
  s.scans = 1000000;
  EXPECT_THROW(generateScenario((dir / "d").string(), s), InvalidInput);
  EXPECT_FALSE(fs::exists(dir / "d"));
  for (const auto& e : fs::directory_iterator(dir)) EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos);
  s.scans = 1;
  s.sensor = "kinect";
  EXPECT_THROW(generateScenario((dir / "e").string(), s), InvalidInput);
  fs::remove_all(dir);
}

TEST(SimScenario, ChangesMoveBoxesButNotTheMap) {
  const Site site = generateSite(8);
  ScenarioSettings s;
  s.seed = 8;
  s.changes = true;
  const auto changed = sceneAtScanTime(site, s, 3.0);
  std::size_t moved = 0, people = 0;
  for (const auto& p : changed) people += p.surface == SurfaceClass::Person;
  for (const MovableBox& m : site.movable) {
    bool same = false;
    for (const auto& p : changed) same |= (p.center - site.primitives[m.primitive].center).norm() < 1e-9;
    moved += !same;
  }
  EXPECT_GT(moved, site.movable.size() / 2);
  EXPECT_GT(people, 0u);
  s.changes = false;
  EXPECT_EQ(sceneAtScanTime(site, s, 3.0).size(), site.primitives.size());
}

TEST(SimCli, HelpErrorsAndJson) {
  const fs::path dir = vdbloc::test::scratchDir("sim_cli");
  CliRun r = runCli("sim --help", dir);
  EXPECT_EQ(r.rc, 0);
  EXPECT_NE(r.out.find("--scans"), std::string::npos);
  EXPECT_NE(r.out.find("--sensor"), std::string::npos);
  // bad input: one line on stderr, exit 1
  for (const std::string& bad : {std::string("sim --out ") + (dir / "x").string() + " --sensor nosuch",
                                 std::string("sim --out ") + (dir / "x").string() + " --scans 99999999",
                                 std::string("sim --out ") + (dir / "x").string() + " --scans -3",
                                 // were silently replaced by the defaults
                                 std::string("sim --out ") + (dir / "x").string() + " --scans 2 --map-voxel -1",
                                 std::string("sim --out ") + (dir / "x").string() + " --scans 2 --survey-step nan"}) {
    r = runCli(bad + " --no-progress", dir);
    EXPECT_NE(r.rc, 0) << bad;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << bad << ": " << r.err;
    EXPECT_FALSE(fs::exists(dir / "x")) << bad;
  }
  r = runCli("sim --out " + (dir / "ok").string() + " --scans 2 --survey-step 2 --map-voxel 0.2 --json --no-progress", dir);
  ASSERT_EQ(r.rc, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["scans"].get<int>(), 2);
  EXPECT_GT(j["map_points"].get<int>(), 1000);
  EXPECT_TRUE(fs::exists(dir / "ok" / "scans" / "000001.pcd"));
  // existing folder without --force
  r = runCli("sim --out " + (dir / "ok").string() + " --scans 2 --no-progress", dir);
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.err.find("--force"), std::string::npos);
  // --config with a dataset's scenario.yaml regenerates the same data
  r = runCli("sim --config " + (dir / "ok" / "scenario.yaml").string() + " --out " + (dir / "again").string() + " --no-progress", dir);
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_EQ(slurp(dir / "ok" / "map.pcd"), slurp(dir / "again" / "map.pcd"));
  EXPECT_EQ(slurp(dir / "ok" / "scans" / "000001.pcd"), slurp(dir / "again" / "scans" / "000001.pcd"));
  EXPECT_EQ(slurp(dir / "ok" / "groundtruth.tum"), slurp(dir / "again" / "groundtruth.tum"));
  fs::remove_all(dir);
}

TEST_F(SimDataset, ScenarioYamlRoundTrips) {
  const fs::path ds = *dir_ / "ds";
  const ScenarioSettings want = smallSettings(11);
  const ScenarioSettings got = loadScenarioSettings((ds / "scenario.yaml").string());
  EXPECT_EQ(got.seed, want.seed);
  EXPECT_EQ(got.scans, want.scans);
  EXPECT_EQ(got.stride, want.stride);
  EXPECT_EQ(got.sensor, want.sensor);
  EXPECT_EQ(got.survey.voxel_m, want.survey.voxel_m);
  EXPECT_EQ(got.survey.azimuth_step_deg, want.survey.azimuth_step_deg);
  EXPECT_EQ(got.site.stair_steps, want.site.stair_steps);
  EXPECT_NEAR(got.odometry.yaw_drift_deg_per_m, want.odometry.yaw_drift_deg_per_m, 1e-12);
  EXPECT_TRUE(got.spot.T_base_lidar.isApprox(want.spot.T_base_lidar, 1e-9));
  // unknown keys and bad values are errors naming the file and the key
  const fs::path bad = *dir_ / "bad.yaml";
  std::ofstream(bad) << "seed: 3\nsurvey:\n  voxel_mm: 5\n";
  try {
    loadScenarioSettings(bad.string());
    FAIL() << "unknown key accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("survey.voxel_mm"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(bad.string()), std::string::npos) << e.what();
  }
  std::ofstream(bad) << "scans: many\n";
  EXPECT_THROW(loadScenarioSettings(bad.string()), ConfigError);
  EXPECT_THROW(loadScenarioSettings((*dir_ / "missing.yaml").string()), ConfigError);
}

TEST(SimScenario, ChangedScansDisagreeWithTheMapScene) {
  // Points of a scan taken in the changed scene that lie far (> 0.15 m, 10 sigma) from every
  // map-time surface: none without changes, a visible share with them (moved boxes, people).
  const Site site = generateSite(9);
  const Scene map_scene(site.primitives);
  const SpotMotion motion(site.path, SpotSettings{}, 9);
  auto pose = [&](double t) { return motion.T_world_lidar(t); };
  const SensorModel sensor = SensorModel::preset("vlp16");
  ScenarioSettings s;
  s.seed = 9;
  auto farShare = [&](bool changes, double t) {
    s.changes = changes;
    const Scene now(sceneAtScanTime(site, s, t));
    const PointCloud scan = simulateScan({&now}, sensor, pose, t, ScanSettings{}, 3);
    std::size_t far = 0;
    for (std::size_t i = 0; i < scan.size(); ++i) far += map_scene.distance(pose(t) * scan.point(i).cast<double>()) > 0.15;
    return static_cast<double>(far) / static_cast<double>(scan.size());
  };
  for (double t : {1.0, 4.0}) {
    EXPECT_LT(farShare(false, t), 1e-4) << t;
    EXPECT_GT(farShare(true, t), 0.005) << t;  // seed 9: 3.9 % at 1 s, 1.3 % at 4 s
  }
}
