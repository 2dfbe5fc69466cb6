// vdbloc map accumulate --scans DIR --poses F -o MAP.pcd|MAP.ply|MAP.nvdb [--voxel M] [--json]
// vdbloc map to2d MAP -o GRID.yaml [--resolution M] [--json]
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <iostream>
#include <memory>

#include "command.hpp"
#include "map_command.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/map/level_set_map.hpp"
#include "vdbloc/mapping/octomap_io.hpp"
#include "vdbloc/mapping/voxel_map.hpp"

namespace {
bool endsWith(std::string s, const std::string& e) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s.size() >= e.size() && s.compare(s.size() - e.size(), e.size(), e) == 0;
}

struct AccOpts {
  std::string scans, poses, out;
  vdbloc::AccumulateOptions a;
  double nvdb_voxel = 0.1;
  bool json = false;
};

void setupAccumulate(CLI::App& app) {
  auto o = std::make_shared<AccOpts>();
  auto* cmd = vdbloc::cli::mapCommand(app)->add_subcommand("accumulate", "Accumulate scans by their poses into a voxel map (.pcd/.ply cloud or .nvdb level set)");
  cmd->add_option("--scans", o->scans, "Folder of scans (*.pcd *.ply *.bin, sorted by name)")->required();
  cmd->add_option("--poses", o->poses, "Poses T_world_sensor, one per scan (TUM, KITTI or BALM)")->required();
  cmd->add_option("-o,--output", o->out, "MAP.pcd | MAP.ply | MAP.nvdb")->required();
  cmd->add_option("--voxel", o->a.map.voxel_m, "Voxel edge of the map [m]")->capture_default_str();
  cmd->add_option("--per-voxel", o->a.map.max_points_per_voxel, "Points kept per voxel")->capture_default_str();
  cmd->add_option("--dedup", o->a.map.min_point_distance_m, "Drop points closer than this to one in the voxel [m]")->capture_default_str();
  cmd->add_option("--min-range", o->a.map.min_range_m, "Nearest scan point kept [m]")->capture_default_str();
  cmd->add_option("--max-range", o->a.map.max_range_m, "Farthest scan point kept [m]")->capture_default_str();
  cmd->add_option("--first", o->a.first, "First scan")->capture_default_str();
  cmd->add_option("--count", o->a.count, "Scans to use (0 = all)")->capture_default_str();
  cmd->add_option("--every", o->a.every, "Use every n-th scan")->capture_default_str();
  cmd->add_option("--nvdb-voxel", o->nvdb_voxel, ".nvdb: level-set voxel [m]")->capture_default_str();
  cmd->add_flag("--json", o->json, "Print one JSON object");
  cmd->callback([o] {
    using namespace vdbloc;
    const bool nvdb = endsWith(o->out, ".nvdb");
    if (!nvdb && cloudFormatFromPath(o->out) == CloudFormat::Auto) throw InvalidInput(o->out + ": output must be .pcd, .ply or .nvdb");
    const auto t0 = std::chrono::steady_clock::now();
    const VoxelMap map = accumulateScans(o->scans, o->poses, o->a);
    const PointCloud cloud = map.toCloud();
    const double acc_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    nlohmann::json j;
    if (nvdb) {
      LevelSetBuildSettings ls;
      ls.voxel_m = o->nvdb_voxel;
      ls.source = o->scans;
      const LevelSetMap lsm = LevelSetMap::build(cloud, ls);
      lsm.save(o->out);
      j["active_voxels"] = lsm.info().active_voxels;
      j["grid_bytes"] = lsm.info().grid_bytes;
      j["level_set_build_ms"] = lsm.info().build_ms;
    } else {
      writePointCloud(o->out, cloud);
    }
    const auto& st = map.stats();
    j.update({{"output", o->out}, {"scans", st.scans}, {"points_in", st.points_in}, {"points_kept", st.points_kept},
              {"voxels", map.numVoxels()}, {"dropped_range", st.dropped_range}, {"dropped_non_finite", st.dropped_non_finite},
              {"dropped_duplicate", st.dropped_duplicate}, {"dropped_full", st.dropped_full}, {"voxel_m", o->a.map.voxel_m},
              {"accumulate_ms", acc_ms}});
    if (o->json) {
      std::cout << j.dump() << "\n";
      return;
    }
    std::cout << fmt::format("{} scans, {} points -> {} points in {} voxels of {} m (dropped: {} range, {} duplicate, {} full voxel, {} non-finite), {:.0f} ms -> {}\n",
                             st.scans, st.points_in, st.points_kept, map.numVoxels(), o->a.map.voxel_m, st.dropped_range,
                             st.dropped_duplicate, st.dropped_full, st.dropped_non_finite, acc_ms, o->out);
  });
}

struct To2dOpts {
  std::string map, out;
  vdbloc::Projection2dSettings s;
  bool json = false;
};

void setupTo2d(CLI::App& app) {
  auto o = std::make_shared<To2dOpts>();
  auto* cmd = vdbloc::cli::mapCommand(app)->add_subcommand("to2d", "Project a 3D map to a 2D occupancy grid (map_server PGM + YAML)");
  cmd->add_option("map", o->map, "3D map (.pcd .ply .bin .xyz or OctoMap .bt), z up")->required();
  cmd->add_option("-o,--output", o->out, "GRID.yaml (the PGM gets the same stem)")->required();
  cmd->add_option("--resolution", o->s.resolution_m, "Cell size [m]")->capture_default_str();
  cmd->add_option("--ground-cell", o->s.ground_cell_m, "Ground-height cell [m]")->capture_default_str();
  cmd->add_option("--ground-tolerance", o->s.ground_tolerance_m, "Height above ground still counted as ground [m]")->capture_default_str();
  cmd->add_option("--obstacle-min", o->s.obstacle_min_m, "Lowest obstacle height above ground [m]")->capture_default_str();
  cmd->add_option("--obstacle-max", o->s.obstacle_max_m, "Highest obstacle height above ground [m]")->capture_default_str();
  cmd->add_option("--min-points", o->s.min_obstacle_points, "Points an occupied cell needs")->capture_default_str();
  cmd->add_flag("--json", o->json, "Print one JSON object");
  cmd->callback([o] {
    using namespace vdbloc;
    if (!endsWith(o->out, ".yaml") && !endsWith(o->out, ".yml")) throw InvalidInput(o->out + ": output must be a .yaml file");
    const PointCloud map = readMapCloud(o->map);
    const Projection2dStats st = projectTo2d(map, o->out, o->s);
    if (o->json) {
      std::cout << nlohmann::json{{"output", o->out}, {"width", st.width}, {"height", st.height}, {"resolution_m", o->s.resolution_m},
                                  {"occupied", st.occupied}, {"free", st.free}, {"unknown", st.unknown},
                                  {"ground_points", st.ground_points}, {"obstacle_points", st.obstacle_points},
                                  {"other_points", st.other_points}}
                       .dump()
                << "\n";
      return;
    }
    std::cout << fmt::format("{}: {} x {} cells of {} m: {} occupied, {} free, {} unknown ({} ground / {} obstacle / {} other points) -> {}\n",
                             o->map, st.width, st.height, o->s.resolution_m, st.occupied, st.free, st.unknown, st.ground_points,
                             st.obstacle_points, st.other_points, o->out);
  });
}
VDBLOC_REGISTER_COMMAND("map accumulate", setupAccumulate);
VDBLOC_REGISTER_COMMAND("map to2d", setupTo2d);
}  // namespace
