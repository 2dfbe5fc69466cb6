// LocalizerConfig: defaults, enum names, YAML load/save (keys = field names, unknown keys rejected).
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <unistd.h>

#include "io/io_util.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/localization/localizer.hpp"
#include "vdbloc/raycast/virtual_scanner.hpp"

namespace vdbloc {

namespace {
std::string lower(std::string_view s) {
  std::string o(s);
  std::transform(o.begin(), o.end(), o.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return o;
}
}  // namespace

SubmapMode parseSubmapMode(std::string_view name) {
  const auto n = lower(name);
  if (n == "raycast") return SubmapMode::Raycast;
  if (n == "radius") return SubmapMode::Radius;
  if (n == "whole" || n == "whole_map" || n == "map") return SubmapMode::Whole;
  throw InvalidInput("unknown submap mode '" + std::string(name) + "' (known: raycast, radius, whole)");
}

const char* toString(SubmapMode m) noexcept {
  switch (m) {
    case SubmapMode::Raycast: return "raycast";
    case SubmapMode::Radius: return "radius";
    case SubmapMode::Whole: return "whole";
  }
  return "?";
}

const char* toString(LocalizationStatus s) noexcept {
  switch (s) {
    case LocalizationStatus::Ok: return "ok";
    case LocalizationStatus::Rejected: return "rejected";
    case LocalizationStatus::Recovered: return "recovered";
    case LocalizationStatus::Lost: return "lost";
  }
  return "?";
}

std::string gateFlagsToString(std::uint32_t f) {
  static const std::pair<std::uint32_t, const char*> names[] = {
      {kGateNotConverged, "not_converged"}, {kGateInlierRatio, "inlier_ratio"}, {kGateRmse, "rmse"},
      {kGateCovariance, "covariance"},      {kGateJump, "jump"},                {kGateOscillation, "oscillation"},
      {kGateTimeBudget, "time_budget"},     {kGateTooFewPoints, "too_few_points"}, {kGateDegenerate, "degenerate"},
      {kGateFitDrop, "fit_drop"}};
  std::string s;
  for (const auto& [bit, name] : names)
    if (f & bit) s += (s.empty() ? "" : ",") + std::string(name);
  return s.empty() ? "none" : s;
}

RegistrationSettings LocalizerConfig::defaultRegistration() {
  RegistrationSettings r;
  r.method = RegistrationMethod::Gicp;
  r.max_iterations = 30;
  r.max_correspondence_distance_m = 1.0;
  r.num_neighbors = 10;
  r.translation_eps_m = 1e-3;
  r.rotation_eps_rad = 0.05 * 3.14159265358979 / 180.0;
  r.ndt_resolution_m = 1.0;
  r.direct_max_distance_m = 0.5;
  return r;
}

namespace {

// One table drives both load and save, so the YAML keys are the field names by construction.
struct Field {
  std::function<void(const YAML::Node&, LocalizerConfig&)> read;
  std::function<void(const LocalizerConfig&, YAML::Emitter&)> write;
};

template <typename T>
Field plain(T LocalizerConfig::*m) {
  return {[m](const YAML::Node& n, LocalizerConfig& c) { c.*m = n.as<T>(); },
          [m](const LocalizerConfig& c, YAML::Emitter& e) { e << YAML::Value << c.*m; }};
}

const std::map<std::string, Field>& fields() {
  static const std::map<std::string, Field> f = {
      {"scan_voxel_m", plain(&LocalizerConfig::scan_voxel_m)},
      {"scan_min_range_m", plain(&LocalizerConfig::scan_min_range_m)},
      {"scan_max_range_m", plain(&LocalizerConfig::scan_max_range_m)},
      {"min_scan_points", plain(&LocalizerConfig::min_scan_points)},
      {"use_odometry", plain(&LocalizerConfig::use_odometry)},
      {"constant_velocity", plain(&LocalizerConfig::constant_velocity)},
      {"submap",
       {[](const YAML::Node& n, LocalizerConfig& c) { c.submap = parseSubmapMode(n.as<std::string>()); },
        [](const LocalizerConfig& c, YAML::Emitter& e) { e << YAML::Value << toString(c.submap); }}},
      {"submap_radius_m", plain(&LocalizerConfig::submap_radius_m)},
      {"submap_voxel_m", plain(&LocalizerConfig::submap_voxel_m)},
      {"submap_refresh_m", plain(&LocalizerConfig::submap_refresh_m)},
      {"submap_refresh_deg", plain(&LocalizerConfig::submap_refresh_deg)},
      {"raycast_beam_stride", plain(&LocalizerConfig::raycast_beam_stride)},
      {"raycast_column_stride", plain(&LocalizerConfig::raycast_column_stride)},
      {"raycast_max_brushes", plain(&LocalizerConfig::raycast_max_brushes)},
      {"map_voxel_m", plain(&LocalizerConfig::map_voxel_m)},
      {"require_converged", plain(&LocalizerConfig::require_converged)},
      {"fit_inlier_distance_m", plain(&LocalizerConfig::fit_inlier_distance_m)},
      {"min_inlier_ratio", plain(&LocalizerConfig::min_inlier_ratio)},
      {"max_rmse_m", plain(&LocalizerConfig::max_rmse_m)},
      {"max_position_std_m", plain(&LocalizerConfig::max_position_std_m)},
      {"max_jump_m", plain(&LocalizerConfig::max_jump_m)},
      {"max_jump_deg", plain(&LocalizerConfig::max_jump_deg)},
      {"oscillation_count", plain(&LocalizerConfig::oscillation_count)},
      {"oscillation_min_m", plain(&LocalizerConfig::oscillation_min_m)},
      {"time_budget_ms", plain(&LocalizerConfig::time_budget_ms)},
      {"reject_over_budget", plain(&LocalizerConfig::reject_over_budget)},
      {"reject_degenerate", plain(&LocalizerConfig::reject_degenerate)},
      {"rejected_std_growth_m", plain(&LocalizerConfig::rejected_std_growth_m)},
      {"fit_drop_margin", plain(&LocalizerConfig::fit_drop_margin)},
      {"fit_history", plain(&LocalizerConfig::fit_history)},
      {"fit_history_min", plain(&LocalizerConfig::fit_history_min)},
      {"max_consecutive_rejections", plain(&LocalizerConfig::max_consecutive_rejections)},
      {"search_radius_m", plain(&LocalizerConfig::search_radius_m)},
      {"search_step_m", plain(&LocalizerConfig::search_step_m)},
      {"search_yaw_range_deg", plain(&LocalizerConfig::search_yaw_range_deg)},
      {"search_yaw_step_deg", plain(&LocalizerConfig::search_yaw_step_deg)},
      {"search_range_tolerance_m", plain(&LocalizerConfig::search_range_tolerance_m)},
      {"search_refine_top_k", plain(&LocalizerConfig::search_refine_top_k)},
      {"search_rays", plain(&LocalizerConfig::search_rays)},
      {"search_keep", plain(&LocalizerConfig::search_keep)},
      {"search_growth", plain(&LocalizerConfig::search_growth)},
      {"search_max_levels", plain(&LocalizerConfig::search_max_levels)},
      {"search_max_radius_m", plain(&LocalizerConfig::search_max_radius_m)},
      {"search_max_step_m", plain(&LocalizerConfig::search_max_step_m)},
      {"search_keep_growth", plain(&LocalizerConfig::search_keep_growth)},
      {"min_search_score", plain(&LocalizerConfig::min_search_score)},
      {"recovery_min_inlier_ratio", plain(&LocalizerConfig::recovery_min_inlier_ratio)},
      {"recovery_fit_margin", plain(&LocalizerConfig::recovery_fit_margin)},
      {"recovery_relax_attempts", plain(&LocalizerConfig::recovery_relax_attempts)},
      {"recovery_confirm_scans", plain(&LocalizerConfig::recovery_confirm_scans)},
      {"search_terrain_z", plain(&LocalizerConfig::search_terrain_z)},
      {"search_terrain_probe_m", plain(&LocalizerConfig::search_terrain_probe_m)},
      {"global_search", plain(&LocalizerConfig::global_search)},
      {"global_search_step_m", plain(&LocalizerConfig::global_search_step_m)},
      {"global_search_yaw_step_deg", plain(&LocalizerConfig::global_search_yaw_step_deg)},
      {"global_search_z_m", plain(&LocalizerConfig::global_search_z_m)},
      {"backend",
       {[](const YAML::Node& n, LocalizerConfig& c) { c.backend = parseBackend(n.as<std::string>()); },
        [](const LocalizerConfig& c, YAML::Emitter& e) { e << YAML::Value << toString(c.backend); }}},
  };
  return f;
}

void validate(const LocalizerConfig& c, const std::string& where) {
  auto bad = [&](const std::string& what) { throw ConfigError(where + ": " + what); };
  if (!(c.scan_voxel_m >= 0)) bad("scan_voxel_m must be >= 0");
  if (!(c.scan_min_range_m >= 0) || !(c.scan_max_range_m > c.scan_min_range_m))
    bad("need 0 <= scan_min_range_m < scan_max_range_m");
  if (!(c.submap_radius_m > 0)) bad("submap_radius_m must be > 0");
  if (!(c.submap_voxel_m >= 0) || !(c.map_voxel_m >= 0)) bad("submap_voxel_m and map_voxel_m must be >= 0");
  if (c.raycast_beam_stride < 1 || c.raycast_column_stride < 1) bad("raycast strides must be >= 1");
  if (c.raycast_max_brushes < 1 || c.raycast_max_brushes > RaycastSettings::kMaxBrushesUpperBound)
    bad("raycast_max_brushes must be in 1.." + std::to_string(RaycastSettings::kMaxBrushesUpperBound));
  if (!(c.min_inlier_ratio >= 0 && c.min_inlier_ratio <= 1)) bad("min_inlier_ratio must lie in [0, 1]");
  if (!(c.fit_inlier_distance_m > 0)) bad("fit_inlier_distance_m must be > 0");
  if (!(c.max_rmse_m > 0) || !(c.max_position_std_m > 0)) bad("max_rmse_m and max_position_std_m must be > 0");
  if (!(c.max_jump_m > 0) || !(c.max_jump_deg > 0)) bad("max_jump_m and max_jump_deg must be > 0");
  if (c.oscillation_count < 1) bad("oscillation_count must be >= 1");
  if (!(c.time_budget_ms > 0)) bad("time_budget_ms must be > 0");
  if (c.max_consecutive_rejections < 1) bad("max_consecutive_rejections must be >= 1");
  if (!(c.fit_drop_margin >= 0 && c.fit_drop_margin <= 1) || !(c.recovery_fit_margin >= 0 && c.recovery_fit_margin <= 1))
    bad("fit_drop_margin and recovery_fit_margin must lie in [0, 1]");
  if (c.fit_history < 1 || c.fit_history > 1000 || c.fit_history_min < 1) bad("need 1 <= fit_history <= 1000 and fit_history_min >= 1");
  if (c.recovery_relax_attempts < 0 || c.recovery_confirm_scans < 0) bad("recovery_relax_attempts and recovery_confirm_scans must be >= 0");
  if (!(c.search_terrain_probe_m >= 0)) bad("search_terrain_probe_m must be >= 0");
  if (!(c.search_radius_m >= 0) || !(c.search_step_m > 0)) bad("need search_radius_m >= 0 and search_step_m > 0");
  if (!(c.search_yaw_range_deg >= 0) || !(c.search_yaw_step_deg > 0)) bad("need search_yaw_range_deg >= 0, search_yaw_step_deg > 0");
  if (!(c.search_range_tolerance_m > 0)) bad("search_range_tolerance_m must be > 0");
  if (c.search_refine_top_k < 1 || c.search_rays < 10 || c.search_keep < 1) bad("search_refine_top_k >= 1, search_keep >= 1, search_rays >= 10");
  if (!(c.search_growth >= 1) || c.search_max_levels < 0) bad("search_growth >= 1 and search_max_levels >= 0");
  if (!(c.search_max_radius_m >= c.search_radius_m) || !(c.search_max_step_m >= c.search_step_m) || c.search_keep_growth < 0)
    bad("need search_max_radius_m >= search_radius_m, search_max_step_m >= search_step_m, search_keep_growth >= 0");
  if (!(c.global_search_step_m > 0) || !(c.global_search_yaw_step_deg > 0)) bad("global search steps must be > 0");
}

}  // namespace

LocalizerConfig loadLocalizerConfig(const std::string& path, const LocalizerConfig& defaults) {
  if (!std::filesystem::exists(path)) throw IoError(path, "config file not found");
  io_detail::rejectDirectory(path, "a config file");
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::Exception& e) {
    throw ConfigError(path + ": cannot parse YAML: " + e.what());
  }
  LocalizerConfig c = defaults;
  if (root.IsNull()) return c;
  if (!root.IsMap()) throw ConfigError(path + ": the top level must be a mapping of field names");
  for (const auto& kv : root) {
    const auto key = kv.first.as<std::string>();
    if (key == "registration") {
      // The registration block has RegistrationSettings' own keys: hand it to its loader.
      const auto tmp = (std::filesystem::temp_directory_path() /
                        ("vdbloc_reg_" + std::to_string(::getpid()) + ".yaml")).string();
      {
        YAML::Emitter e;
        e << kv.second;
        std::ofstream(tmp) << e.c_str() << "\n";
      }
      try {
        c.registration = loadRegistrationSettings(tmp, c.registration);
      } catch (const Error& e) {
        std::filesystem::remove(tmp);
        std::string msg = e.what();
        if (msg.rfind(tmp, 0) == 0) msg = msg.substr(tmp.size());
        throw ConfigError(path + ": registration" + msg);
      }
      std::filesystem::remove(tmp);
      continue;
    }
    const auto it = fields().find(key);
    if (it == fields().end()) throw ConfigError(path + ": unknown key '" + key + "'");
    try {
      it->second.read(kv.second, c);
    } catch (const YAML::Exception& e) {
      throw ConfigError(path + ": bad value for key '" + key + "': " + e.what());
    } catch (const InvalidInput& e) {
      throw ConfigError(path + ": bad value for key '" + key + "': " + e.what());
    }
  }
  validate(c, path);
  return c;
}

std::string toYaml(const LocalizerConfig& c) {
  YAML::Emitter e;
  e.SetDoublePrecision(9);
  e << YAML::BeginMap;
  for (const auto& [key, f] : fields()) {
    e << YAML::Key << key;
    f.write(c, e);
  }
  const auto& r = c.registration;
  e << YAML::Key << "registration" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "method" << YAML::Value << toString(r.method);
  e << YAML::Key << "backend" << YAML::Value << toString(r.backend);
  e << YAML::Key << "max_iterations" << YAML::Value << r.max_iterations;
  e << YAML::Key << "translation_eps_m" << YAML::Value << r.translation_eps_m;
  e << YAML::Key << "rotation_eps_rad" << YAML::Value << r.rotation_eps_rad;
  e << YAML::Key << "max_correspondence_distance_m" << YAML::Value << r.max_correspondence_distance_m;
  e << YAML::Key << "num_neighbors" << YAML::Value << r.num_neighbors;
  e << YAML::Key << "ndt_resolution_m" << YAML::Value << r.ndt_resolution_m;
  e << YAML::Key << "direct_max_distance_m" << YAML::Value << r.direct_max_distance_m;
  e << YAML::EndMap;
  e << YAML::EndMap;
  return std::string(e.c_str()) + "\n";
}

}  // namespace vdbloc
