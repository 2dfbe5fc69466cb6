#include "vdbloc/sim/scenario.hpp"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iomanip>
#include <sstream>

#include "random.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/io/atomic_file.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/io/trajectory_io.hpp"

namespace vdbloc::sim {

namespace fs = std::filesystem;

namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

SensorModel loadSensor(const ScenarioSettings& s) {
  SensorModel m = SensorModel::fromNameOrFile(s.sensor);
  m.validate();
  if (m.kind != SensorKind::SpinningLidar)
    throw InvalidInput("sim: sensor '" + s.sensor + "' is not a spinning LiDAR (use vlp16, os0-128, os1-64 or a spinning YAML)");
  if (!(m.rate_hz > 0.5 && m.rate_hz <= 100)) throw InvalidInput("sim: sensor rate_hz must be in (0.5, 100]");
  return m;
}

void checkSettings(const ScenarioSettings& s) {
  if (s.scans < 0) throw InvalidInput("sim: scans must be >= 0 (0 = as many as the route holds), got " + std::to_string(s.scans));
  if (s.stride < 1 || s.stride > 1000) throw InvalidInput("sim: stride must be in [1, 1000], got " + std::to_string(s.stride));
  if (!std::isfinite(s.start_stamp_s) || s.start_stamp_s < 0) throw InvalidInput("sim: start_stamp_s must be finite and >= 0");
}

std::string poseYaml(const Pose3& T, const std::string& indent) {
  std::ostringstream os;
  os << std::setprecision(12);
  const Eigen::Quaterniond q(T.linear());
  const Eigen::Vector3d t = T.translation();
  os << indent << "translation: [" << t.x() << ", " << t.y() << ", " << t.z() << "]\n";
  os << indent << "quaternion_xyzw: [" << q.x() << ", " << q.y() << ", " << q.z() << ", " << q.w() << "]\n";
  os << indent << "matrix_row_major: [";
  const Eigen::Matrix4d M = T.matrix();
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) os << M(r, c) << (r == 3 && c == 3 ? "" : ", ");
  os << "]\n";
  return os.str();
}

std::string indentLines(const std::string& text, const std::string& indent) {
  std::istringstream is(text);
  std::ostringstream os;
  std::string line;
  while (std::getline(is, line)) os << indent << line << "\n";
  return os.str();
}

std::string scenarioYaml(const ScenarioSettings& s, const Site& site, const ScenarioSummary& sum) {
  std::ostringstream os;
  os << std::setprecision(10);
  auto b = [](bool v) { return v ? "true" : "false"; };
  os << "# vdbloc sim scenario: the settings that generated this folder (keys = ScenarioSettings fields)\n";
  os << "format_version: 1\n";
  os << "seed: " << s.seed << "\nscans: " << s.scans << "\nstride: " << s.stride << "\nsensor: " << s.sensor
     << "\nchanges: " << b(s.changes) << "\nstart_stamp_s: " << s.start_stamp_s << "\n";
  const SiteSettings& st = s.site;
  os << "site:\n  size_x_m: " << st.size_x_m << "\n  size_y_m: " << st.size_y_m << "\n  room_height_m: " << st.room_height_m
     << "\n  hall_height_m: " << st.hall_height_m << "\n  wall_thickness_m: " << st.wall_thickness_m
     << "\n  stair_steps: " << st.stair_steps << "\n  stair_rise_m: " << st.stair_rise_m << "\n  stair_run_m: " << st.stair_run_m
     << "\n  clutter_per_room: " << st.clutter_per_room << "\n  yard_containers: " << st.yard_containers << "\n";
  const SpotSettings& sp = s.spot;
  os << "spot:\n  speed_mps: " << sp.speed_mps << "\n  stairs_speed_mps: " << sp.stairs_speed_mps
     << "\n  max_yaw_rate_rps: " << sp.max_yaw_rate_rps << "\n  accel_mps2: " << sp.accel_mps2
     << "\n  start_speed_mps: " << sp.start_speed_mps << "\n  body_height_m: " << sp.body_height_m
     << "\n  gait_frequency_hz: " << sp.gait_frequency_hz << "\n  roll_amplitude_deg: " << sp.roll_amplitude_deg
     << "\n  pitch_amplitude_deg: " << sp.pitch_amplitude_deg << "\n  bob_amplitude_m: " << sp.bob_amplitude_m << "\n";
  os << "  T_base_lidar:\n" << poseYaml(sp.T_base_lidar, "    ");
  const OdometrySettings& o = s.odometry;
  os << "odometry:\n  scale_error_min: " << o.scale_error_min << "\n  scale_error_max: " << o.scale_error_max
     << "\n  lateral_drift: " << o.lateral_drift << "\n  yaw_drift_deg_per_m: " << o.yaw_drift_deg_per_m
     << "\n  yaw_noise_deg: " << o.yaw_noise_deg << "\n  translation_noise_m: " << o.translation_noise_m
     << "\n  vertical_scale_error: " << o.vertical_scale_error << "\n  tilt_noise_deg: " << o.tilt_noise_deg << "\n";
  const SurveySettings& sv = s.survey;
  os << "survey:\n  azimuth_step_deg: " << sv.azimuth_step_deg << "\n  elevation_step_deg: " << sv.elevation_step_deg
     << "\n  elevation_min_deg: " << sv.elevation_min_deg << "\n  elevation_max_deg: " << sv.elevation_max_deg
     << "\n  min_range_m: " << sv.min_range_m << "\n  max_range_m: " << sv.max_range_m
     << "\n  range_noise_sigma_m: " << sv.range_noise_sigma_m << "\n  max_incidence_deg: " << sv.max_incidence_deg
     << "\n  voxel_m: " << sv.voxel_m << "\n";
  os << "scan:\n  motion_distortion: " << b(s.scan.motion_distortion) << "\n  max_incidence_deg: " << s.scan.max_incidence_deg
     << "\n  intensity_scale: " << s.scan.intensity_scale << "\n";
  os << "generated:\n  map_points: " << sum.map_points << "\n  scans: " << sum.scans << "\n  scan_points_total: " << sum.scan_points_total
     << "\n  scan_points_min: " << sum.scan_points_min << "\n  scan_points_max: " << sum.scan_points_max
     << "\n  primitives: " << sum.primitives << "\n  route_length_m: " << sum.route_length_m
     << "\n  route_duration_s: " << sum.route_duration_s << "\n  trajectory_length_m: " << sum.trajectory_length_m
     << "\n  odometry_final_error_m: " << sum.odometry_final_error_m << "\n  stations:\n";
  for (const auto& p : site.stations) os << "    - [" << p.x() << ", " << p.y() << ", " << p.z() << "]\n";
  return os.str();
}

const char* kReadme = R"(vdbloc simulated Spot scenario (written by `vdbloc sim`; full description: docs/sim.md)

Frames and units: metres, seconds, radians. World: x east, y north, z up, origin at the site's
south-west corner on the ground. LiDAR frame: x forward, y left, z up. Poses are T_a_b (maps b into a).

map.pcd          Prior map: a simulated terrestrial laser scanner survey (stations listed in
                 scenario.yaml, millimetre range noise, occlusion shadows), merged in the WORLD frame
                 and voxel-thinned. Binary PCD, fields x y z intensity (float32). It shows the site
                 as it was at survey time (no scenario changes, no people).
scans/NNNNNN.pcd One LiDAR scan per index NNNNNN = 000000, 000001, ... in the SENSOR frame. Binary PCD,
                 fields x y z intensity time ring: intensity in [0, 255] (reflectivity x |cos
                 incidence|), time = per-point offset [s] from the scan stamp (all 0 unless motion
                 distortion was on), ring = beam index (0 = lowest beam). Points are in ray order
                 (beam-major: ray = beam * columns + column); rays without a return are omitted.
                 Scan k's stamp is line k of groundtruth.tum.
groundtruth.tum  Exact T_world_lidar for every scan, one line per scan in index order:
                 stamp x y z qx qy qz qw (TUM). p_world = T_world_lidar * p_scan.
odometry.tum     Leg odometry (drifting; ~1-2 % of distance, small yaw drift) as T_world_lidar, same
                 stamps, equal to groundtruth.tum on the first line (Spot starts at a known fiducial).
rig.yaml         sensor: the LiDAR model (SensorModel::toYaml fields); T_base_lidar: extrinsic from
                 Spot's body frame (translation, quaternion_xyzw, matrix_row_major).
sensor.yaml      The LiDAR model alone (vdbloc SensorModel::fromYaml reads it).
scenario.yaml    Seed and every setting that generated this folder, plus counts and stations.
)";

}  // namespace

std::size_t maxScans(const ScenarioSettings& settings) {
  checkSettings(settings);
  const SensorModel sensor = loadSensor(settings);
  const Site site = generateSite(settings.seed, settings.site);
  const SpotMotion motion(site.path, settings.spot, settings.seed);
  const double dt = settings.stride / static_cast<double>(sensor.rate_hz);
  const double usable = motion.duration() - 1.0 / sensor.rate_hz;
  return usable < 0 ? 0 : static_cast<std::size_t>(std::floor(usable / dt)) + 1;
}

std::vector<Primitive> sceneAtScanTime(const Site& site, const ScenarioSettings& settings, double t_rel) {
  if (!settings.changes) return site.primitives;
  std::vector<Primitive> prims = site.changedPrimitives(settings.seed);
  for (const WalkingPerson& p : site.people) {
    const auto person = p.primitivesAt(t_rel);
    prims.insert(prims.end(), person.begin(), person.end());
  }
  return prims;
}

ScenarioSummary generateScenario(const std::string& out_dir, const ScenarioSettings& settings,
                                 const ScenarioProgressFn& progress) {
  const auto t_start = Clock::now();
  checkSettings(settings);
  if (out_dir.empty()) throw IoError(out_dir, "empty output folder name");
  const SensorModel sensor = loadSensor(settings);
  const fs::path out = fs::absolute(fs::path(out_dir)).lexically_normal();
  const fs::path target = out.filename().empty() ? out.parent_path() : out;
  std::error_code ec;
  if (fs::exists(target, ec)) {
    if (!fs::is_directory(target, ec)) throw IoError(out_dir, "exists and is not a folder");
    if (!settings.overwrite) throw IoError(out_dir, "exists (use --force to replace it)");
  }
  const fs::path parent = target.parent_path();
  fs::create_directories(parent, ec);
  if (!fs::is_directory(parent, ec)) throw IoError(out_dir, "cannot create the parent folder " + parent.string());

  // the world: site, scene, motion
  const Site site = generateSite(settings.seed, settings.site);
  const Scene map_scene(site.primitives);
  const SpotMotion motion(site.path, settings.spot, settings.seed);
  const double rate = sensor.rate_hz, dt = settings.stride / rate;
  const double usable = motion.duration() - 1.0 / rate;
  const std::size_t max_scans = usable < 0 ? 0 : static_cast<std::size_t>(std::floor(usable / dt)) + 1;
  const std::size_t n_scans = settings.scans == 0 ? max_scans : static_cast<std::size_t>(settings.scans);
  if (n_scans > max_scans || n_scans == 0)
    throw InvalidInput("sim: the route (" + std::to_string(motion.length()) + " m, " + std::to_string(motion.duration()) +
                       " s) holds at most " + std::to_string(max_scans) + " scans at stride " + std::to_string(settings.stride) +
                       ", asked for " + std::to_string(n_scans));

  const fs::path tmp = parent / ("." + target.filename().string() + ".tmp-" + std::to_string(::getpid()));
  fs::remove_all(tmp, ec);
  fs::create_directories(tmp / "scans", ec);
  if (ec) throw IoError(tmp.string(), "cannot create the temporary output folder: " + ec.message());

  ScenarioSummary sum;
  sum.out_dir = target.string();
  sum.primitives = site.primitives.size();
  sum.stations = site.stations.size();
  sum.route_length_m = motion.length();
  sum.route_duration_s = motion.duration();
  try {
    // 1. prior map: the survey
    auto t0 = Clock::now();
    const PointCloud map = simulateSurvey(map_scene, site.stations, settings.survey, settings.seed, [&](double f) {
      if (progress) progress("survey", f);
    });
    sum.survey_s = since(t0);
    sum.map_points = map.size();
    writePointCloud((tmp / "map.pcd").string(), map);

    // 2. scans along the route
    t0 = Clock::now();
    const Scene scan_static(settings.changes ? site.changedPrimitives(settings.seed) : site.primitives);
    Trajectory gt;
    std::vector<double> rel_stamps;
    gt.reserve(n_scans);
    WriteOptions wo;
    wo.allow_empty = true;  // a scan may be empty (e.g. all dropouts); the file still exists
    auto pose_at = [&](double t_abs) { return motion.T_world_lidar(t_abs - settings.start_stamp_s); };
    sum.scan_points_min = std::numeric_limits<std::size_t>::max();
    for (std::size_t k = 0; k < n_scans; ++k) {
      const double t_rel = static_cast<double>(k) * dt;
      const double stamp = settings.start_stamp_s + t_rel;
      std::vector<const Scene*> scenes{&scan_static};
      Scene people;
      if (settings.changes) {
        std::vector<Primitive> ps;
        for (const WalkingPerson& p : site.people) {
          const auto v = p.primitivesAt(t_rel);
          ps.insert(ps.end(), v.begin(), v.end());
        }
        people = Scene(std::move(ps));
        scenes.push_back(&people);
      }
      const PointCloud scan = simulateScan(scenes, sensor, pose_at, stamp, settings.scan, detail::hash3(settings.seed, 0x5CA, k));
      char name[32];
      std::snprintf(name, sizeof(name), "%06zu.pcd", k);
      writePointCloud((tmp / "scans" / name).string(), scan, wo);
      gt.push_back({stamp, pose_at(stamp)});
      rel_stamps.push_back(t_rel);
      sum.scan_points_total += scan.size();
      sum.scan_points_min = std::min(sum.scan_points_min, scan.size());
      sum.scan_points_max = std::max(sum.scan_points_max, scan.size());
      if (progress) progress("scans", static_cast<double>(k + 1) / static_cast<double>(n_scans));
    }
    sum.scans = n_scans;
    sum.scans_s = since(t0);
    sum.trajectory_length_m = pathLength(gt);

    // 3. odometry, trajectories, metadata
    Trajectory odom = legOdometry(motion, rel_stamps, settings.odometry, settings.seed);
    for (std::size_t k = 0; k < odom.size(); ++k) odom[k].stamp = gt[k].stamp;
    odom[0].T = gt[0].T;  // bit-identical start
    sum.odometry_final_error_m = (odom.back().T.translation() - gt.back().T.translation()).norm();
    writeTrajectoryTum((tmp / "groundtruth.tum").string(), gt);
    writeTrajectoryTum((tmp / "odometry.tum").string(), odom);
    const std::string sensor_yaml = sensor.toYaml();
    writeFileAtomic((tmp / "sensor.yaml").string(), sensor_yaml);
    writeFileAtomic((tmp / "rig.yaml").string(),
                    "# vdbloc sim rig: LiDAR model and its mount on Spot's body (base) frame\nbase_frame: base\nlidar_frame: lidar\nsensor:\n" +
                        indentLines(sensor_yaml, "  ") + "T_base_lidar:\n" + poseYaml(settings.spot.T_base_lidar, "  "));
    sum.total_s = since(t_start);
    writeFileAtomic((tmp / "scenario.yaml").string(), scenarioYaml(settings, site, sum));
    writeFileAtomic((tmp / "README.txt").string(), std::string(kReadme));
    if (progress) progress("write", 1.0);

    // 4. move into place
    if (fs::exists(target, ec)) {
      const fs::path old = parent / ("." + target.filename().string() + ".old-" + std::to_string(::getpid()));
      fs::remove_all(old, ec);
      fs::rename(target, old, ec);
      if (ec) throw IoError(out_dir, "cannot move the existing folder aside: " + ec.message());
      fs::rename(tmp, target, ec);
      if (ec) {
        std::error_code ec2;
        fs::rename(old, target, ec2);
        throw IoError(out_dir, "cannot rename the generated folder into place: " + ec.message());
      }
      fs::remove_all(old, ec);
    } else {
      fs::rename(tmp, target, ec);
      if (ec) throw IoError(out_dir, "cannot rename the generated folder into place: " + ec.message());
    }
  } catch (...) {
    std::error_code ec2;
    fs::remove_all(tmp, ec2);
    throw;
  }
  sum.total_s = since(t_start);
  return sum;
}

}  // namespace vdbloc::sim
