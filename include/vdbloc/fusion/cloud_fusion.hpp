/// @file cloud_fusion.hpp
/// @brief Lidar + depth-camera fusion: fused clouds in base_link from a sensor rig and synchronised
/// streams, and registration-based merging of two clouds with each method of the registration
/// module, scored by overlap ratio and mean deviation (vdbloc/eval/cloud_metrics.hpp).
///
/// A simulator renders a 40 Hz 2D lidar (UTM-30LX-like) and a 30 Hz depth camera (Kinect-like,
/// range-dependent noise) on the rig of SensorRig::exampleRobot() driving through the synthetic
/// building of makePlaneScene(), with time-stamp jitter and dropped frames.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "vdbloc/core/point_cloud.hpp"
#include "vdbloc/core/pose.hpp"
#include "vdbloc/eval/cloud_metrics.hpp"
#include "vdbloc/fusion/depth_camera.hpp"
#include "vdbloc/fusion/sensor_rig.hpp"
#include "vdbloc/fusion/time_sync.hpp"
#include "vdbloc/mapping/hough_planes.hpp"
#include "vdbloc/registration/registration.hpp"

namespace vdbloc {

/// Range along a unit ray to the nearest rectangle, or a negative value for no hit within max_range.
double castRectangles(const std::vector<PlaneRectangle>& scene, const Eigen::Vector3d& origin, const Eigen::Vector3d& dir,
                      double max_range);

/// Settings of simulateFusion().
struct FusionSimSettings {
  double duration_s = 3.0;            ///< drive length [s]
  double speed_mps = 0.4;             ///< forward speed [m/s]
  double yaw_rate_rps = 0.25;         ///< turn rate [rad/s]
  Pose3 T_world_base_start = poseFromXYZRPY(9.5, 5.8, 0.0, 0.0, 0.0, 0.5);  ///< start: facing the corner (12, 8) of room A
  double camera_jitter_s = 0.002;     ///< stamp jitter (sigma) [s]
  double lidar_jitter_s = 0.001;      ///< [s]
  double camera_drop_prob = 0.05;     ///< frames lost
  double lidar_drop_prob = 0.03;
  int camera_stride = 4;              ///< pixel stride of the rendered depth image (640x480 / stride^2 rays)
  double lidar_noise_m = 0.01;        ///< lidar range noise (sigma) [m]
  double lidar_fov_deg = 270.0;       ///< lidar field of view
  double lidar_resolution_deg = 0.25; ///< lidar angular step
  double lidar_max_range_m = 30.0;
  SyncSettings sync;                  ///< camera (a) to lidar (b) pairing
  std::uint64_t seed = 1;
};

/// One synchronised, fused frame.
struct FusedFrame {
  double stamp = 0.0;                    ///< camera stamp [s] = the time the fused cloud refers to
  double lidar_stamp = 0.0;              ///< paired lidar stamp [s]
  PointCloud cloud;                      ///< camera + lidar points in base_link at `stamp`
  std::size_t camera_points = 0, lidar_points = 0;
  Pose3 T_world_base = Pose3::Identity();///< true pose at `stamp`
};

/// Output of simulateFusion().
struct FusionSimResult {
  std::vector<FusedFrame> frames;
  SyncStats sync;
  std::size_t camera_lost = 0;  ///< frames lost by the camera itself (drop probability)
  std::size_t lidar_lost = 0;   ///< scans lost by the lidar itself
  std::vector<PlaneRectangle> scene;
  Trajectory truth;  ///< T_world_base at 100 Hz (used for the motion compensation)
};

/// Longest FusionSimSettings::duration_s simulateFusion() accepts [s].
constexpr double kMaxFusionSimSeconds = 600.0;

/// Simulates the rig's two streams, pairs them and fuses each pair into base_link.
/// Throws InvalidInput for bad settings (duration beyond kMaxFusionSimSeconds included) or a rig
/// without sensors named "camera" and "lidar".
FusionSimResult simulateFusion(const SensorRig& rig, const FusionSimSettings& settings = {});

/// Settings of mergeClouds().
struct MergeSettings {
  std::vector<RegistrationMethod> methods{RegistrationMethod::Icp, RegistrationMethod::IcpPlane, RegistrationMethod::Gicp,
                                          RegistrationMethod::Ndt, RegistrationMethod::Direct};
  double voxel_m = 0.05;            ///< both clouds are voxel-downsampled before registration and scoring
  double overlap_radius_m = 0.1;    ///< radius of the overlap ratio
  double max_correspondence_m = 0.5;///< ICP/GICP correspondence distance
  double ndt_resolution_m = 0.5;    ///< NDT voxel
  double direct_voxel_m = 0.05;     ///< level-set voxel of the Direct method's distance field
  int max_iterations = 64;
};

/// One method's outcome.
struct MergeResult {
  RegistrationMethod method = RegistrationMethod::Icp;
  RegistrationResult registration;
  CloudMetrics metrics;                    ///< reference vs aligned source
  double translation_error_m = -1.0;       ///< against the true pose when given (else -1)
  double rotation_error_deg = -1.0;
  double milliseconds = 0.0;               ///< target build + alignment
  PointCloud merged;                       ///< reference + aligned source (voxel-downsampled)
};

/// Registers `source` onto `reference` from `T_reference_source_guess` with each method and scores
/// the overlap of the aligned source against the reference. `truth` (optional) gives pose errors.
/// Also returns the unregistered guess as a baseline (method field = the first method, registration
/// iterations = 0) when `include_guess` is set.
std::vector<MergeResult> mergeClouds(const PointCloud& reference, const PointCloud& source,
                                     const Pose3& T_reference_source_guess, const MergeSettings& settings = {},
                                     const Pose3* truth = nullptr, MergeResult* guess_baseline = nullptr);

}  // namespace vdbloc
