// Virtual scans from a map of the built-in simulated site agree with the simulator's exact scans.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "vdbloc/raycast/virtual_scanner.hpp"
#include "vdbloc/sim/scene.hpp"
#include "vdbloc/sim/sensors.hpp"
#include "vdbloc/sim/site.hpp"

using namespace vdbloc;

namespace {
// The map is a simulated TLS survey (noise-free, 5 stations, 0.5 deg steps, thinned to 5 cm) turned into a
// 10 cm level set; the reference is the simulator's exact ray cast of the same primitives.
// Differences come from the map, not the ray cast: surfaces seen by no survey station are missing,
// edges are rounded by the shell, thin parts (railings, shelves) are one voxel thick.
constexpr double kMinAgreeFraction = 0.90;  // simulator returns that the virtual scan also hits
constexpr float kMedianRangeErrM = 0.02f;   // |range_virtual - range_sim| over agreeing rays
constexpr float kP80RangeErrM = 0.10f;
}  // namespace

TEST(RaycastSim, VirtualScanMatchesSimulatorOnTheBuiltInSite) {
  const sim::Site site = sim::generateSite(7);
  const sim::Scene scene(site.primitives);
  ASSERT_FALSE(site.path.empty());
  ASSERT_FALSE(site.stations.empty());
  // pose on Spot's path, 0.6 m above the walkable surface, heading along the path
  const Eigen::Vector3d p0 = site.path[site.path.size() / 3], p1 = site.path[site.path.size() / 3 + 5];
  const double yaw = std::atan2(p1.y() - p0.y(), p1.x() - p0.x());
  const Pose3 T = poseFromXYZRPY(p0.x(), p0.y(), p0.z() + 0.6, 0, 0, yaw);
  // survey from the stations nearest the pose
  std::vector<Eigen::Vector3d> st = site.stations;
  std::sort(st.begin(), st.end(), [&](const auto& a, const auto& b) { return (a - p0).norm() < (b - p0).norm(); });
  st.resize(std::min<std::size_t>(st.size(), 5));
  sim::SurveySettings ss;
  ss.azimuth_step_deg = ss.elevation_step_deg = 0.5;
  ss.range_noise_sigma_m = 0.0;
  ss.max_range_m = 40.0;
  const PointCloud survey = sim::simulateSurvey(scene, st, ss, 1);
  ASSERT_GT(survey.size(), 50000u);
  LevelSetBuildSettings bs;
  bs.voxel_m = 0.1;
  const LevelSetMap map = LevelSetMap::build(survey, bs);

  SensorModel s = SensorModel::preset("vlp16");
  s.columns = 450;
  s.range_noise_sigma_m = 0.f;
  s.dropout_prob = 0.f;
  s.max_range_m = 30.f;
  sim::ScanSettings sc;
  const PointCloud ref = sim::simulateScan({&scene}, s, [&](double) { return T; }, 0.0, sc, 3);
  ASSERT_TRUE(ref.hasRing());
  VirtualScanner vs(map, s, Backend::Cpu);
  const ScanResult r = vs.cast(T);
  const float step = (s.azimuth_max_rad - s.azimuth_min_rad) / float(s.columns);
  std::vector<float> err;
  std::size_t agree = 0;
  for (std::size_t i = 0; i < ref.size(); ++i) {
    const Eigen::Vector3f q = ref.point(i);
    float az = std::atan2(q.y(), q.x()) - s.azimuth_min_rad;
    const float two_pi = float(2.0 * M_PI);
    az = std::fmod(std::fmod(az, two_pi) + two_pi, two_pi);
    const std::size_t col = std::size_t(std::lround(az / step)) % std::size_t(s.columns);
    const std::size_t ray = std::size_t(ref.ring[i]) * std::size_t(s.columns) + col;
    ASSERT_LT(ray, r.size());
    if (!r.hit[ray]) continue;
    ++agree;
    err.push_back(std::abs(r.range_m[ray] - q.norm()));
  }
  std::sort(err.begin(), err.end());
  const double frac = double(agree) / double(ref.size());
  const float med = err.empty() ? 1e9f : err[err.size() / 2], p80 = err.empty() ? 1e9f : err[err.size() * 8 / 10];
  std::printf("sim: %zu simulator returns, %.1f%% also hit, range error median %.4f p80 %.4f m (map %zu pts, %.2f m voxels)\n",
              ref.size(), 100.0 * frac, med, p80, map.points().size(), map.voxelSize());
  EXPECT_GE(frac, kMinAgreeFraction);
  EXPECT_LT(med, kMedianRangeErrM);
  EXPECT_LT(p80, kP80RangeErrM);
}
