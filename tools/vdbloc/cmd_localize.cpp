// vdbloc localize --map MAP --scans DIR [--odom F] [--rig F] [--init X Y Z ROLL PITCH YAW]
//                 [--config F] --out DIR: map-based localization of a scan sequence.
#include <fmt/format.h>

#include <array>
#include <iostream>

#include "command.hpp"
#include "dataset.hpp"
#include "input_args.hpp"
#include "localize_run.hpp"
#include "vdbloc/core/errors.hpp"

namespace vdbloc::cli {

void addInputOptions(CLI::App* cmd, InputArgs& a) {
  cmd->add_option("--dataset", a.dataset, "Simulator dataset folder (map.pcd|map.nvdb, scans/, odometry.tum, groundtruth.tum, rig.yaml)");
  cmd->add_option("--map", a.map, "Prior map: point cloud (.pcd .ply .bin ...) or level-set map (.nvdb)");
  cmd->add_option("--scans", a.scans, "Scan folder (.pcd .ply .bin, sorted by name; LiDAR frame)");
  cmd->add_option("--odom", a.odom, "Odometry trajectory (TUM/KITTI/BALM; one pose per scan or interpolated by stamp)");
  cmd->add_option("--odom-frame", a.odom_frame, "Odometry poses are of the 'lidar' frame or the 'base' frame (uses the rig's T_base_lidar)")
      ->capture_default_str();
  cmd->add_option("--rig", a.rig, "rig.yaml: sensor model and T_base_lidar");
  cmd->add_option("--gt", a.gt, "Ground truth T_world_lidar (evaluated into summary.json and per_scan.csv)");
  cmd->add_option("--init", a.init, "Initial pose X Y Z ROLL PITCH YAW [m, rad] (default: first odometry pose)")->expected(6);
  cmd->add_option("--config", a.config, "LocalizerConfig YAML (keys = field names)");
  cmd->add_option("--method", a.method, "Override registration method: icp|icp-plane|gicp|ndt|direct");
  cmd->add_option("--submap", a.submap, "Override submap: raycast|radius|whole");
  cmd->add_option("--backend", a.backend, "Override backend (registration and virtual scanner): cpu|cuda|vulkan|auto");
  cmd->add_option("--level-set-voxel", a.level_set_voxel_m, "Voxel of the level set built from a point-cloud map [m]")
      ->capture_default_str();
  cmd->add_option("--max-scans", a.max_scans, "Use only the first N scans (0 = all)");
}

/// Resolves the dataset shortcut and builds run options (config loaded, overrides applied).
LocalizeRunOptions resolveInputs(const InputArgs& a) {
  LocalizeRunOptions o;
  o.map = a.map;
  o.scans = a.scans;
  o.odom = a.odom;
  o.rig = a.rig;
  o.gt = a.gt;
  o.odom_frame = a.odom_frame;
  if (!a.dataset.empty()) {
    const auto p = datasetPaths(a.dataset);
    if (o.map.empty()) o.map = !p.map_nvdb.empty() ? p.map_nvdb : p.map;
    if (o.scans.empty()) o.scans = p.scans;
    if (o.odom.empty()) o.odom = p.odometry;
    if (o.rig.empty()) o.rig = p.rig;
    if (o.gt.empty()) o.gt = p.groundtruth;
  }
  if (o.map.empty()) throw InvalidInput("localize: --map (or --dataset) is required");
  if (o.scans.empty()) throw InvalidInput("localize: --scans (or --dataset) is required");
  if (!a.config.empty()) o.config = loadLocalizerConfig(a.config);
  if (!a.method.empty()) o.config.registration.method = parseRegistrationMethod(a.method);
  if (!a.submap.empty()) o.config.submap = parseSubmapMode(a.submap);
  if (!a.backend.empty()) {
    o.config.backend = parseBackend(a.backend);
    o.config.registration.backend = o.config.backend;
  }
  if (!a.init.empty()) o.init = parseInit(a.init);
  o.level_set_voxel_m = a.level_set_voxel_m;
  o.max_scans = a.max_scans;
  return o;
}

namespace {

void setup(CLI::App& app) {
  auto a = std::make_shared<InputArgs>();
  auto out = std::make_shared<std::string>();
  auto ply = std::make_shared<std::string>();
  auto loop = std::make_shared<int>(1);
  auto quiet = std::make_shared<bool>(false);
  auto* cmd = app.add_subcommand("localize", "Localize a scan sequence in a prior map (writes trajectory.tum, per_scan.csv, summary.json)");
  addInputOptions(cmd, *a);
  cmd->add_option("--out", *out, "Output folder")->required();
  cmd->add_option("--ply", *ply, "Also write the aligned scans as one PLY (0.1 m voxels)");
  cmd->add_option("--loop", *loop, "Repeat the sequence N times, re-initialised each pass (long-run memory test)");
  cmd->add_flag("--no-progress", *quiet, "No progress bar");
  auto inj = std::make_shared<std::array<int, 3>>(std::array<int, 3>{0, 0, 30});
  auto inj_seed = std::make_shared<unsigned>(1);
  cmd->add_option("--inject-odom-jumps", (*inj)[0], "Forced failures: N odometry jumps (needs --gt and --odom)");
  cmd->add_option("--inject-kidnaps", (*inj)[1], "Forced failures: N kidnappings (the scans jump ahead; needs --gt)");
  cmd->add_option("--kidnap-skip", (*inj)[2], "Scans skipped by one kidnapping")->capture_default_str();
  cmd->add_option("--inject-seed", *inj_seed, "Seed of the injections")->capture_default_str();
  cmd->callback([a, out, ply, loop, quiet, inj, inj_seed] {
    auto o = resolveInputs(*a);
    o.out = *out;
    o.ply = *ply;
    o.loop = *loop;
    o.progress = !*quiet;
    o.label = "localize";
    o.inject_odom_jumps = (*inj)[0];
    o.inject_kidnaps = (*inj)[1];
    o.kidnap_skip = (*inj)[2];
    o.inject_seed = *inj_seed;
    const auto j = runLocalization(o);
    std::cout << fmt::format("{} scans: {} ok, {} rejected, {} recovered, {} lost; {:.2f} ms/scan (p95 {:.2f})\n",
                             j["steps"].get<std::size_t>(), j["status_counts"]["ok"].get<int>(),
                             j["status_counts"]["rejected"].get<int>(), j["status_counts"]["recovered"].get<int>(),
                             j["status_counts"]["lost"].get<int>(), j["ms"]["total"]["mean"].get<double>(),
                             j["ms"]["total"]["p95"].get<double>());
    if (j.contains("metrics"))
      std::cout << fmt::format("ATE rmse {:.4f} m, median {:.4f} m, max {:.4f} m; RPE {:.4f} m / {:.3f} deg; success {:.1f} %\n",
                               j["metrics"]["ate_rmse_m"].get<double>(), j["metrics"]["ate_median_m"].get<double>(),
                               j["metrics"]["ate_max_m"].get<double>(), j["metrics"]["rpe_trans_m"].get<double>(),
                               j["metrics"]["rpe_rot_deg"].get<double>(), 100.0 * j["metrics"]["success_rate"].get<double>());
    if (j.contains("injections"))
      std::cout << fmt::format("forced failures: {} injected, {} detected at the scan, {} recovered within {} scans\n",
                               j["injections"]["count"].get<int>(), j["injections"]["detected"].get<int>(),
                               j["injections"]["recovered"].get<int>(), j["injections"]["recovery_window_scans"].get<int>());
    std::cout << "wrote " << *out << "/{trajectory.tum, per_scan.csv, summary.json}\n";
  });
}
VDBLOC_REGISTER_COMMAND("localize", setup);

}  // namespace
}  // namespace vdbloc::cli
