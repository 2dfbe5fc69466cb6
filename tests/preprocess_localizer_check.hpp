// The localizer's step 2 (scan preprocessing) against the CPU reference, shared by
// tests/test_preprocess.cpp (backend cpu) and tests/gpu/test_preprocess_cuda.cpp (backend cuda).
#pragma once

#include <gtest/gtest.h>

#include <memory>
#include <random>
#include <string>

#include "localization_scene.hpp"
#include "preprocess_clouds.hpp"
#include "vdbloc/localization/localizer.hpp"

namespace vdbloc::test {

/// Tracks `scans` simulated scans of `sensor` along the room path with the localizer on `backend`
/// (scanner and registration): per scan, the preprocessed point count equals
/// referencePreprocess's, the step is Ok and the pose within 5 cm of the ground truth.
inline void expectLocalizerStepMatchesReference(const std::string& sensor_name, Backend backend, int scans) {
  RoomScene scene;
  const SensorModel sensor = SensorModel::preset(sensor_name);
  auto map = std::make_shared<LocalizationMap>(LocalizationMap::fromPoints(scene.mapCloud(0.1), true, 0.1));
  LocalizerConfig cfg;
  cfg.backend = backend;
  cfg.registration.backend = backend;
  Localizer loc(map, sensor, cfg);
  std::mt19937 rng(4);
  loc.setInitialPose(roomPath(0.0));
  for (int k = 0; k < scans; ++k) {
    const Pose3 gt = roomPath(0.1 * k / (scans - 1));
    PointCloud scan = scene.scan(sensor, gt, rng, 0.01, 1);
    scan.stamp = 0.1 * k;
    const auto r = loc.process(scan, gt);
    EXPECT_EQ(r.scan_points, referencePreprocess(scan, cfg.scan_min_range_m, cfg.scan_max_range_m, cfg.scan_voxel_m).size())
        << "scan " << k;
    EXPECT_EQ(r.status, LocalizationStatus::Ok) << "scan " << k;
    EXPECT_LT((r.T_world_lidar.translation() - gt.translation()).norm(), 0.05) << "scan " << k;
  }
}

}  // namespace vdbloc::test
