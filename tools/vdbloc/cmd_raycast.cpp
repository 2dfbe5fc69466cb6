// vdbloc raycast --map MAP.nvdb --sensor NAME (--pose X Y Z ROLL PITCH YAW | --poses F.tum)
//                --backend cpu|cuda|vulkan|auto -o OUT.pcd [--max-brushes N] [--json]
#include <nlohmann/json.hpp>

#include <iostream>

#include "command.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/io/trajectory_io.hpp"
#include "vdbloc/raycast/virtual_scanner.hpp"

namespace {
void setup(CLI::App& app) {
  CLI::App* sub = app.add_subcommand("raycast", "Virtual scan(s) of a level-set map: hits with normals");
  struct Opts {
    std::string map, sensor = "vlp16", poses, out, backend = "auto", frame = "map";
    std::vector<double> pose;
    bool json = false;
    int max_brushes = vdbloc::RaycastSettings().max_brushes;
  };
  auto o = std::make_shared<Opts>();
  sub->add_option("--map", o->map, "Level-set map (.nvdb)")->required();
  sub->add_option("--sensor", o->sensor, "Sensor preset or YAML file")->capture_default_str();
  auto* p1 = sub->add_option("--pose", o->pose, "Sensor pose in the map: X Y Z ROLL PITCH YAW [m, rad]")->expected(6);
  auto* p2 = sub->add_option("--poses", o->poses, "Trajectory of sensor poses (TUM/KITTI); all are cast in one batch");
  p1->excludes(p2);
  sub->add_option("--backend", o->backend, "cpu|cuda|vulkan|auto")->capture_default_str();
  sub->add_option("--frame", o->frame, "Output frame of the hits: map|sensor (sensor: single pose only)")
      ->check(CLI::IsMember({"map", "sensor"}))->capture_default_str();
  sub->add_option("-o,--output", o->out, "Output cloud of hits (.pcd .ply ...)")->required();
  sub->add_option("--max-brushes", o->max_brushes,
                  "Brushes of the shell after which a grazing ray ends as a miss (1..255)")
      ->check(CLI::Range(1, vdbloc::RaycastSettings::kMaxBrushesUpperBound))->capture_default_str();
  sub->add_flag("--json", o->json, "Print one JSON object: rays, hits, ms, backend");
  sub->callback([o] {
    using namespace vdbloc;
    std::vector<Pose3> poses;
    if (!o->pose.empty()) {
      poses.push_back(poseFromXYZRPY(o->pose[0], o->pose[1], o->pose[2], o->pose[3], o->pose[4], o->pose[5]));
    } else if (!o->poses.empty()) {
      for (const auto& sp : readTrajectory(o->poses)) poses.push_back(sp.T);
      if (poses.empty()) throw IoError(o->poses, "no poses");
    } else {
      throw InvalidInput("raycast: give --pose X Y Z ROLL PITCH YAW or --poses FILE");
    }
    if (o->frame == "sensor" && poses.size() != 1) throw InvalidInput("raycast: --frame sensor needs a single pose");
    const LevelSetMap map = LevelSetMap::load(o->map);
    RaycastSettings rs;
    rs.max_brushes = o->max_brushes;
    VirtualScanner vs(map, SensorModel::fromNameOrFile(o->sensor), parseBackend(o->backend), rs);
    const ScanResult r = vs.castBatch(poses);
    PointCloud hits;
    hits.frame_id = o->frame;
    for (std::size_t k = 0; k < poses.size(); ++k) hits.append(r.hitCloud(k, o->frame == "map", poses[k]));
    WriteOptions wo;
    wo.allow_empty = true;
    writePointCloud(o->out, hits, wo);
    if (o->json) {
      nlohmann::json j{{"rays", r.size()}, {"hits", r.hitCount()}, {"poses", poses.size()}, {"ms", r.ms},
                       {"kernel_ms", r.kernel_ms},
                       {"backend", toString(r.backend)}, {"sensor", vs.sensor().name}, {"output", o->out}};
      std::cout << j.dump() << "\n";
    } else {
      std::cout << r.hitCount() << " hits of " << r.size() << " rays (" << poses.size() << " poses) in " << r.ms
                << " ms on " << toString(r.backend) << " -> " << o->out << "\n";
    }
  });
}
VDBLOC_REGISTER_COMMAND("raycast", setup);
}  // namespace
