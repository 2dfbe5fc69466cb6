// vdbloc register SOURCE TARGET --method M --backend B [--voxel M] [--init X Y Z ROLL PITCH YAW]
//                 [--config F] [--json]: aligns two point clouds (or a cloud to a MAP.nvdb).
#include <nlohmann/json.hpp>

#include <cmath>
#include <iostream>

#include "command.hpp"
#include "file_kind.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/filters.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/map/level_set_map.hpp"
#include "vdbloc/registration/level_set_field.hpp"
#include "vdbloc/registration/registration.hpp"

namespace {
struct Options {
  std::string source, target, method = "gicp", backend = "cpu", config;
  double voxel = 0.0;
  std::vector<double> init;
  bool json = false;
};

nlohmann::json matrixJson(const Eigen::MatrixXd& M) {
  nlohmann::json rows = nlohmann::json::array();
  for (Eigen::Index i = 0; i < M.rows(); ++i) {
    nlohmann::json r = nlohmann::json::array();
    for (Eigen::Index j = 0; j < M.cols(); ++j) r.push_back(M(i, j));
    rows.push_back(r);
  }
  return rows;
}

void run(const Options& o) {
  using namespace vdbloc;
  RegistrationSettings s;
  if (!o.config.empty()) s = loadRegistrationSettings(o.config, s);
  // explicit flags override the config file
  s.method = parseRegistrationMethod(o.method);
  s.backend = parseBackend(o.backend);
  Pose3 init = Pose3::Identity();
  if (!o.init.empty()) {
    if (o.init.size() != 6) throw InvalidInput("--init takes 6 numbers: X Y Z ROLL PITCH YAW (m, rad)");
    for (double v : o.init)
      if (!std::isfinite(v)) throw InvalidInput("--init: values must be finite");
    init = poseFromXYZRPY(o.init[0], o.init[1], o.init[2], o.init[3], o.init[4], o.init[5]);
  }
  if (o.voxel < 0 || !std::isfinite(o.voxel)) throw InvalidInput("--voxel must be >= 0 (metres)");
  PointCloud source = readPointCloud(o.source);
  if (o.voxel > 0) source = voxelDownsample(source, o.voxel);

  Registration reg(s);
  const bool target_is_map = cli::lowerExt(o.target) == ".nvdb";
  if (target_is_map) {
    const LevelSetMap map = LevelSetMap::load(o.target);
    if (s.method == RegistrationMethod::Direct) {
      reg.setTarget(std::make_shared<LevelSetDistanceField>(map));
    } else {
      PointCloud pts = map.points();
      if (o.voxel > 0) pts = voxelDownsample(pts, o.voxel);
      reg.setTarget(pts);
    }
  } else {
    if (s.method == RegistrationMethod::Direct)
      throw InvalidInput(o.target + ": method 'direct' needs a level-set map (MAP.nvdb) as TARGET");
    PointCloud target = readPointCloud(o.target);
    if (o.voxel > 0) target = voxelDownsample(target, o.voxel);
    reg.setTarget(target);
  }
  RegistrationResult r = reg.align(source, init);
  r.milliseconds["target"] = reg.targetBuildMilliseconds();

  const Eigen::Matrix4d T = r.T_target_source.matrix();
  if (!o.json) {
    const auto x = poseToXYZRPY(r.T_target_source);
    std::printf("%s on %s: %s after %d iterations, inliers %.1f %%, fitness %.6g, rmse %.4f m%s\n",
                toString(r.method), toString(r.backend), r.converged ? "converged" : "NOT converged", r.iterations,
                100.0 * r.inlier_ratio, r.fitness, r.rmse, r.degeneracy.degenerate ? ", DEGENERATE" : "");
    std::printf("T_target_source: x %.4f y %.4f z %.4f roll %.4f pitch %.4f yaw %.4f (m, rad)\n", x(0), x(1), x(2),
                x(3), x(4), x(5));
    for (int i = 0; i < 4; ++i) std::printf("  %12.8f %12.8f %12.8f %12.8f\n", T(i, 0), T(i, 1), T(i, 2), T(i, 3));
    for (const auto& kv : r.milliseconds) std::printf("  %s: %.2f ms\n", kv.first.c_str(), kv.second);
    return;
  }
  nlohmann::json j;
  j["T_target_source"] = nlohmann::json::array();
  for (int i = 0; i < 4; ++i)
    for (int k = 0; k < 4; ++k) j["T_target_source"].push_back(T(i, k));
  j["method"] = toString(r.method);
  j["backend"] = toString(r.backend);
  j["converged"] = r.converged;
  j["iterations"] = r.iterations;
  j["num_source_points"] = r.num_source_points;
  j["num_inliers"] = r.num_inliers;
  j["inlier_ratio"] = r.inlier_ratio;
  j["fitness"] = r.fitness;
  j["rmse"] = r.rmse;
  j["covariance"] = matrixJson(r.covariance);
  j["hessian"] = matrixJson(r.H);
  nlohmann::json dg;
  dg["degenerate"] = r.degeneracy.degenerate;
  dg["condition_ratio"] = r.degeneracy.condition_ratio;
  dg["rotation_scale_m"] = r.degeneracy.rotation_scale_m;
  dg["eigenvalues"] = std::vector<double>(r.degeneracy.eigenvalues.data(),
                                          r.degeneracy.eigenvalues.data() + r.degeneracy.num_free);
  dg["weak_directions"] = nlohmann::json::array();
  for (const auto& v : r.degeneracy.weak_directions) dg["weak_directions"].push_back(std::vector<double>(v.data(), v.data() + 6));
  dg["twist_order"] = {"tx", "ty", "tz", "rx", "ry", "rz"};
  j["degeneracy"] = dg;
  j["degenerate_directions"] = dg["weak_directions"];
  j["milliseconds"] = r.milliseconds;
  std::cout << j.dump() << "\n";
}

void setup(CLI::App& app) {
  auto o = std::make_shared<Options>();
  auto* cmd = app.add_subcommand("register", "Align SOURCE to TARGET (point cloud or MAP.nvdb): ICP, GICP, NDT, direct");
  cmd->add_option("SOURCE", o->source, "Source point cloud (.pcd .ply .bin .xyz ...)")->required();
  cmd->add_option("TARGET", o->target, "Target point cloud, or a level-set map .nvdb (needed by --method direct)")
      ->required();
  cmd->add_option("--method", o->method, "icp | icp-plane | gicp | ndt | direct")->capture_default_str();
  cmd->add_option("--backend", o->backend, "cpu | cuda | vulkan | auto")->capture_default_str();
  cmd->add_option("--voxel", o->voxel, "Voxel-downsample both clouds first [m] (0 = off)");
  cmd->add_option("--init", o->init, "Initial T_target_source: X Y Z ROLL PITCH YAW (m, rad)")->expected(6);
  cmd->add_option("--config", o->config, "YAML registration settings (keys = RegistrationSettings fields)");
  cmd->add_flag("--json", o->json, "Print one JSON object");
  cmd->callback([o] { run(*o); });
}
VDBLOC_REGISTER_COMMAND("register", setup);
}  // namespace
