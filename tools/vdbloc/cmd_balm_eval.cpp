// vdbloc balm-eval --scans DIR --poses F --out DIR: localization in a prior map built from real
// scans. The map is built from every other scan placed at its reference pose; each remaining scan
// is localized from its reference pose perturbed by up to (offset_m, offset_deg), and the result is
// compared with the reference pose ("agreement with the reference": the reference poses of
// balm_seq are LiDAR odometry with about 0.1 m noise, not ground truth).
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <random>

#include "command.hpp"
#include "dataset.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/filters.hpp"
#include "vdbloc/core/transform.hpp"
#include "vdbloc/eval/trajectory_metrics.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/io/trajectory_io.hpp"
#include "vdbloc/localization/localizer.hpp"

namespace fs = std::filesystem;

namespace {

struct Args {
  std::string scans, poses, out, config, method, submap = "radius", sensor = "vlp16";
  std::vector<std::string> offsets{"0.5:5", "1.0:10"};
  double map_voxel_m = 0.1, level_set_voxel_m = 0.1, success_m = 0.2, success_deg = 2.0, max_range_m = 80.0;
  int trials = 1;
  unsigned seed = 7;
};

void setup(CLI::App& app) {
  auto a = std::make_shared<Args>();
  auto* cmd = app.add_subcommand("balm-eval", "Localize every other real scan in a map built from the others (balm_seq)");
  cmd->add_option("--scans", a->scans, "Scan folder (scan_NNN.pcd)")->required();
  cmd->add_option("--poses", a->poses, "Reference poses T_world_lidar, one per scan (BALM poses.txt, TUM, KITTI)");
  cmd->add_option("--out", a->out, "Output folder (balm_eval.json)")->required();
  cmd->add_option("--config", a->config, "LocalizerConfig YAML");
  cmd->add_option("--method", a->method, "Override the registration method");
  cmd->add_option("--submap", a->submap, "Submap mode (radius by default: the scans are not from a known spinning model)")
      ->capture_default_str();
  cmd->add_option("--sensor", a->sensor, "Sensor model for raycast submaps / recovery")->capture_default_str();
  cmd->add_option("--offsets", a->offsets, "Perturbation levels METRES:DEGREES (start up to this far off)")->capture_default_str();
  cmd->add_option("--trials", a->trials, "Random starts per scan and level")->capture_default_str();
  cmd->add_option("--seed", a->seed, "Random seed")->capture_default_str();
  cmd->add_option("--map-voxel", a->map_voxel_m, "Voxel of the built map [m]")->capture_default_str();
  cmd->add_option("--level-set-voxel", a->level_set_voxel_m, "Voxel of the level set [m]")->capture_default_str();
  cmd->add_option("--max-range", a->max_range_m, "Map points farther than this from their scan's origin are dropped [m]")
      ->capture_default_str();
  cmd->add_option("--success-m", a->success_m, "Success threshold [m]")->capture_default_str();
  cmd->add_option("--success-deg", a->success_deg, "Success threshold [deg]")->capture_default_str();
  cmd->callback([a] {
    using namespace vdbloc;
    using Clock = std::chrono::steady_clock;
    // Options are checked before any scan is read: a bad one must not cost the map build.
    if (a->trials < 1) throw InvalidInput("balm-eval: --trials must be >= 1, got " + std::to_string(a->trials));
    if (!(a->success_m >= 0) || !std::isfinite(a->success_m) || !(a->success_deg >= 0) || !std::isfinite(a->success_deg))
      throw InvalidInput("balm-eval: --success-m and --success-deg must be finite and >= 0");
    std::vector<std::pair<double, double>> offsets;
    for (const auto& lv : a->offsets) {
      const auto c = lv.find(':');
      const std::string ms = c == std::string::npos ? "" : lv.substr(0, c), ds = c == std::string::npos ? "" : lv.substr(c + 1);
      char *me = nullptr, *de = nullptr;
      const double om = std::strtod(ms.c_str(), &me), od = std::strtod(ds.c_str(), &de);
      if (ms.empty() || ds.empty() || *me != '\0' || *de != '\0' || !std::isfinite(om) || !std::isfinite(od) || om < 0 ||
          od < 0)
        throw InvalidInput("balm-eval: --offsets wants METRES:DEGREES (finite, >= 0), got '" + lv + "'");
      offsets.emplace_back(om, od);
    }
    const auto files = cli::listScans(a->scans);
    if (files.size() < 2)
      throw InvalidInput(a->scans + ": balm-eval needs at least 2 scans (every other one builds the map), found " +
                         std::to_string(files.size()));
    std::string poses_path = a->poses.empty() ? (fs::path(a->scans) / "poses.txt").string() : a->poses;
    const auto ref = readTrajectory(poses_path);
    // Scans and poses are paired by position (the k-th scan file by name, the k-th pose), as in
    // `mapping accumulate`: more poses than scans (a subset of the scans with the full poses.txt)
    // used to pair them silently mismatched.
    if (ref.size() != files.size())
      throw InvalidInput(fmt::format("{}: {} poses for {} scans in {} (scans and poses are paired by position: give "
                                     "one pose per scan file, in the same order)",
                                     poses_path, ref.size(), files.size(), a->scans));
    LocalizerConfig cfg;
    if (!a->config.empty()) cfg = loadLocalizerConfig(a->config);
    if (!a->method.empty()) cfg.registration.method = parseRegistrationMethod(a->method);
    cfg.submap = parseSubmapMode(a->submap);
    cfg.map_voxel_m = 0.0;  // the map below is already downsampled
    ReadOptions ro;
    ro.non_finite = NonFinitePolicy::Drop;
    ro.read_attributes = false;

    // Map from the even scans at their reference poses.
    const auto t0 = Clock::now();
    PointCloud map;
    for (std::size_t k = 0; k < files.size(); k += 2) {
      const auto s = rangeFilter(readPointCloud(files[k], ro), 0.5, a->max_range_m);
      map.append(transformCloud(voxelDownsample(s, a->map_voxel_m), ref[k].T));
    }
    map = voxelDownsample(map, a->map_voxel_m);
    const bool need_ls = cfg.submap == SubmapMode::Raycast || cfg.registration.method == RegistrationMethod::Direct;
    auto lmap = std::make_shared<LocalizationMap>(LocalizationMap::fromPoints(map, need_ls, a->level_set_voxel_m));
    const double map_s = std::chrono::duration<double>(Clock::now() - t0).count();
    std::cerr << fmt::format("balm-eval: map of {} points from {} scans in {:.1f} s\n", lmap->points.size(), (files.size() + 1) / 2,
                             map_s);
    Localizer loc(lmap, SensorModel::fromNameOrFile(a->sensor), cfg);

    std::mt19937 rng(a->seed);
    std::uniform_real_distribution<double> U(0.0, 1.0);
    std::normal_distribution<double> N(0.0, 1.0);
    nlohmann::json levels = nlohmann::json::array();
    std::cout << "| start offset (up to) | scans x trials | median [m] | mean [m] | p90 [m] | median rot [deg] | success | ms/scan |\n"
                 "|---|---|---|---|---|---|---|---|\n";
    for (const auto& [om, od] : offsets) {
      std::vector<double> et, er, ms;
      int success = 0;
      for (std::size_t k = 1; k < files.size(); k += 2) {
        PointCloud scan = readPointCloud(files[k], ro);
        for (int tr = 0; tr < a->trials; ++tr) {
          Eigen::Vector3d dir(N(rng), N(rng), 0.2 * N(rng));
          dir.normalize();
          Eigen::Vector3d ax(N(rng), N(rng), N(rng));
          ax.normalize();
          Pose3 P = Pose3::Identity();
          P.translation() = dir * om * U(rng);
          P.linear() = Eigen::AngleAxisd(od * M_PI / 180.0 * U(rng), ax).toRotationMatrix();
          loc.setInitialPose(ref[k].T * P);
          scan.stamp = ref[k].stamp;
          const auto t = Clock::now();
          const auto r = loc.process(scan);
          ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t).count());
          const Pose3 E = ref[k].T.inverse() * r.T_world_lidar;
          et.push_back(E.translation().norm());
          er.push_back(rotationAngle(E) * 180.0 / M_PI);
          if (et.back() <= a->success_m && er.back() <= a->success_deg) ++success;
        }
      }
      const auto st = computeStats(et), sr = computeStats(er), sm = computeStats(ms);
      std::vector<double> sorted = et;
      std::sort(sorted.begin(), sorted.end());
      const double p90 = sorted[std::min(sorted.size() - 1, std::size_t(0.9 * double(sorted.size())))];
      const double rate = double(success) / double(et.size());
      std::cout << fmt::format("| {} m / {} deg | {} | {:.4f} | {:.4f} | {:.4f} | {:.3f} | {:.1f} % | {:.1f} |\n", om, od, et.size(),
                               st.median, st.mean, p90, sr.median, 100.0 * rate, sm.mean);
      levels.push_back({{"offset_m", om}, {"offset_deg", od}, {"runs", et.size()}, {"median_m", st.median}, {"mean_m", st.mean},
                        {"p90_m", p90}, {"max_m", st.max}, {"median_rot_deg", sr.median}, {"success_rate", rate},
                        {"ms_mean", sm.mean}, {"ms_median", sm.median}});
    }
    fs::create_directories(a->out);
    nlohmann::json j{{"scans", files.size()}, {"map_points", lmap->points.size()}, {"map_build_s", map_s},
                     {"method", toString(cfg.registration.method)}, {"submap", toString(cfg.submap)},
                     {"success_m", a->success_m}, {"success_deg", a->success_deg}, {"levels", levels}};
    cli::writeTextAtomic(a->out + "/balm_eval.json", j.dump(2) + "\n");
    std::cout << "wrote " << a->out << "/balm_eval.json\n";
  });
}
VDBLOC_REGISTER_COMMAND("balm-eval", setup);

}  // namespace
