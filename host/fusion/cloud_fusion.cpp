#include "vdbloc/fusion/cloud_fusion.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <random>

#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/filters.hpp"
#include "vdbloc/core/transform.hpp"
#include "vdbloc/map/level_set_map.hpp"
#include "vdbloc/registration/distance_field.hpp"
#include "vdbloc/sensor/sensor_model.hpp"

namespace vdbloc {
namespace {
constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

/// Distance field of a level-set map, for the Direct registration method.
class LevelSetField final : public DistanceField {
public:
  explicit LevelSetField(LevelSetMap m) : map_(std::move(m)) {}
  bool sample(const Eigen::Vector3f& p, float& d, Eigen::Vector3f& g) const override {
    d = map_.sampleDistance(p, &g);
    return d < maxDistance();
  }
  float maxDistance() const override { return static_cast<float>(map_.bandWidth() + map_.halfThickness()); }

private:
  LevelSetMap map_;
};
}  // namespace

double castRectangles(const std::vector<PlaneRectangle>& scene, const Eigen::Vector3d& o, const Eigen::Vector3d& dir, double max_range) {
  double best = max_range;
  bool hit = false;
  for (const auto& r : scene) {
    const Eigen::Vector3d n = r.normal();
    const double den = n.dot(dir);
    if (std::abs(den) < 1e-12) continue;
    const double t = n.dot(r.center - o) / den;
    if (t <= 1e-6 || t >= best) continue;
    const Eigen::Vector3d q = o + t * dir - r.center;
    if (std::abs(q.dot(r.half_u)) > r.half_u.squaredNorm() || std::abs(q.dot(r.half_v)) > r.half_v.squaredNorm()) continue;
    best = t;
    hit = true;
  }
  return hit ? best : -1.0;
}

FusionSimResult simulateFusion(const SensorRig& rig, const FusionSimSettings& s) {
  if (!(s.duration_s > 0) || !(s.speed_mps >= 0) || s.camera_stride < 1 || !(s.lidar_resolution_deg > 0) || !(s.lidar_fov_deg > 0) ||
      !(s.camera_drop_prob >= 0 && s.camera_drop_prob < 1) || !(s.lidar_drop_prob >= 0 && s.lidar_drop_prob < 1))
    throw InvalidInput("FusionSimSettings: duration > 0, speed >= 0, stride >= 1, drop probabilities in [0, 1)");
  // fuse --gap 1e9 simulated 1e9 s of camera and lidar frames (ran past any timeout).
  if (!(s.duration_s <= kMaxFusionSimSeconds))
    throw InvalidInput("FusionSimSettings: duration_s " + std::to_string(s.duration_s) + " exceeds the limit of " +
                       std::to_string(kMaxFusionSimSeconds) + " s");
  const Pose3 T_bc = rig.T_base("camera"), T_bl = rig.T_base("lidar");
  const double cam_hz = rig.sensor("camera").rate_hz > 0 ? rig.sensor("camera").rate_hz : 30.0;
  const double lid_hz = rig.sensor("lidar").rate_hz > 0 ? rig.sensor("lidar").rate_hz : 40.0;
  FusionSimResult r;
  PlaneSceneSettings ps;
  makePlaneScene(ps, r.scene);
  std::mt19937_64 rng(s.seed);
  std::normal_distribution<double> n01(0, 1);
  std::uniform_real_distribution<double> u01(0, 1);
  auto poseAtTime = [&](double t) {
    // constant speed and turn rate: exact arc
    const double yaw = s.yaw_rate_rps * t;
    double dx, dy;
    if (std::abs(s.yaw_rate_rps) < 1e-12) {
      dx = s.speed_mps * t;
      dy = 0;
    } else {
      dx = s.speed_mps / s.yaw_rate_rps * std::sin(yaw);
      dy = s.speed_mps / s.yaw_rate_rps * (1 - std::cos(yaw));
    }
    return Pose3(s.T_world_base_start * poseFromXYZRPY(dx, dy, 0, 0, 0, yaw));
  };
  for (double t = -0.05; t <= s.duration_s + 0.05; t += 0.01) r.truth.push_back(StampedPose{t, poseAtTime(t)});
  std::vector<double> cam_t, lid_t;
  for (int k = 0; k / cam_hz <= s.duration_s + 1e-9; ++k) {
    const double t = k / cam_hz;
    if (u01(rng) >= s.camera_drop_prob) cam_t.push_back(t + s.camera_jitter_s * n01(rng));
    else ++r.camera_lost;
  }
  for (int k = 0; k / lid_hz <= s.duration_s + 1e-9; ++k) {
    const double t = k / lid_hz;
    if (u01(rng) >= s.lidar_drop_prob) lid_t.push_back(t + s.lidar_jitter_s * n01(rng));
    else ++r.lidar_lost;
  }
  std::sort(cam_t.begin(), cam_t.end());
  std::sort(lid_t.begin(), lid_t.end());
  const auto pairs = pairNearest(cam_t, lid_t, s.sync, &r.sync);
  const SensorModel kinect = SensorModel::preset("kinect");
  for (const auto& p : pairs) {
    FusedFrame f;
    f.stamp = cam_t[p.a];
    f.lidar_stamp = lid_t[p.b];
    f.T_world_base = poseAtTime(f.stamp);
    // depth camera at its stamp, Kinect noise sigma(z) = 0.0012 + 0.0019 (z - 0.4)^2 (Nguyen et al. 2012)
    const Pose3 T_wc = f.T_world_base * T_bc;
    PointCloud cam;
    for (int v = 0; v < kinect.height; v += s.camera_stride)
      for (int u = 0; u < kinect.width; u += s.camera_stride) {
        const Eigen::Vector3d ray = Eigen::Vector3d((u - kinect.cx) / kinect.fx, (v - kinect.cy) / kinect.fy, 1.0);
        const Eigen::Vector3d dw = (T_wc.linear() * ray).normalized();
        const double range = castRectangles(r.scene, T_wc.translation(), dw, 10.0);
        if (range < 0) continue;
        double z = range / ray.norm();
        z += (0.0012 + 0.0019 * (z - 0.4) * (z - 0.4)) * n01(rng);
        if (z < kinect.min_range_m || z > kinect.max_range_m) continue;
        cam.push_back((ray * z).cast<float>());
      }
    // 2D lidar at its own stamp, then moved to the base frame at the camera stamp
    const Pose3 T_wl = poseAtTime(f.lidar_stamp) * T_bl;
    PointCloud lid;
    const int beams = static_cast<int>(std::lround(s.lidar_fov_deg / s.lidar_resolution_deg)) + 1;
    for (int i = 0; i < beams; ++i) {
      const double a = (-0.5 * s.lidar_fov_deg + i * s.lidar_resolution_deg) * kDeg;
      const Eigen::Vector3d d(std::cos(a), std::sin(a), 0);
      const double range = castRectangles(r.scene, T_wl.translation(), T_wl.linear() * d, s.lidar_max_range_m);
      if (range < 0) continue;
      lid.push_back((d * (range + s.lidar_noise_m * n01(rng))).cast<float>());
    }
    f.camera_points = cam.size();
    f.lidar_points = lid.size();
    f.cloud = transformCloud(cam, T_bc);
    f.cloud.append(toBaseAt(lid, T_bl, r.truth, f.lidar_stamp, f.stamp));
    f.cloud.frame_id = rig.baseFrame();
    f.cloud.stamp = f.stamp;
    r.frames.push_back(std::move(f));
  }
  return r;
}

std::vector<MergeResult> mergeClouds(const PointCloud& reference, const PointCloud& source, const Pose3& guess,
                                     const MergeSettings& s, const Pose3* truth, MergeResult* baseline) {
  if (reference.empty() || source.empty()) throw InvalidInput("mergeClouds: empty cloud");
  if (!(s.voxel_m >= 0) || !(s.overlap_radius_m > 0)) throw InvalidInput("mergeClouds: voxel_m >= 0 and overlap_radius_m > 0");
  if (!(s.max_correspondence_m > 0) || !(s.ndt_resolution_m > 0) || s.max_iterations < 1)
    throw InvalidInput("mergeClouds: max_correspondence_m > 0, ndt_resolution_m > 0 and max_iterations >= 1");
  const PointCloud ref = s.voxel_m > 0 ? voxelDownsample(removeNonFinite(reference), s.voxel_m) : removeNonFinite(reference);
  const PointCloud src = s.voxel_m > 0 ? voxelDownsample(removeNonFinite(source), s.voxel_m) : removeNonFinite(source);
  if (ref.empty() || src.empty()) throw InvalidInput("mergeClouds: no finite point");
  CloudMetricsSettings ms;
  ms.overlap_radius_m = s.overlap_radius_m;
  auto score = [&](MergeResult& m, const Pose3& T) {
    const PointCloud aligned = transformCloud(src, T);
    m.metrics = compareClouds(ref, aligned, ms);
    if (truth) {
      const Pose3 E = truth->inverse() * T;
      m.translation_error_m = E.translation().norm();
      m.rotation_error_deg = rotationAngle(E) / kDeg;
    }
    m.merged = ref;
    m.merged.append(aligned);
  };
  if (baseline) {
    *baseline = MergeResult{};
    baseline->registration.T_target_source = guess;
    score(*baseline, guess);
  }
  std::vector<MergeResult> out;
  for (RegistrationMethod method : s.methods) {
    MergeResult m;
    m.method = method;
    RegistrationSettings rs;
    rs.method = method;
    rs.max_correspondence_distance_m = s.max_correspondence_m;
    rs.ndt_resolution_m = s.ndt_resolution_m;
    rs.max_iterations = s.max_iterations;
    rs.direct_max_distance_m = s.max_correspondence_m;
    const auto t0 = std::chrono::steady_clock::now();
    Registration reg(rs);
    if (method == RegistrationMethod::Direct) {
      LevelSetBuildSettings ls;
      ls.voxel_m = s.direct_voxel_m;
      ls.band_voxels = std::max(3, static_cast<int>(std::ceil(s.max_correspondence_m / s.direct_voxel_m)));
      reg.setTarget(std::make_shared<LevelSetField>(LevelSetMap::build(ref, ls)));
    } else {
      reg.setTarget(ref);
    }
    m.registration = reg.align(src, guess);
    m.milliseconds = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    score(m, m.registration.T_target_source);
    out.push_back(std::move(m));
  }
  return out;
}

}  // namespace vdbloc
