// vdbloc info FILE [--json] [--backends]: what a point-cloud or trajectory file holds (kind, point
// count, fields, encoding, bounds; or poses, time span, path length). Other file kinds (.nvdb
// maps, ...) plug in through info_handlers.hpp.
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "command.hpp"
#include "file_kind.hpp"
#include "info_handlers.hpp"
#include "vdbloc/core/backend.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/io/trajectory_io.hpp"

namespace {
using namespace vdbloc;

using cli::looksLikeTrajectory;
using cli::lowerExt;

nlohmann::json vec3(const Eigen::Vector3d& v) { return nlohmann::json::array({v.x(), v.y(), v.z()}); }

void cloudInfo(const std::string& path, bool json) {
  ReadOptions o;
  o.non_finite = NonFinitePolicy::Keep;  // report them instead of failing
  o.allow_empty = true;
  CloudFileInfo fi;
  const PointCloud c = readPointCloud(path, o, &fi);
  std::size_t non_finite = 0;
  Eigen::Vector3d mn = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity()), mx = -mn;
  for (const auto& p : c.points) {
    if (!p.head<3>().allFinite()) { ++non_finite; continue; }
    mn = mn.cwiseMin(p.head<3>().cast<double>());
    mx = mx.cwiseMax(p.head<3>().cast<double>());
  }
  const bool have_bounds = c.size() > non_finite;
  if (json) {
    nlohmann::json fields = nlohmann::json::array();
    for (const auto& f : fi.fields)
      fields.push_back({{"name", f.name}, {"type", std::string(1, f.type)}, {"size", f.size}, {"count", f.count}});
    nlohmann::json j{{"file", path},
                     {"kind", "point_cloud"},
                     {"format", toString(fi.format)},
                     {"encoding", toString(fi.encoding)},
                     {"points", c.size()},
                     {"width", fi.width},
                     {"height", fi.height},
                     {"non_finite", non_finite},
                     {"fields", fields},
                     {"attributes", c.fieldNames()},
                     {"bytes", fi.file_bytes}};
    if (!fi.version.empty()) j["version"] = fi.version;
    if (have_bounds) j["bounds"] = {{"min", vec3(mn)}, {"max", vec3(mx)}, {"extent", vec3(mx - mn)}};
    else j["bounds"] = nullptr;
    std::cout << j.dump() << "\n";
    return;
  }
  std::string fl;
  for (const auto& f : fi.fields)
    fl += fmt::format("{}({}{}{}) ", f.name, f.type, f.size, f.count == 1 ? "" : fmt::format("x{}", f.count));
  std::string at;
  for (const auto& a : c.fieldNames()) at += a + " ";
  std::cout << fmt::format("file:       {}\n", path)
            << fmt::format("kind:       point cloud\n")
            << fmt::format("format:     {} ({}){}\n", toString(fi.format), toString(fi.encoding),
                           fi.version.empty() ? "" : ", version " + fi.version)
            << fmt::format("points:     {}", c.size())
            << (fi.height > 1 ? fmt::format(" (organized {} x {})", fi.width, fi.height) : std::string())
            << (non_finite ? fmt::format(", {} non-finite", non_finite) : std::string()) << "\n"
            << fmt::format("fields:     {}\n", fl)
            << fmt::format("attributes: {}\n", at);
  if (have_bounds)
    std::cout << fmt::format("bounds:     min ({:.3f}, {:.3f}, {:.3f})  max ({:.3f}, {:.3f}, {:.3f})  extent "
                             "({:.3f}, {:.3f}, {:.3f}) m\n",
                             mn.x(), mn.y(), mn.z(), mx.x(), mx.y(), mx.z(), mx.x() - mn.x(), mx.y() - mn.y(),
                             mx.z() - mn.z());
  std::cout << fmt::format("size:       {} bytes\n", fi.file_bytes);
}

void trajectoryInfo(const std::string& path, bool json) {
  const TrajectoryFormat f = detectTrajectoryFormat(path);
  TrajectoryReadOptions o;
  o.format = f;
  const Trajectory t = readTrajectory(path, o);
  Eigen::Vector3d mn = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity()), mx = -mn;
  for (const auto& p : t) {
    mn = mn.cwiseMin(p.T.translation());
    mx = mx.cwiseMax(p.T.translation());
  }
  const double t0 = t.front().stamp, t1 = t.back().stamp, len = pathLength(t);
  if (json) {
    nlohmann::json j{{"file", path},           {"kind", "trajectory"},  {"format", toString(f)},
                     {"poses", t.size()},      {"t_start", t0},         {"t_end", t1},
                     {"duration_s", t1 - t0},  {"path_length_m", len},
                     {"bounds", {{"min", vec3(mn)}, {"max", vec3(mx)}}}};
    if (f == TrajectoryFormat::Kitti) j["stamps"] = "index (KITTI files have none)";
    std::cout << j.dump() << "\n";
    return;
  }
  std::cout << fmt::format("file:        {}\nkind:        trajectory\nformat:      {}\nposes:       {}\n", path,
                           toString(f), t.size())
            << fmt::format("time:        {:.6f} .. {:.6f} s ({:.3f} s){}\n", t0, t1, t1 - t0,
                           f == TrajectoryFormat::Kitti ? " (KITTI: stamps are line indices)" : "")
            << fmt::format("path length: {:.3f} m\n", len)
            << fmt::format("bounds:      min ({:.3f}, {:.3f}, {:.3f})  max ({:.3f}, {:.3f}, {:.3f}) m\n", mn.x(),
                           mn.y(), mn.z(), mx.x(), mx.y(), mx.z());
}

/// A `vdbloc sim` dataset folder (docs/sim.md): map.pcd, scans/NNNNNN.pcd, groundtruth.tum,
/// odometry.tum, rig.yaml. Headers only (fast); scans and poses must agree in number.
void datasetInfo(const std::string& dir, bool json) {
  namespace fs = std::filesystem;
  const fs::path d(dir);
  nlohmann::json j{{"file", dir}, {"kind", "dataset"}};
  std::vector<std::string> problems;
  if (fs::exists(d / "map.pcd")) {
    const CloudFileInfo m = inspectPointCloud((d / "map.pcd").string());
    j["map"] = {{"points", m.points_in_file}, {"encoding", toString(m.encoding)}};
  } else {
    problems.push_back("no map.pcd");
  }
  std::size_t nscans = 0;
  std::string first_scan;
  if (fs::is_directory(d / "scans")) {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(d / "scans"))
      if (e.is_regular_file() && cloudFormatFromPath(e.path().string()) != CloudFormat::Auto)
        names.push_back(e.path().string());
    std::sort(names.begin(), names.end());
    nscans = names.size();
    if (!names.empty()) {
      const CloudFileInfo s0 = inspectPointCloud(names.front());
      std::vector<std::string> fields;
      for (const auto& f : s0.fields) fields.push_back(f.name);
      j["scans"] = {{"count", nscans}, {"first", fs::path(names.front()).filename().string()},
                    {"first_points", s0.points_in_file}, {"fields", fields}};
    } else {
      j["scans"] = {{"count", 0}};
    }
  } else {
    problems.push_back("no scans/ folder");
  }
  for (const char* t : {"groundtruth.tum", "odometry.tum"}) {
    if (!fs::exists(d / t)) { problems.push_back(std::string("no ") + t); continue; }
    const Trajectory tr = readTrajectory((d / t).string());
    const std::string key = std::string(t).substr(0, std::string(t).find('.'));
    j[key] = {{"poses", tr.size()}, {"duration_s", tr.back().stamp - tr.front().stamp}, {"path_length_m", pathLength(tr)}};
    if (nscans && tr.size() != nscans)
      problems.push_back(fmt::format("{} has {} poses for {} scans", t, tr.size(), nscans));
  }
  j["rig"] = fs::exists(d / "rig.yaml");
  if (!fs::exists(d / "rig.yaml")) problems.push_back("no rig.yaml");
  j["consistent"] = problems.empty();
  j["problems"] = problems;
  if (json) {
    std::cout << j.dump() << "\n";
    return;
  }
  std::cout << fmt::format("folder:      {}\nkind:        dataset (vdbloc sim layout)\n", dir);
  if (j.contains("map")) std::cout << fmt::format("map.pcd:     {} points ({})\n", j["map"]["points"].get<std::size_t>(), j["map"]["encoding"].get<std::string>());
  if (j.contains("scans")) std::cout << fmt::format("scans/:      {} files{}\n", nscans, nscans ? fmt::format(", first {} with {} points", j["scans"]["first"].get<std::string>(), j["scans"]["first_points"].get<std::size_t>()) : "");
  for (const char* k : {"groundtruth", "odometry"})
    if (j.contains(k))
      std::cout << fmt::format("{:<12} {} poses, {:.3f} s, path {:.3f} m\n", std::string(k) + ".tum:", j[k]["poses"].get<std::size_t>(),
                               j[k]["duration_s"].get<double>(), j[k]["path_length_m"].get<double>());
  std::cout << fmt::format("rig.yaml:    {}\n", fs::exists(d / "rig.yaml") ? "present" : "missing");
  for (const auto& p : problems) std::cout << "problem:     " << p << "\n";
}

void setup(CLI::App& app) {
  auto* cmd = app.add_subcommand("info", "Print what a point-cloud, trajectory (or map) file holds");
  auto file = std::make_shared<std::string>();
  auto json = std::make_shared<bool>(false);
  auto backends = std::make_shared<bool>(false);
  cmd->add_option("FILE", *file, "Point cloud (.pcd .ply .bin .csv .xyz .txt), trajectory (.tum .kitti .txt), "
                                 "a `vdbloc sim` dataset folder, or another registered kind");
  cmd->add_flag("--json", *json, "Print one JSON object on stdout");
  cmd->add_flag("--backends", *backends, "Also/only describe the compute backends");
  cmd->callback([file, json, backends] {
    if (*backends && file->empty()) {
      std::cout << describeBackends();
      return;
    }
    if (file->empty()) throw InvalidInput("info: FILE is required (or --backends)");
    const std::string& path = *file;
    std::error_code ec;
    if (!std::filesystem::exists(path, ec)) throw IoError(path, "no such file");
    if (std::filesystem::is_directory(path, ec)) {
      datasetInfo(path, *json);
      return;
    }
    const std::string ext = lowerExt(path);
    for (const auto& [e, fn] : cli::infoHandlers())
      if (e == ext && fn(path, *json)) return;
    if (looksLikeTrajectory(path)) {
      trajectoryInfo(path, *json);
    } else if (cloudFormatFromPath(path) != CloudFormat::Auto) {
      cloudInfo(path, *json);
    } else {
      std::string known = ".pcd .ply .bin .csv .xyz .txt .tum .kitti";
      for (const auto& h : cli::infoHandlers()) known += " " + h.first;
      throw IoError(path, "unknown file type '" + ext + "' (known: " + known + ")");
    }
    if (*backends) std::cout << describeBackends();
  });
}
VDBLOC_REGISTER_COMMAND("info", setup);
}  // namespace
