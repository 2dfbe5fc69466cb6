#include "vdbloc/fusion/sensor_rig.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <fstream>
#include <set>
#include <sstream>

#include "vdbloc/core/errors.hpp"

namespace vdbloc {
namespace {
constexpr double kDeg = 3.14159265358979323846 / 180.0;

std::vector<double> numbers(const YAML::Node& n, const std::string& src, const std::string& key, std::size_t count) {
  if (!n.IsSequence()) throw ConfigError(src + ": key '" + key + "' must be a list");
  std::vector<double> v;
  for (const auto& x : n) {
    try {
      v.push_back(x.as<double>());
    } catch (const YAML::Exception&) {
      throw ConfigError(src + ": key '" + key + "' holds a non-number");
    }
    if (!std::isfinite(v.back())) throw ConfigError(src + ": key '" + key + "' holds a non-finite number");
  }
  if (count && v.size() != count) throw ConfigError(src + ": key '" + key + "' needs " + std::to_string(count) + " numbers, has " + std::to_string(v.size()));
  return v;
}
}  // namespace

Pose3 rigidFromMatrix(const std::vector<double>& v) {
  if (v.size() != 16 && v.size() != 12) throw InvalidInput("rigid transform needs 16 (4x4) or 12 (3x4) numbers, got " + std::to_string(v.size()));
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  for (std::size_t i = 0; i < v.size(); ++i) M(static_cast<int>(i / 4), static_cast<int>(i % 4)) = v[i];
  if (!M.allFinite()) throw InvalidInput("rigid transform has non-finite entries");
  if (v.size() == 16 && (M.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).norm() > 1e-9)
    throw InvalidInput("rigid transform: last row must be 0 0 0 1");
  const Eigen::Matrix3d R = M.block<3, 3>(0, 0);
  // 1e-4 admits matrices printed with 6 digits (e.g. KITTI text); they are re-orthonormalised below
  if ((R.transpose() * R - Eigen::Matrix3d::Identity()).norm() > 1e-4 || R.determinant() < 0)
    throw InvalidInput("rigid transform: rotation part is not orthonormal with determinant +1");
  return orthonormalized(M);
}

void SensorRig::add(const RigSensor& s) {
  if (s.name.empty()) throw InvalidInput("SensorRig: sensor without a name");
  if (has(s.name) || s.name == base_frame_) throw InvalidInput("SensorRig: duplicate sensor name '" + s.name + "'");
  const Eigen::Matrix3d R = s.T_base_sensor.rotation();
  if (!s.T_base_sensor.matrix().allFinite() || (R.transpose() * R - Eigen::Matrix3d::Identity()).norm() > 1e-6)
    throw InvalidInput("SensorRig: sensor '" + s.name + "' has a non-rigid transform");
  sensors_.push_back(s);
}

bool SensorRig::has(const std::string& name) const noexcept {
  for (const auto& s : sensors_)
    if (s.name == name) return true;
  return false;
}

const RigSensor& SensorRig::sensor(const std::string& name) const {
  for (const auto& s : sensors_)
    if (s.name == name) return s;
  throw InvalidInput("SensorRig: no sensor named '" + name + "'");
}

Pose3 SensorRig::T_base(const std::string& name) const {
  if (name == base_frame_) return Pose3::Identity();
  return sensor(name).T_base_sensor;
}

Pose3 SensorRig::T(const std::string& a, const std::string& b) const { return T_base(a).inverse() * T_base(b); }

SensorRig SensorRig::fromYamlString(const std::string& text, const std::string& src) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw ConfigError(src + ": YAML parse error: " + e.what());
  }
  if (!root.IsMap()) throw ConfigError(src + ": top level must be a map with 'sensors'");
  SensorRig rig;
  for (const auto& kv : root) {
    const std::string key = kv.first.as<std::string>();
    if (key == "base_frame") rig.base_frame_ = kv.second.as<std::string>();
    else if (key != "sensors" && key != "lidar_frame" && key != "sensor" && key != "T_base_lidar")
      throw ConfigError(src + ": unknown key '" + key + "'");
  }
  if (root["T_base_lidar"]) {
    // the rig.yaml of `vdbloc sim` datasets: one lidar, `sensor:` (SensorModel fields) and
    // T_base_lidar {translation, quaternion_xyzw, matrix_row_major}
    if (root["sensors"]) throw ConfigError(src + ": key 'T_base_lidar' and key 'sensors' exclude each other");
    const YAML::Node t = root["T_base_lidar"];
    if (!t.IsMap()) throw ConfigError(src + ": key 'T_base_lidar' must be a map");
    RigSensor s;
    s.name = root["lidar_frame"] ? root["lidar_frame"].as<std::string>() : "lidar";
    s.type = "lidar";
    if (root["sensor"] && root["sensor"].IsMap()) {
      if (root["sensor"]["name"]) s.type = root["sensor"]["name"].as<std::string>();
      if (root["sensor"]["rate_hz"]) s.rate_hz = root["sensor"]["rate_hz"].as<double>();
    }
    try {
      if (t["matrix_row_major"]) {
        s.T_base_sensor = rigidFromMatrix(numbers(t["matrix_row_major"], src, "T_base_lidar.matrix_row_major", 0));
      } else {
        const auto tr = numbers(t["translation"], src, "T_base_lidar.translation", 3);
        const auto q = numbers(t["quaternion_xyzw"], src, "T_base_lidar.quaternion_xyzw", 4);
        const Eigen::Quaterniond qq(q[3], q[0], q[1], q[2]);
        if (std::abs(qq.norm() - 1.0) > 1e-6) throw InvalidInput("quaternion is not unit length");
        s.T_base_sensor = Pose3::Identity();
        s.T_base_sensor.linear() = qq.normalized().toRotationMatrix();
        s.T_base_sensor.translation() = Eigen::Vector3d(tr[0], tr[1], tr[2]);
      }
      rig.add(s);
    } catch (const InvalidInput& e) {
      throw ConfigError(src + ": key 'T_base_lidar': " + e.what());
    } catch (const YAML::Exception& e) {
      throw ConfigError(src + ": key 'T_base_lidar': " + e.what());
    }
    return rig;
  }
  const YAML::Node list = root["sensors"];
  if (!list || !list.IsSequence()) throw ConfigError(src + ": key 'sensors' must be a list");
  static const std::set<std::string> known{"name", "type", "rate_hz", "xyz", "rpy", "rpy_deg", "T_base_sensor"};
  for (const auto& n : list) {
    if (!n.IsMap()) throw ConfigError(src + ": each sensor must be a map");
    for (const auto& kv : n) {
      const std::string key = kv.first.as<std::string>();
      if (!known.count(key)) throw ConfigError(src + ": unknown key 'sensors." + key + "'");
    }
    RigSensor s;
    if (!n["name"]) throw ConfigError(src + ": a sensor lacks 'name'");
    s.name = n["name"].as<std::string>();
    const std::string where = "sensors." + s.name;
    if (n["type"]) s.type = n["type"].as<std::string>();
    if (n["rate_hz"]) {
      try {
        s.rate_hz = n["rate_hz"].as<double>();
      } catch (const YAML::Exception&) {
        throw ConfigError(src + ": key '" + where + ".rate_hz' is not a number");
      }
      if (!(s.rate_hz >= 0) || !std::isfinite(s.rate_hz)) throw ConfigError(src + ": key '" + where + ".rate_hz' must be >= 0");
    }
    const bool has_m = static_cast<bool>(n["T_base_sensor"]);
    const bool has_e = n["xyz"] || n["rpy"] || n["rpy_deg"];
    if (has_m && has_e) throw ConfigError(src + ": key '" + where + "' gives both T_base_sensor and xyz/rpy");
    if (n["rpy"] && n["rpy_deg"]) throw ConfigError(src + ": key '" + where + "' gives both rpy and rpy_deg");
    if (has_m) {
      try {
        s.T_base_sensor = rigidFromMatrix(numbers(n["T_base_sensor"], src, where + ".T_base_sensor", 0));
      } catch (const InvalidInput& e) {
        throw ConfigError(src + ": key '" + where + ".T_base_sensor': " + e.what());
      }
    } else {
      std::vector<double> xyz{0, 0, 0}, rpy{0, 0, 0};
      if (n["xyz"]) xyz = numbers(n["xyz"], src, where + ".xyz", 3);
      if (n["rpy"]) rpy = numbers(n["rpy"], src, where + ".rpy", 3);
      if (n["rpy_deg"]) {
        rpy = numbers(n["rpy_deg"], src, where + ".rpy_deg", 3);
        for (auto& a : rpy) a *= kDeg;
      }
      s.T_base_sensor = poseFromXYZRPY(xyz[0], xyz[1], xyz[2], rpy[0], rpy[1], rpy[2]);
    }
    try {
      rig.add(s);
    } catch (const InvalidInput& e) {
      throw ConfigError(src + ": key '" + where + "': " + e.what());
    }
  }
  return rig;
}

SensorRig SensorRig::fromYaml(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw IoError(path, "cannot open rig file");
  std::stringstream ss;
  ss << f.rdbuf();
  return fromYamlString(ss.str(), path);
}

SensorRig SensorRig::exampleRobot() {
  SensorRig r;
  r.add(RigSensor{"lidar", "lidar2d", 40.0, poseFromXYZRPY(0.13, 0, 0.23, 0, 0, 0)});
  r.add(RigSensor{"camera", "depth_camera", 30.0, poseFromXYZRPY(0.145, 0, 0.3, -90 * kDeg, 0, -90 * kDeg)});
  return r;
}

std::string SensorRig::toYaml() const {
  std::ostringstream o;
  o.precision(17);
  o << "base_frame: " << base_frame_ << "\nsensors:\n";
  for (const auto& s : sensors_) {
    o << "  - name: " << s.name << "\n";
    if (!s.type.empty()) o << "    type: " << s.type << "\n";
    o << "    rate_hz: " << s.rate_hz << "\n    T_base_sensor: [";
    const Eigen::Matrix4d M = s.T_base_sensor.matrix();
    for (int i = 0; i < 16; ++i) o << (i ? ", " : "") << M(i / 4, i % 4);
    o << "]\n";
  }
  return o.str();
}

}  // namespace vdbloc
