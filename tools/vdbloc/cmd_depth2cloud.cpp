// vdbloc depth2cloud DEPTH.png --intrinsics F [--scale 5000] -o OUT.pcd [--json]: depth image to a
// point cloud in the camera's optical frame (or base_link with --rig and --sensor).
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <iostream>
#include <memory>

#include "command.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/core/transform.hpp"
#include "vdbloc/fusion/depth_camera.hpp"
#include "vdbloc/fusion/sensor_rig.hpp"
#include "vdbloc/io/point_cloud_io.hpp"

namespace {
struct Opts {
  std::string depth, intrinsics, out, rig, sensor = "camera";
  vdbloc::DepthToCloudSettings s;
  bool tum_fr1 = false, json = false;
};

void setup(CLI::App& app) {
  auto o = std::make_shared<Opts>();
  auto* cmd = app.add_subcommand("depth2cloud", "Depth image (16-bit PNG) to a point cloud (optical frame, or base_link with --rig)");
  cmd->add_option("depth", o->depth, "16-bit grayscale depth PNG")->required();
  cmd->add_option("--intrinsics", o->intrinsics, "Intrinsics JSON/YAML (Open3D intrinsic_matrix or fx fy cx cy width height)");
  cmd->add_flag("--tum-fr1", o->tum_fr1, "Use the TUM freiburg1 intrinsics (517.3 516.5 318.6 255.3) instead of a file");
  cmd->add_option("--scale", o->s.depth_scale, "Raw depth units per metre")->capture_default_str();
  cmd->add_option("--min-depth", o->s.min_depth_m, "Nearest kept depth [m]")->capture_default_str();
  cmd->add_option("--max-depth", o->s.max_depth_m, "Farthest kept depth [m]")->capture_default_str();
  cmd->add_option("--stride", o->s.stride, "Pixel stride")->capture_default_str();
  cmd->add_option("--rig", o->rig, "Sensor rig YAML: output in its base frame");
  cmd->add_option("--sensor", o->sensor, "Camera's name on the rig")->capture_default_str();
  cmd->add_option("-o,--output", o->out, "Output cloud (.pcd .ply .xyz ...)")->required();
  cmd->add_flag("--json", o->json, "Print one JSON object");
  cmd->callback([o] {
    using namespace vdbloc;
    if (o->intrinsics.empty() == !o->tum_fr1) throw InvalidInput("depth2cloud: give exactly one of --intrinsics F or --tum-fr1");
    const CameraIntrinsics K = o->tum_fr1 ? CameraIntrinsics::tumFreiburg1() : CameraIntrinsics::fromFile(o->intrinsics);
    const DepthImage img = readDepthPng(o->depth);
    DepthToCloudStats st;
    PointCloud c = depthToCloud(img, K, o->s, &st);
    if (c.empty()) throw InvalidInput(o->depth + ": no depth pixel within [" + std::to_string(o->s.min_depth_m) + ", " + std::to_string(o->s.max_depth_m) + "] m");
    if (!o->rig.empty()) {
      const SensorRig rig = SensorRig::fromYaml(o->rig);
      Pose3 T_base_camera;
      try {
        T_base_camera = rig.T_base(o->sensor);
      } catch (const InvalidInput& e) {  // "no sensor named ..." without the rig file's name
        throw InvalidInput(o->rig + ": " + e.what());
      }
      c = transformCloud(c, T_base_camera);
      c.frame_id = rig.baseFrame();
    }
    writePointCloud(o->out, c);
    if (o->json) {
      std::cout << nlohmann::json{{"points", st.valid}, {"pixels", st.pixels}, {"no_return", st.no_return},
                                  {"too_near", st.too_near}, {"too_far", st.too_far}, {"min_depth_m", st.min_depth_m},
                                  {"median_depth_m", st.median_depth_m}, {"max_depth_m", st.max_depth_m},
                                  {"fx", K.fx}, {"fy", K.fy}, {"cx", K.cx}, {"cy", K.cy}, {"frame", c.frame_id}}
                       .dump()
                << "\n";
      return;
    }
    std::cout << fmt::format("{}: {} points of {} pixels ({} no return, {} nearer than {} m, {} farther than {} m); depth {:.3f} .. {:.3f} m, median {:.3f} m -> {}\n",
                             o->depth, st.valid, st.pixels, st.no_return, st.too_near, o->s.min_depth_m, st.too_far,
                             o->s.max_depth_m, st.min_depth_m, st.max_depth_m, st.median_depth_m, o->out);
  });
}
VDBLOC_REGISTER_COMMAND("depth2cloud", setup);
}  // namespace
