// ScenarioSettings from YAML (keys = field names; unknown keys are errors).
#include <yaml-cpp/yaml.h>

#include <functional>
#include <map>

#include "vdbloc/core/errors.hpp"
#include "vdbloc/sim/scenario.hpp"

namespace vdbloc::sim {

namespace {
using Setter = std::function<void(const YAML::Node&)>;

template <typename T>
Setter set(T& v) {
  return [&v](const YAML::Node& n) { v = n.as<T>(); };
}

void apply(const std::string& path, const std::string& section, const YAML::Node& node,
           const std::map<std::string, Setter>& fields) {
  if (!node.IsMap()) throw ConfigError(path + ": '" + section + "' must be a mapping");
  for (const auto& kv : node) {
    const std::string key = kv.first.as<std::string>();
    const auto it = fields.find(key);
    const std::string name = section.empty() ? key : section + "." + key;
    if (it == fields.end()) throw ConfigError(path + ": unknown key '" + name + "'");
    try {
      it->second(kv.second);
    } catch (const YAML::Exception& e) {
      throw ConfigError(path + ": bad value for '" + name + "': " + e.what());
    }
  }
}
}  // namespace

ScenarioSettings loadScenarioSettings(const std::string& path) {
  YAML::Node y;
  try {
    y = YAML::LoadFile(path);
  } catch (const YAML::BadFile&) {
    throw ConfigError(path + ": cannot open the scenario YAML");
  } catch (const std::exception& e) {
    throw ConfigError(path + ": cannot parse the scenario YAML: " + e.what());
  }
  if (!y || y.IsNull()) return {};
  ScenarioSettings s;
  SiteSettings& st = s.site;
  SpotSettings& sp = s.spot;
  OdometrySettings& o = s.odometry;
  SurveySettings& sv = s.survey;
  ScanSettings& sc = s.scan;
  const std::map<std::string, Setter> site{
      {"size_x_m", set(st.size_x_m)}, {"size_y_m", set(st.size_y_m)}, {"room_height_m", set(st.room_height_m)},
      {"hall_height_m", set(st.hall_height_m)}, {"wall_thickness_m", set(st.wall_thickness_m)},
      {"stair_steps", set(st.stair_steps)}, {"stair_rise_m", set(st.stair_rise_m)}, {"stair_run_m", set(st.stair_run_m)},
      {"clutter_per_room", set(st.clutter_per_room)}, {"yard_containers", set(st.yard_containers)}};
  const std::map<std::string, Setter> extrinsic{
      {"translation",
       [&](const YAML::Node& n) {
         const auto v = n.as<std::vector<double>>();
         if (v.size() != 3) throw ConfigError(path + ": spot.T_base_lidar.translation needs 3 numbers");
         sp.T_base_lidar.translation() = Eigen::Vector3d(v[0], v[1], v[2]);
       }},
      {"quaternion_xyzw",
       [&](const YAML::Node& n) {
         const auto v = n.as<std::vector<double>>();
         if (v.size() != 4) throw ConfigError(path + ": spot.T_base_lidar.quaternion_xyzw needs 4 numbers");
         Eigen::Quaterniond q(v[3], v[0], v[1], v[2]);
         if (!(std::abs(q.norm() - 1.0) < 1e-3)) throw ConfigError(path + ": spot.T_base_lidar.quaternion_xyzw is not a unit quaternion");
         sp.T_base_lidar.linear() = q.normalized().toRotationMatrix();
       }},
      {"matrix_row_major", [](const YAML::Node&) {}}};  // written for readers; translation + quaternion are authoritative
  const std::map<std::string, Setter> spot{
      {"speed_mps", set(sp.speed_mps)}, {"stairs_speed_mps", set(sp.stairs_speed_mps)},
      {"max_yaw_rate_rps", set(sp.max_yaw_rate_rps)}, {"accel_mps2", set(sp.accel_mps2)},
      {"start_speed_mps", set(sp.start_speed_mps)}, {"body_height_m", set(sp.body_height_m)},
      {"gait_frequency_hz", set(sp.gait_frequency_hz)}, {"roll_amplitude_deg", set(sp.roll_amplitude_deg)},
      {"pitch_amplitude_deg", set(sp.pitch_amplitude_deg)}, {"bob_amplitude_m", set(sp.bob_amplitude_m)},
      {"T_base_lidar", [&](const YAML::Node& n) { apply(path, "spot.T_base_lidar", n, extrinsic); }}};
  const std::map<std::string, Setter> odometry{
      {"scale_error_min", set(o.scale_error_min)}, {"scale_error_max", set(o.scale_error_max)},
      {"lateral_drift", set(o.lateral_drift)}, {"yaw_drift_deg_per_m", set(o.yaw_drift_deg_per_m)},
      {"yaw_noise_deg", set(o.yaw_noise_deg)}, {"translation_noise_m", set(o.translation_noise_m)},
      {"vertical_scale_error", set(o.vertical_scale_error)}, {"tilt_noise_deg", set(o.tilt_noise_deg)}};
  const std::map<std::string, Setter> survey{
      {"azimuth_step_deg", set(sv.azimuth_step_deg)}, {"elevation_step_deg", set(sv.elevation_step_deg)},
      {"elevation_min_deg", set(sv.elevation_min_deg)}, {"elevation_max_deg", set(sv.elevation_max_deg)},
      {"min_range_m", set(sv.min_range_m)}, {"max_range_m", set(sv.max_range_m)},
      {"range_noise_sigma_m", set(sv.range_noise_sigma_m)}, {"max_incidence_deg", set(sv.max_incidence_deg)},
      {"voxel_m", set(sv.voxel_m)}};
  const std::map<std::string, Setter> scan{{"motion_distortion", set(sc.motion_distortion)},
                                           {"max_incidence_deg", set(sc.max_incidence_deg)},
                                           {"intensity_scale", set(sc.intensity_scale)}};
  const std::map<std::string, Setter> top{
      {"format_version",
       [&](const YAML::Node& n) {
         if (n.as<int>() != 1) throw ConfigError(path + ": format_version " + n.as<std::string>() + " is not supported (1 is)");
       }},
      {"seed", set(s.seed)}, {"scans", set(s.scans)}, {"stride", set(s.stride)}, {"sensor", set(s.sensor)},
      {"changes", set(s.changes)}, {"start_stamp_s", set(s.start_stamp_s)}, {"overwrite", set(s.overwrite)},
      {"site", [&](const YAML::Node& n) { apply(path, "site", n, site); }},
      {"spot", [&](const YAML::Node& n) { apply(path, "spot", n, spot); }},
      {"odometry", [&](const YAML::Node& n) { apply(path, "odometry", n, odometry); }},
      {"survey", [&](const YAML::Node& n) { apply(path, "survey", n, survey); }},
      {"scan", [&](const YAML::Node& n) { apply(path, "scan", n, scan); }},
      {"generated", [](const YAML::Node&) {}}};  // output statistics of a generated folder
  apply(path, "", y, top);
  return s;
}

}  // namespace vdbloc::sim
