// Re-localization candidates (host/localization/search.hpp): terrain-following candidate heights
// on a room whose right half is a raised platform (a step the prediction's height does not know).
#include <gtest/gtest.h>

#include <random>

#include "localization/search.hpp"
#include "localization_scene.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/localization/localizer.hpp"
#include "vdbloc/map/level_set_map.hpp"
#include "vdbloc/raycast/virtual_scanner.hpp"

using namespace vdbloc;

namespace {

constexpr double kPlatform_m = 0.5;   ///< height of the platform (x > 12 m)
constexpr double kClearance_m = 0.7;  ///< sensor height above the ground
/// Level set at 0.1 m voxels: surface heights are good to about one voxel.
constexpr double kHeightTol_m = 0.1;

struct StepRoom {
  test::RoomScene scene;
  SensorModel sensor = SensorModel::preset("vlp16");
  std::shared_ptr<const LocalizationMap> map;
  StepRoom() {
    scene.solids = {
        {{12, 0, 0}, {24, 16, kPlatform_m}},  // the platform
        {{3, 3, 0}, {4, 5, 1.2}},
        {{8, 10, 0}, {8.6, 10.6, 4}},
        {{18, 11, kPlatform_m}, {21, 12.2, 2.0}},
        {{16, 3, kPlatform_m}, {16.6, 3.6, 4}},
        {{6, 13.5, 0}, {10, 16, 2.5}},
    };
    map = std::make_shared<LocalizationMap>(LocalizationMap::fromPoints(scene.mapCloud(0.1), true, 0.1));
  }
};

const StepRoom& room() {
  static const StepRoom r;
  return r;
}

}  // namespace

TEST(LocalizationSearch, GroundClearanceOnFloorAndPlatform) {
  const auto& r = room();
  VirtualScanner vs(*r.map->level_set, r.sensor, Backend::Cpu);
  const auto floor = search::groundClearance(vs, poseFromXYZRPY(8, 7, kClearance_m, 0, 0, 0));
  ASSERT_TRUE(floor.has_value());
  EXPECT_NEAR(*floor, kClearance_m, kHeightTol_m);
  const auto top = search::groundClearance(vs, poseFromXYZRPY(15, 7, kPlatform_m + kClearance_m, 0, 0, 0));
  ASSERT_TRUE(top.has_value());
  EXPECT_NEAR(*top, kClearance_m, kHeightTol_m);
  // Nothing below within the range: no clearance.
  EXPECT_FALSE(search::groundClearance(vs, poseFromXYZRPY(8, 7, kClearance_m, 0, 0, 0), 0.3).has_value());
}

TEST(LocalizationSearch, TerrainCandidatesFollowThePlatform) {
  const auto& r = room();
  VirtualScanner vs(*r.map->level_set, r.sensor, Backend::Cpu);
  // A grid around a centre on the floor next to the platform edge (x = 12), at floor height.
  search::GridSpec g;
  g.radius_m = 2.0;
  g.step_m = 0.5;
  g.yaw_range_rad = 0.2;
  g.yaw_step_rad = 0.1;
  const auto cands = search::gridCandidates({poseFromXYZRPY(12.25, 7, kClearance_m, 0, 0, 0)}, g);
  // Within ~0.3 m of the platform's edge the level set rounds the corner (0.1 m voxels): heights
  // there lie between floor and top, so only positions clear of the edge are checked.
  auto clear = [](const Pose3& c) { return std::abs(c.translation().x() - 12.0) > 0.4; };
  std::size_t over_platform = 0, floor = 0;
  for (const auto& c : cands)
    if (clear(c)) (c.translation().x() > 12.0 ? over_platform : floor) += 1;
  ASSERT_GT(over_platform, 0u);
  ASSERT_GT(floor, 0u);
  const auto extra = search::terrainCandidates(vs, cands, kClearance_m, 1.5);
  // The candidates over the platform come again, lifted by the step; the floor ones do not.
  std::size_t lifted = 0;
  for (const auto& e : extra) {
    if (!clear(e)) continue;
    EXPECT_GT(e.translation().x(), 12.0) << e.translation().transpose();
    EXPECT_NEAR(e.translation().z(), kPlatform_m + kClearance_m, kHeightTol_m) << e.translation().transpose();
    ++lifted;
  }
  EXPECT_EQ(lifted, over_platform);
}

TEST(LocalizationSearch, TerrainHeightScoresWhereThePredictedHeightDoesNot) {
  const auto& r = room();
  // The robot stands on the platform; a candidate at the right x/y but at the floor's height (what
  // a search around a prediction from the floor would try) agrees with far fewer rays than the
  // terrain-following one.
  const Pose3 truth = poseFromXYZRPY(14.5, 7.5, kPlatform_m + kClearance_m, 0, 0, 0.3);
  std::mt19937 rng(7);
  const PointCloud scan = r.scene.scan(r.sensor, truth, rng);
  Localizer loc(r.map, r.sensor);
  VirtualScanner vs(*r.map->level_set, r.sensor, Backend::Cpu);
  Pose3 low = truth;
  low.translation().z() = kClearance_m;
  const auto lifted = search::terrainCandidates(vs, {low}, kClearance_m, 1.5);
  ASSERT_EQ(lifted.size(), 1u);
  const auto s = loc.scoreCandidates(scan, {low, lifted[0]});
  EXPECT_GT(s[1], 0.6);
  EXPECT_LT(s[0], s[1] - 0.2);
}

TEST(LocalizationSearch, SlopeCandidatesLevelAPitchedGuessOnFlatGround) {
  const auto& r = room();
  VirtualScanner vs(*r.map->level_set, r.sensor, Backend::Cpu);
  constexpr double kDeg = M_PI / 180.0;
  // Flat floor and flat platform top: no slope.
  const auto p_floor = search::surfacePitch(vs, poseFromXYZRPY(7, 7, kClearance_m, 0, 0, 0.4), 1.5);
  ASSERT_TRUE(p_floor.has_value());
  EXPECT_NEAR(*p_floor, 0.0, 2 * kDeg);
  // Guesses pitched 30 deg (the pitch a prediction keeps from a staircase) over flat ground: each
  // gets a level twin at the clearance above the surface; level guesses get none.
  const std::vector<Pose3> pitched{poseFromXYZRPY(7, 7, kClearance_m, 0, -30 * kDeg, 0.4),
                                   poseFromXYZRPY(15, 8, kPlatform_m + kClearance_m, 0, 30 * kDeg, -1.0)};
  const auto level = search::slopeCandidates(vs, pitched, kClearance_m, 1.5, 0.0);
  ASSERT_EQ(level.size(), pitched.size());
  for (std::size_t i = 0; i < level.size(); ++i) {
    const auto a = poseToXYZRPY(level[i]), b = poseToXYZRPY(pitched[i]);
    EXPECT_NEAR(a[4], 0.0, 2 * kDeg) << i;                      // level
    EXPECT_NEAR(a[5], b[5], 1e-6) << i;                         // same heading
    EXPECT_NEAR(a[2], b[2], kHeightTol_m) << i;                 // clearance above the surface below
    EXPECT_NEAR((a.head<2>() - b.head<2>()).norm(), 0.0, 1e-9) << i;
  }
  const std::vector<Pose3> flat{poseFromXYZRPY(7, 7, kClearance_m, 0, 0, 0.4)};
  EXPECT_TRUE(search::slopeCandidates(vs, flat, kClearance_m, 1.5, 0.0).empty());
}

// global_search_step_m: 1e-6 (or a 1e-6 deg yaw step) asked for billions of candidates: std::bad_alloc;
// a huge radius overflowed the int grid steps and gave no candidates at all.
TEST(LocalizationSearch, CandidateCountIsBounded) {
  search::GridSpec g;
  g.step_m = 0.1;
  g.yaw_step_rad = 0.1;
  g.yaw_range_rad = M_PI;
  // 200 x 100 positions x 63 yaws = 1.26e6 > 1e6
  EXPECT_THROW(search::boxCandidates({0, 0, 0}, {20, 10, 0}, 1.0, g), InvalidInput);
  g.step_m = 1.0;
  EXPECT_EQ(search::boxCandidates({0, 0, 0}, {20, 10, 0}, 1.0, g).size(), 200u * 63u);
  search::GridSpec r;
  r.radius_m = 1e12;
  r.step_m = 1.0;
  EXPECT_THROW(search::gridCandidates({Pose3::Identity()}, r), InvalidInput);
}
