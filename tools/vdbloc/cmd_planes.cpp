// vdbloc planes MAP -o PLANES.ply|obj [--json]: planar map by a 3D Hough transform.
// vdbloc planes --synthetic [-o F] [--json]: the same on a synthetic building with known planes,
// scored (recall, normal angle and offset errors).
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <iostream>
#include <memory>

#include "command.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/mapping/hough_planes.hpp"
#include "vdbloc/mapping/octomap_io.hpp"

namespace {
struct Opts {
  std::string map, out;
  bool json = false, synthetic = false, vh = false, convex = false, list = false;
  vdbloc::HoughPlaneSettings s;
  double spacing = 0.05;
};

void setup(CLI::App& app) {
  auto o = std::make_shared<Opts>();
  auto* cmd = app.add_subcommand("planes", "Planar map (bounded polygons) of a point-cloud map by a 3D Hough transform");
  cmd->add_option("map", o->map, "Map: .pcd .ply .bin .xyz (point cloud) or .bt (OctoMap)");
  cmd->add_option("-o,--output", o->out, "Planar patches as .ply or .obj");
  cmd->add_flag("--synthetic", o->synthetic, "Use a synthetic building with known planes and score the result");
  cmd->add_option("--spacing", o->spacing, "Synthetic: point spacing on the planes [m]")->capture_default_str();
  cmd->add_option("--voxel", o->s.voxel_m, "Voxel reduction before voting [m] (0 = off)")->capture_default_str();
  cmd->add_option("--section", o->s.section_size_m, "Section edge [m]")->capture_default_str();
  cmd->add_option("--overlap", o->s.section_overlap, "Section overlap (0..0.75)")->capture_default_str();
  cmd->add_option("--angle-step", o->s.angle_step_deg, "Accumulator theta/phi step [deg]")->capture_default_str();
  cmd->add_option("--distance-step", o->s.distance_step_m, "Accumulator d step [m]")->capture_default_str();
  cmd->add_option("--votes", o->s.max_votes_per_section, "Voting points per section")->capture_default_str();
  cmd->add_option("--min-points", o->s.min_points, "Inliers a plane needs in a section")->capture_default_str();
  cmd->add_option("--inlier", o->s.inlier_distance_m, "Inlier distance [m]")->capture_default_str();
  cmd->add_option("--min-area", o->s.min_patch_area_m2, "Smallest patch [m^2]")->capture_default_str();
  cmd->add_option("--min-fill", o->s.min_fill_ratio, "Share of a patch's raster cells that must hold points")->capture_default_str();
  cmd->add_option("--cell", o->s.patch_cell_m, "Patch raster cell [m]")->capture_default_str();
  cmd->add_option("--threads", o->s.num_threads, "Threads (0 = all)")->capture_default_str();
  cmd->add_flag("--vertical-horizontal", o->vh, "Only horizontal and vertical planes");
  cmd->add_flag("--convex", o->convex, "Convex hulls instead of concave raster contours");
  cmd->add_flag("--json", o->json, "Print one JSON object");
  cmd->add_flag("--list", o->list, "With --json: include every patch (normal, d, centroid, area, points, vertices)");
  cmd->callback([o] {
    using namespace vdbloc;
    o->s.orientation = o->vh ? PlaneOrientation::VerticalHorizontal : PlaneOrientation::Any;
    o->s.concave = !o->convex;
    PointCloud cloud;
    std::vector<PlaneRectangle> truth;
    if (o->synthetic) {
      PlaneSceneSettings ps;
      ps.point_spacing_m = o->spacing;
      ps.tilted = !o->vh;
      cloud = makePlaneScene(ps, truth);
    } else {
      if (o->map.empty()) throw InvalidInput("planes: give a MAP file or --synthetic");
      if (o->out.empty()) throw InvalidInput("planes: -o PLANES.ply|obj is required");
      cloud = readMapCloud(o->map);
    }
    const PlaneMap pm = extractPlanes(cloud, o->s);
    if (!o->out.empty()) writePlanes(o->out, pm);
    nlohmann::json j{{"input_points", pm.input_points}, {"voxel_points", pm.voxel_points}, {"sections", pm.sections},
                     {"section_planes", pm.section_planes}, {"merged_planes", pm.merged_planes},
                     {"patches", pm.patches.size()}, {"explained_points", pm.explained_points},
                     {"explained_ratio", pm.voxel_points ? double(pm.explained_points) / double(pm.voxel_points) : 0.0},
                     {"model_bytes", pm.modelBytes()}, {"cloud_bytes", pm.cloudBytes()},
                     {"compression", pm.modelBytes() ? double(pm.cloudBytes()) / double(pm.modelBytes()) : 0.0},
                     {"milliseconds", pm.milliseconds}};
    if (o->list) {
      nlohmann::json arr = nlohmann::json::array();
      for (const auto& p : pm.patches)
        arr.push_back({{"normal", {p.normal.x(), p.normal.y(), p.normal.z()}}, {"d", p.d},
                       {"centroid", {p.centroid.x(), p.centroid.y(), p.centroid.z()}}, {"area_m2", p.area_m2},
                       {"points", p.num_points}, {"rms_m", p.rms_m}, {"polygon_vertices", p.polygon.size()},
                       {"triangles", p.triangles.size()}, {"plane_id", p.plane_id}});
      j["patch_list"] = arr;
    }
    if (o->synthetic) {
      const PlaneEvaluation e = evaluatePlanes(pm, truth);
      j["evaluation"] = {{"truth_planes", e.truth_planes}, {"detected", e.detected}, {"recall", e.recall},
                         {"false_patches", e.false_patches}, {"mean_angle_error_deg", e.mean_angle_error_deg},
                         {"max_angle_error_deg", e.max_angle_error_deg}, {"mean_offset_error_m", e.mean_offset_error_m},
                         {"max_offset_error_m", e.max_offset_error_m}, {"mean_area_ratio", e.mean_area_ratio}};
    }
    if (o->json) {
      std::cout << j.dump() << "\n";
      return;
    }
    std::cout << fmt::format("{} points ({} after voxel {} m), {} sections, {} section planes -> {} merged -> {} patches\n",
                             pm.input_points, pm.voxel_points, o->s.voxel_m, pm.sections, pm.section_planes,
                             pm.merged_planes, pm.patches.size());
    std::cout << fmt::format("model {} bytes vs cloud {} bytes (x{:.0f}); {:.1f} % of voxel points in patches; {:.0f} ms\n",
                             pm.modelBytes(), pm.cloudBytes(), j["compression"].get<double>(),
                             100.0 * j["explained_ratio"].get<double>(), pm.milliseconds.at("total"));
    if (o->synthetic) std::cout << j["evaluation"].dump() << "\n";
  });
}
VDBLOC_REGISTER_COMMAND("planes", setup);
}  // namespace
