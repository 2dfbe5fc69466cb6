#include "dataset.hpp"

#include <sys/resource.h>
#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <filesystem>
#include <fstream>

#include "io/io_util.hpp"
#include "vdbloc/core/errors.hpp"

namespace fs = std::filesystem;

namespace vdbloc::cli {

std::vector<std::string> listScans(const std::string& dir) {
  if (!fs::is_directory(dir)) throw IoError(dir, "scan folder not found");
  std::vector<std::string> out;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (!e.is_regular_file()) continue;
    std::string ext = e.path().extension().string();
    for (auto& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
    if (ext == ".pcd" || ext == ".ply" || ext == ".bin") out.push_back(e.path().string());
  }
  if (out.empty()) throw IoError(dir, "no scan files (.pcd, .ply, .bin) in the folder");
  std::sort(out.begin(), out.end());
  return out;
}

namespace {
Pose3 poseFromNode(const YAML::Node& n, const std::string& path) {
  if (n.IsSequence()) {
    std::vector<double> v;
    for (const auto& x : n) {
      if (x.IsSequence())
        for (const auto& y : x) v.push_back(y.as<double>());
      else
        v.push_back(x.as<double>());
    }
    if (v.size() != 16 && v.size() != 12) throw ConfigError(path + ": T_base_lidar needs 12 or 16 numbers (row-major)");
    Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
    for (int r = 0; r < (v.size() == 16 ? 4 : 3); ++r)
      for (int c = 0; c < 4; ++c) M(r, c) = v[std::size_t(r * 4 + c)];
    return orthonormalized(M);
  }
  if (n.IsMap()) {
    auto vec = [&](const char* key, std::size_t sz) {
      std::vector<double> v;
      for (const auto& x : n[key]) v.push_back(x.as<double>());
      if (v.size() != sz) throw ConfigError(path + ": T_base_lidar." + key + " needs " + std::to_string(sz) + " numbers");
      return v;
    };
    std::vector<double> t{0, 0, 0};
    if (n["xyz"]) t = vec("xyz", 3);
    if (n["translation"]) t = vec("translation", 3);
    if (n["rpy"]) {
      const auto r = vec("rpy", 3);
      return poseFromXYZRPY(t[0], t[1], t[2], r[0], r[1], r[2]);
    }
    if (n["rpy_deg"]) {
      const auto r = vec("rpy_deg", 3);
      const double d = M_PI / 180.0;
      return poseFromXYZRPY(t[0], t[1], t[2], r[0] * d, r[1] * d, r[2] * d);
    }
    if (n["matrix_row_major"]) return poseFromNode(n["matrix_row_major"], path);
    Pose3 T = Pose3::Identity();
    for (const char* qk : {"quaternion", "quaternion_xyzw"}) {
      if (!n[qk]) continue;
      const auto q = vec(qk, 4);
      T.linear() = Eigen::Quaterniond(q[3], q[0], q[1], q[2]).normalized().toRotationMatrix();
    }
    T.translation() = Eigen::Vector3d(t[0], t[1], t[2]);
    return T;
  }
  throw ConfigError(path + ": T_base_lidar must be a list of numbers or a mapping");
}
}  // namespace

Rig readRig(const std::string& path) {
  if (!fs::exists(path)) throw IoError(path, "rig file not found");
  io_detail::rejectDirectory(path, "a rig file");
  YAML::Node y;
  try {
    y = YAML::LoadFile(path);
  } catch (const std::exception& e) {
    throw ConfigError(path + ": cannot parse YAML: " + e.what());
  }
  Rig rig;
  rig.from_file = true;
  try {
    if (const auto s = y["sensor"]) {
      if (s.IsScalar()) {
        rig.sensor = SensorModel::fromNameOrFile(s.as<std::string>());
      } else {
        // Hand the mapping to the sensor model's own YAML reader; its messages name the rig file.
        YAML::Emitter e;
        e << s;
        rig.sensor = SensorModel::fromYamlText(e.c_str(), path + ": key 'sensor'");
      }
    }
    if (const auto t = y["T_base_lidar"]) {
      rig.T_base_lidar = poseFromNode(t, path);
      if (!rig.T_base_lidar.matrix().allFinite()) throw ConfigError(path + ": T_base_lidar has non-finite entries");
    }
  } catch (const YAML::Exception& e) {
    throw ConfigError(path + ": bad value: " + e.what());
  } catch (const InvalidInput& e) {
    throw ConfigError(path + ": " + e.what());
  }
  return rig;
}

DatasetPaths datasetPaths(const std::string& dir) {
  if (!fs::is_directory(dir)) throw IoError(dir, "dataset folder not found");
  DatasetPaths p;
  auto has = [&](const char* name) { return fs::exists(fs::path(dir) / name) ? (fs::path(dir) / name).string() : std::string(); };
  p.map = has("map.pcd");
  if (p.map.empty()) p.map = has("map.ply");
  p.map_nvdb = has("map.nvdb");
  p.scans = has("scans");
  p.odometry = has("odometry.tum");
  p.groundtruth = has("groundtruth.tum");
  p.rig = has("rig.yaml");
  if (p.scans.empty()) throw IoError(dir, "dataset folder has no scans/ subfolder");
  if (p.map.empty() && p.map_nvdb.empty()) throw IoError(dir, "dataset folder has no map.pcd / map.nvdb");
  return p;
}

std::vector<double> scanStamps(std::size_t n, const std::vector<const Trajectory*>& cands, double rate_hz) {
  for (const auto* t : cands)
    if (t && t->size() == n) {
      std::vector<double> s;
      for (const auto& p : *t) s.push_back(p.stamp);
      return s;
    }
  std::vector<double> s(n);
  const double dt = rate_hz > 0 ? 1.0 / rate_hz : 0.1;
  for (std::size_t k = 0; k < n; ++k) s[k] = double(k) * dt;
  return s;
}

std::size_t residentBytes() {
  std::ifstream f("/proc/self/statm");
  std::size_t size = 0, resident = 0;
  if (!(f >> size >> resident)) return 0;
  return resident * std::size_t(::sysconf(_SC_PAGESIZE));
}

std::size_t peakResidentBytes() {
  rusage u{};
  if (::getrusage(RUSAGE_SELF, &u) != 0) return 0;
  return std::size_t(u.ru_maxrss) * 1024;
}

}  // namespace vdbloc::cli
