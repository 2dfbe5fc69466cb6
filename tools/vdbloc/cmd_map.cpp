// vdbloc map build IN -o MAP.nvdb [--voxel M] [--json]; vdbloc map info MAP.nvdb [--json]
#include <nlohmann/json.hpp>

#include <chrono>
#include <iostream>

#include "command.hpp"
#include "info_handlers.hpp"
#include "map_command.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/map/level_set_map.hpp"

namespace vdbloc::cli {

nlohmann::json mapInfoJson(const LevelSetMap& m, const std::string& path) {
  const LevelSetMapInfo& i = m.info();
  auto v3 = [](const Eigen::Vector3d& v) { return nlohmann::json::array({v.x(), v.y(), v.z()}); };
  return {{"file", path}, {"kind", "vdbloc level-set map"}, {"format_version", i.format_version},
          {"source", i.source}, {"created_utc", i.created_utc}, {"voxel_m", i.voxel_m},
          {"half_thickness_m", i.half_thickness_m}, {"band_m", i.band_m}, {"surfel_radius_m", i.surfel_radius_m},
          {"median_surfel_radius_m", i.median_surfel_radius_m}, {"normal_neighbors", i.normal_neighbors},
          {"points", i.point_count}, {"active_voxels", i.active_voxels}, {"grid_bytes", i.grid_bytes},
          {"index_grid_bytes", i.index_grid_bytes},
          {"grid_bytes_per_point", i.point_count ? double(i.grid_bytes) / double(i.point_count) : 0.0},
          {"points_min", v3(i.points_min)}, {"points_max", v3(i.points_max)}, {"grid_min", v3(i.grid_min)},
          {"grid_max", v3(i.grid_max)}, {"build_ms", i.build_ms}};
}

std::string mapInfoText(const LevelSetMap& m, const std::string& path) {
  const LevelSetMapInfo& i = m.info();
  char buf[1024];
  std::snprintf(buf, sizeof buf,
                "%s: vdbloc level-set map (format %d)\n  source        %s\n  created       %s\n"
                "  voxel         %.4f m, shell half thickness %.4f m, band %.4f m\n"
                "  surfels       %llu points, median radius %.4f m\n  active voxels %llu\n"
                "  bytes         grid %llu, index grid %llu (%.1f grid bytes per point)\n"
                "  bounds        points [%.2f %.2f %.2f] .. [%.2f %.2f %.2f] m\n  built in      %.1f ms\n",
                path.c_str(), i.format_version, i.source.c_str(), i.created_utc.c_str(), i.voxel_m, i.half_thickness_m,
                i.band_m, (unsigned long long)i.point_count, i.median_surfel_radius_m,
                (unsigned long long)i.active_voxels, (unsigned long long)i.grid_bytes,
                (unsigned long long)i.index_grid_bytes, i.point_count ? double(i.grid_bytes) / double(i.point_count) : 0.0,
                i.points_min.x(), i.points_min.y(), i.points_min.z(), i.points_max.x(), i.points_max.y(),
                i.points_max.z(), i.build_ms);
  return buf;
}

namespace {

void setupBuild(CLI::App& app) {
  CLI::App* sub = mapCommand(app)->add_subcommand("build", "Build a NanoVDB level-set map (.nvdb) from a point-cloud map");
  struct Opts {
    std::string in, out;
    LevelSetBuildSettings s;
    bool json = false;
  };
  auto o = std::make_shared<Opts>();
  sub->add_option("input", o->in, "Point-cloud map (.pcd .ply .bin .xyz .csv)")->required();
  sub->add_option("-o,--output", o->out, "Output map file (.nvdb)")->required();
  sub->add_option("--voxel", o->s.voxel_m, "Voxel size [m]")->capture_default_str();
  sub->add_option("--half-thickness", o->s.half_thickness_voxels, "Shell half thickness w [voxels]")->capture_default_str();
  sub->add_option("--band", o->s.band_voxels, "Narrow band beyond the shell [voxels]")->capture_default_str();
  sub->add_option("--surfel-radius", o->s.surfel_radius_m, "Fixed surfel radius [m] (0: per point from spacing)")
      ->capture_default_str();
  sub->add_option("--normal-k", o->s.normal_neighbors, "Neighbours for PCA normals")->capture_default_str();
  sub->add_option("--max-extent-m", o->s.max_extent_m,
                  "Largest bounding-box edge accepted [m]; larger is refused as a wrong unit (0: no check)")
      ->capture_default_str();
  sub->add_flag("--json", o->json, "Print one JSON object");
  sub->callback([o] {
    ReadOptions ro;
    ro.non_finite = NonFinitePolicy::Drop;
    const PointCloud cloud = readPointCloud(o->in, ro);
    o->s.source = o->in;
    const LevelSetMap m = LevelSetMap::build(cloud, o->s);
    m.save(o->out);
    if (o->json) std::cout << mapInfoJson(m, o->out).dump() << "\n";
    else std::cout << mapInfoText(m, o->out);
  });
}

void setupInfo(CLI::App& app) {
  CLI::App* sub = mapCommand(app)->add_subcommand("info", "Print what a level-set map file holds");
  auto path = std::make_shared<std::string>();
  auto json = std::make_shared<bool>(false);
  sub->add_option("map", *path, "Map file (.nvdb)")->required();
  sub->add_flag("--json", *json, "Print one JSON object");
  sub->callback([path, json] {
    const LevelSetMap m = LevelSetMap::load(*path);
    if (*json) std::cout << mapInfoJson(m, *path).dump() << "\n";
    else std::cout << mapInfoText(m, *path);
  });
}

// `vdbloc info MAP.nvdb [--json]`
bool nvdbInfo(const std::string& path, bool json) {
  const LevelSetMap m = LevelSetMap::load(path);
  if (json) std::cout << mapInfoJson(m, path).dump() << "\n";
  else std::cout << mapInfoText(m, path);
  return true;
}

VDBLOC_REGISTER_INFO_HANDLER(".nvdb", nvdbInfo);
VDBLOC_REGISTER_COMMAND("map build", setupBuild);
VDBLOC_REGISTER_COMMAND("map info", setupInfo);
}  // namespace
}  // namespace vdbloc::cli
