// YAML settings of the registration module: keys equal the field names of RegistrationSettings.
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <fstream>

#include "vdbloc/core/errors.hpp"
#include "vdbloc/registration/registration.hpp"

namespace vdbloc {

namespace {
NdtNeighbors parseNeighbors(const std::string& v, const std::string& path) {
  if (v == "direct1" || v == "1") return NdtNeighbors::Direct1;
  if (v == "direct7" || v == "7") return NdtNeighbors::Direct7;
  if (v == "direct27" || v == "27") return NdtNeighbors::Direct27;
  throw ConfigError(path + ": ndt_neighbors must be direct1|direct7|direct27, got '" + v + "'");
}
}  // namespace

RegistrationSettings loadRegistrationSettings(const std::string& path, const RegistrationSettings& defaults) {
  {
    std::ifstream f(path);
    if (!f) throw IoError(path, "cannot open registration settings");
  }
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const std::exception& e) {
    throw ConfigError(path + ": " + e.what());
  }
  RegistrationSettings s = defaults;
  if (root.IsNull()) return s;
  if (!root.IsMap()) throw ConfigError(path + ": expected a mapping of registration settings");
  // a nested "registration:" block is accepted too
  if (root["registration"] && root.size() == 1) root = root["registration"];
  for (const auto& kv : root) {
    const std::string k = kv.first.as<std::string>();
    const YAML::Node& v = kv.second;
    try {
      if (k == "method") s.method = parseRegistrationMethod(v.as<std::string>());
      else if (k == "backend") s.backend = parseBackend(v.as<std::string>());
      else if (k == "num_threads") s.num_threads = v.as<int>();
      else if (k == "max_iterations") s.max_iterations = v.as<int>();
      else if (k == "translation_eps_m") s.translation_eps_m = v.as<double>();
      else if (k == "rotation_eps_rad") s.rotation_eps_rad = v.as<double>();
      else if (k == "lm_initial_lambda") s.lm_initial_lambda = v.as<double>();
      else if (k == "lm_max_inner_iterations") s.lm_max_inner_iterations = v.as<int>();
      else if (k == "dof") {
        if (v.IsScalar()) {
          const std::string d = v.as<std::string>();
          if (d == "planar") s.dof = DofMask::planar();
          else if (d == "all") s.dof = DofMask::all();
          else throw ConfigError(path + ": dof must be 'all', 'planar' or a list of 6 booleans");
        } else {
          if (!v.IsSequence() || v.size() != 6) throw ConfigError(path + ": dof must be a list of 6 booleans");
          for (std::size_t i = 0; i < 6; ++i) s.dof.free[i] = v[i].as<bool>();
        }
      } else if (k == "max_correspondence_distance_m") s.max_correspondence_distance_m = v.as<double>();
      else if (k == "num_neighbors") s.num_neighbors = v.as<int>();
      else if (k == "gicp_plane_epsilon") s.gicp_plane_epsilon = v.as<double>();
      else if (k == "robust_kernel") s.robust_kernel = parseRobustKernel(v.as<std::string>());
      else if (k == "robust_scale") s.robust_scale = v.as<double>();
      else if (k == "ndt_resolution_m") s.ndt_resolution_m = v.as<double>();
      else if (k == "ndt_resolutions_m") s.ndt_resolutions_m = v.as<std::vector<double>>();
      else if (k == "ndt_outlier_ratio") s.ndt_outlier_ratio = v.as<double>();
      else if (k == "ndt_min_points_per_voxel") s.ndt_min_points_per_voxel = v.as<int>();
      else if (k == "ndt_covariance_min_eigen_ratio") s.ndt_covariance_min_eigen_ratio = v.as<double>();
      else if (k == "ndt_neighbors") s.ndt_neighbors = parseNeighbors(v.as<std::string>(), path);
      else if (k == "ndt_direct1_warm_start") s.ndt_direct1_warm_start = v.as<bool>();
      else if (k == "direct_max_distance_m") s.direct_max_distance_m = v.as<double>();
      else if (k == "degeneracy_ratio") s.degeneracy_ratio = v.as<double>();
      else throw ConfigError(path + ": unknown registration key '" + k + "'");
    } catch (const YAML::Exception& e) {
      throw ConfigError(path + ": bad value for '" + k + "': " + e.what());
    } catch (const InvalidInput& e) {
      throw ConfigError(path + ": " + e.what());
    }
  }
  if (s.max_iterations < 1) throw ConfigError(path + ": max_iterations must be >= 1");
  if (!(s.ndt_resolution_m > 0)) throw ConfigError(path + ": ndt_resolution_m must be > 0");
  if (s.dof.count() == 0) throw ConfigError(path + ": dof locks every degree of freedom");
  // NaN or negative distances and tolerances used to pass and end in "NOT converged, inliers 0 %".
  auto need = [&](bool ok, const char* what) {
    if (!ok) throw ConfigError(path + ": " + what);
  };
  need(s.max_correspondence_distance_m > 0, "max_correspondence_distance_m must be > 0");
  need(s.translation_eps_m >= 0 && s.rotation_eps_rad >= 0, "translation_eps_m and rotation_eps_rad must be >= 0");
  need(s.lm_initial_lambda >= 0 && std::isfinite(s.lm_initial_lambda), "lm_initial_lambda must be finite and >= 0");
  need(s.lm_max_inner_iterations >= 1, "lm_max_inner_iterations must be >= 1");
  need(s.num_neighbors >= 3, "num_neighbors must be >= 3");
  need(s.gicp_plane_epsilon > 0 && s.gicp_plane_epsilon <= 1, "gicp_plane_epsilon must lie in (0, 1]");
  need(s.robust_scale > 0, "robust_scale must be > 0");
  for (double r : s.ndt_resolutions_m) need(r > 0 && std::isfinite(r), "ndt_resolutions_m entries must be finite and > 0");
  need(s.ndt_outlier_ratio >= 0 && s.ndt_outlier_ratio < 1, "ndt_outlier_ratio must lie in [0, 1)");
  need(s.ndt_min_points_per_voxel >= 1, "ndt_min_points_per_voxel must be >= 1");
  need(s.ndt_covariance_min_eigen_ratio >= 0 && s.ndt_covariance_min_eigen_ratio <= 1,
       "ndt_covariance_min_eigen_ratio must lie in [0, 1]");
  need(s.direct_max_distance_m > 0, "direct_max_distance_m must be > 0");
  need(s.degeneracy_ratio >= 0 && s.degeneracy_ratio < 1, "degeneracy_ratio must lie in [0, 1)");
  return s;
}

}  // namespace vdbloc
