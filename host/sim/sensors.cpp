#include "vdbloc/sim/sensors.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <cmath>

#include "random.hpp"
#include "voxel_thin.hpp"
#include "vdbloc/core/errors.hpp"

namespace vdbloc::sim {

namespace {
constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

void checkSurvey(const SurveySettings& s) {
  if (!(s.azimuth_step_deg >= 0.01 && s.azimuth_step_deg <= 10) || !(s.elevation_step_deg >= 0.01 && s.elevation_step_deg <= 10))
    throw InvalidInput("survey: angular steps must be in [0.01, 10] deg");
  if (!(s.elevation_min_deg >= -90 && s.elevation_max_deg <= 90 && s.elevation_min_deg < s.elevation_max_deg))
    throw InvalidInput("survey: need -90 <= elevation_min_deg < elevation_max_deg <= 90");
  if (!(s.min_range_m >= 0 && s.max_range_m > s.min_range_m && std::isfinite(s.max_range_m)))
    throw InvalidInput("survey: need 0 <= min_range_m < max_range_m (finite)");
  if (!(s.range_noise_sigma_m >= 0 && s.range_noise_sigma_m < 0.1)) throw InvalidInput("survey: range_noise_sigma_m in [0, 0.1)");
  if (!(s.voxel_m >= 0.0 && s.voxel_m <= 1.0)) throw InvalidInput("survey: voxel_m in [0, 1] (0 = no thinning)");
  if (!(s.max_incidence_deg > 0 && s.max_incidence_deg <= 90)) throw InvalidInput("survey: max_incidence_deg in (0, 90]");
}
}  // namespace

PointCloud simulateStation(const Scene& scene, const Eigen::Vector3d& station, const SurveySettings& s, std::uint64_t key) {
  checkSurvey(s);
  const int cols = std::max(1, static_cast<int>(std::lround(360.0 / s.azimuth_step_deg)));
  const int rows = std::max(1, static_cast<int>(std::floor((s.elevation_max_deg - s.elevation_min_deg) / s.elevation_step_deg)) + 1);
  const double cos_max = std::cos(s.max_incidence_deg * kDeg);
  std::vector<double> caz(cols), saz(cols);
  for (int c = 0; c < cols; ++c) {
    caz[c] = std::cos(c * 2.0 * kPi / cols);
    saz[c] = std::sin(c * 2.0 * kPi / cols);
  }
  std::vector<std::vector<Eigen::Vector4f>> row_pts(rows);
  std::vector<std::vector<float>> row_int(rows);
  tbb::parallel_for(tbb::blocked_range<int>(0, rows, 4), [&](const tbb::blocked_range<int>& r) {
    for (int row = r.begin(); row != r.end(); ++row) {
      const double el = (s.elevation_min_deg + row * s.elevation_step_deg) * kDeg;
      // near the zenith fewer azimuth steps are needed for the same spacing: a real TLS keeps the
      // angular step, so do we (points bunch up at the zenith, the voxel thinning evens them out)
      const double ce = std::cos(el), se = std::sin(el);
      auto& pts = row_pts[row];
      auto& ins = row_int[row];
      for (int c = 0; c < cols; ++c) {
        const Eigen::Vector3d d(ce * caz[c], ce * saz[c], se);
        const Hit h = scene.intersect(station, d, s.max_range_m);
        if (!h.hit || h.t < s.min_range_m) continue;
        const double cosi = std::abs(h.normal.dot(d));
        if (cosi < cos_max) continue;
        const std::uint64_t idx = static_cast<std::uint64_t>(row) * static_cast<std::uint64_t>(cols) + static_cast<std::uint64_t>(c);
        const double range = h.t + s.range_noise_sigma_m * detail::gaussianAt(key, idx);
        const Eigen::Vector3d p = station + d * range;
        pts.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()), 1.f);
        ins.push_back(static_cast<float>(255.0 * scene.primitives()[h.primitive].reflectivity * cosi));
      }
    }
  });
  PointCloud out;
  out.frame_id = "world";
  std::size_t n = 0;
  for (const auto& v : row_pts) n += v.size();
  out.points.reserve(n);
  out.intensity.reserve(n);
  for (int row = 0; row < rows; ++row) {
    out.points.insert(out.points.end(), row_pts[row].begin(), row_pts[row].end());
    out.intensity.insert(out.intensity.end(), row_int[row].begin(), row_int[row].end());
  }
  return out;
}

PointCloud simulateSurvey(const Scene& scene, const std::vector<Eigen::Vector3d>& stations, const SurveySettings& s,
                          std::uint64_t seed, const ProgressFn& progress) {
  checkSurvey(s);
  if (stations.empty()) throw InvalidInput("survey: no scanner stations");
  PointCloud merged;
  merged.frame_id = "world";
  merged.intensity.reserve(1);
  for (std::size_t k = 0; k < stations.size(); ++k) {
    if (!stations[k].allFinite()) throw InvalidInput("survey: station " + std::to_string(k) + " is not finite");
    PointCloud st = simulateStation(scene, stations[k], s, detail::hash3(seed, 0x715, k));
    // thin each station on its own first (keeps memory bounded), the merged cloud again at the end
    if (s.voxel_m > 0) st = detail::voxelThin(st, s.voxel_m);
    if (merged.empty()) merged = std::move(st);
    else merged.append(st);
    if (progress) progress(static_cast<double>(k + 1) / static_cast<double>(stations.size() + 1));
  }
  if (s.voxel_m > 0) merged = detail::voxelThin(merged, s.voxel_m);
  merged.frame_id = "world";
  if (progress) progress(1.0);
  return merged;
}

PointCloud simulateScan(const std::vector<const Scene*>& scenes, const SensorModel& sensor,
                        const std::function<Pose3(double)>& T_world_lidar_at, double stamp, const ScanSettings& settings,
                        std::uint64_t key) {
  sensor.validate();
  if (sensor.kind == SensorKind::DepthCamera) throw InvalidInput("simulateScan: sensor '" + sensor.name + "' is a camera, not a LiDAR");
  if (!T_world_lidar_at) throw InvalidInput("simulateScan: no pose function");
  const std::size_t beams = sensor.beams(), cols = sensor.cols(), nrays = sensor.numRays();
  const std::vector<Eigen::Vector3f> dirs = sensor.directions();
  const double rate = sensor.rate_hz > 0 ? sensor.rate_hz : 10.0;
  const Pose3 T_stamp = T_world_lidar_at(stamp);
  const Pose3 T_lidar_world = T_stamp.inverse();
  // per-column poses when the sweep is distorted
  std::vector<Pose3, Eigen::aligned_allocator<Pose3>> col_pose;
  if (settings.motion_distortion) {
    col_pose.resize(cols);
    tbb::parallel_for(std::size_t(0), cols, [&](std::size_t c) {
      col_pose[c] = T_world_lidar_at(stamp + static_cast<double>(c) / (static_cast<double>(cols) * rate));
    });
  }
  const double cos_max = std::cos(settings.max_incidence_deg * kDeg);
  struct Ret {
    Eigen::Vector4f p;
    float intensity, time;
    bool valid = false;
  };
  std::vector<Ret> ret(nrays);
  // primitive reflectivity lookup across the scene list
  std::vector<std::pair<std::int32_t, const Scene*>> offsets;
  {
    std::int32_t off = 0;
    for (const Scene* s : scenes) {
      if (!s) continue;
      offsets.emplace_back(off, s);
      off += static_cast<std::int32_t>(s->size());
    }
  }
  auto reflectivity = [&](std::int32_t id) -> float {
    for (auto it = offsets.rbegin(); it != offsets.rend(); ++it)
      if (id >= it->first) return it->second->primitives()[id - it->first].reflectivity;
    return 0.5f;
  };
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nrays, 512), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      const std::size_t c = i % cols;
      const Pose3& T = settings.motion_distortion ? col_pose[c] : T_stamp;
      const Eigen::Vector3d d_l = dirs[i].cast<double>().normalized();
      const Eigen::Vector3d o = T.translation(), d = T.linear() * d_l;
      const Hit h = intersectAll(scenes, o, d, sensor.max_range_m * 1.01 + 1.0);
      if (!h.hit) continue;
      if (h.t < sensor.min_range_m || h.t > sensor.max_range_m) continue;
      const double cosi = std::abs(h.normal.dot(d));
      if (cosi < cos_max) continue;
      if (sensor.dropout_prob > 0 && detail::uniformAt(key, i) < sensor.dropout_prob) continue;
      const double range = h.t + sensor.range_noise_sigma_m * detail::gaussianAt(key, i);
      if (range < sensor.min_range_m || range > sensor.max_range_m) continue;
      Eigen::Vector3d p_l;
      if (settings.motion_distortion) p_l = T_lidar_world * (o + d * range);
      else p_l = d_l * range;
      Ret& out = ret[i];
      out.p = Eigen::Vector4f(static_cast<float>(p_l.x()), static_cast<float>(p_l.y()), static_cast<float>(p_l.z()), 1.f);
      out.intensity = static_cast<float>(settings.intensity_scale * reflectivity(h.primitive) * cosi);
      out.time = settings.motion_distortion ? static_cast<float>(static_cast<double>(c) / (static_cast<double>(cols) * rate)) : 0.f;
      out.valid = true;
    }
  });
  PointCloud cloud;
  cloud.stamp = stamp;
  cloud.frame_id = "lidar";
  std::size_t n = 0;
  for (const Ret& r : ret) n += r.valid;
  cloud.points.reserve(n);
  cloud.intensity.reserve(n);
  cloud.ring.reserve(n);
  cloud.time_offset.reserve(n);
  for (std::size_t i = 0; i < nrays; ++i) {
    if (!ret[i].valid) continue;
    cloud.points.push_back(ret[i].p);
    cloud.intensity.push_back(ret[i].intensity);
    cloud.ring.push_back(static_cast<std::uint16_t>(i / cols));
    cloud.time_offset.push_back(ret[i].time);
  }
  (void)beams;
  return cloud;
}

}  // namespace vdbloc::sim
