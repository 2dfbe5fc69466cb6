// Input options shared by `vdbloc localize`, `compare` and `demo` (defined in cmd_localize.cpp).
#pragma once

#include <CLI/CLI.hpp>
#include <string>
#include <vector>

#include "localize_run.hpp"

namespace vdbloc::cli {

struct InputArgs {
  std::string dataset, map, scans, odom, rig, gt, config, odom_frame = "lidar";
  std::vector<double> init;
  std::string method, submap, backend;
  double level_set_voxel_m = 0.1;
  std::size_t max_scans = 0;
};

/// Adds --dataset --map --scans --odom --odom-frame --rig --gt --init --config --method --submap
/// --backend --level-set-voxel --max-scans.
void addInputOptions(CLI::App* cmd, InputArgs& a);
/// Resolves the dataset shortcut, loads the config and applies the overrides.
LocalizeRunOptions resolveInputs(const InputArgs& a);

}  // namespace vdbloc::cli
