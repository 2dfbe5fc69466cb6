// vdbloc fuse [--rig F] [--gap S] [--json] [-o DIR]: lidar + depth-camera fusion on the simulated
// rig (40 Hz 2D lidar, 30 Hz depth camera, synchronised), then registration-based merging of two
// fused clouds with each registration method: overlap ratio and mean deviation per method.
// vdbloc fuse --reference A --source B [--guess x,y,z,roll,pitch,yaw]: the same merge on two files.
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>

#include "command.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/fusion/cloud_fusion.hpp"
#include "vdbloc/io/point_cloud_io.hpp"

namespace {
struct Opts {
  std::string rig, reference, source, out, truth;
  std::vector<double> guess;
  double gap = 1.0, guess_t = 0.1, guess_yaw_deg = 3.0;
  std::uint64_t seed = 1;
  bool json = false;
  vdbloc::MergeSettings m;
  std::vector<std::string> methods{"icp", "icp-plane", "gicp", "ndt", "direct"};
};

void setup(CLI::App& app) {
  auto o = std::make_shared<Opts>();
  auto* cmd = app.add_subcommand("fuse", "Lidar + depth-camera fusion and registration-based merging (overlap ratio, mean deviation per method)");
  cmd->add_option("--rig", o->rig, "Sensor rig YAML with sensors 'camera' and 'lidar' (default: the example robot)");
  cmd->add_option("--gap", o->gap, "Simulation: time between the two merged frames [s]")->capture_default_str();
  cmd->add_option("--seed", o->seed, "Simulation seed")->capture_default_str();
  cmd->add_option("--guess-offset", o->guess_t, "Simulation: initial-guess error, translation [m]")->capture_default_str();
  cmd->add_option("--guess-yaw", o->guess_yaw_deg, "Simulation: initial-guess error, yaw [deg]")->capture_default_str();
  cmd->add_option("--reference", o->reference, "Reference (target) cloud file instead of the simulation");
  cmd->add_option("--source", o->source, "Source cloud file merged onto the reference");
  cmd->add_option("--guess", o->guess, "Initial T_reference_source as x,y,z,roll,pitch,yaw [m, rad]")->delimiter(',')->expected(6);
  cmd->add_option("--truth", o->truth, "File with the true T_reference_source (4x4 or 3x4 numbers) for pose errors");
  cmd->add_option("--direct-voxel", o->m.direct_voxel_m, "Level-set voxel of the direct method [m]")->capture_default_str();
  cmd->add_option("--methods", o->methods, "Registration methods")->delimiter(',')->capture_default_str();
  cmd->add_option("--voxel", o->m.voxel_m, "Voxel downsampling of both clouds [m]")->capture_default_str();
  cmd->add_option("--radius", o->m.overlap_radius_m, "Overlap radius [m]")->capture_default_str();
  cmd->add_option("--max-corr", o->m.max_correspondence_m, "ICP/GICP correspondence distance [m]")->capture_default_str();
  cmd->add_option("--ndt-res", o->m.ndt_resolution_m, "NDT resolution [m]")->capture_default_str();
  cmd->add_option("-o,--output", o->out, "Folder for the fused and merged clouds (PCD)");
  cmd->add_flag("--json", o->json, "Print one JSON object");
  cmd->callback([o] {
    using namespace vdbloc;
    o->m.methods.clear();
    for (const auto& n : o->methods) o->m.methods.push_back(parseRegistrationMethod(n));
    PointCloud ref, src;
    Pose3 guess = Pose3::Identity(), truth = Pose3::Identity();
    bool have_truth = false;
    nlohmann::json j;
    if (!o->reference.empty() || !o->source.empty()) {
      if (o->reference.empty() || o->source.empty()) throw InvalidInput("fuse: give both --reference and --source");
      ReadOptions ro;
      ro.non_finite = NonFinitePolicy::Drop;
      ro.read_attributes = false;
      ref = readPointCloud(o->reference, ro);
      src = readPointCloud(o->source, ro);
      if (!o->guess.empty()) guess = poseFromXYZRPY(o->guess[0], o->guess[1], o->guess[2], o->guess[3], o->guess[4], o->guess[5]);
      if (!o->truth.empty()) {
        std::ifstream tf(o->truth);
        if (!tf) throw IoError(o->truth, "cannot open");
        std::vector<double> v;
        double x;
        while (tf >> x) v.push_back(x);
        if (!tf.eof()) throw IoError(o->truth, "not a list of numbers");
        try {
          truth = rigidFromMatrix(v);
        } catch (const InvalidInput& e) {
          throw IoError(o->truth, e.what());
        }
        have_truth = true;
      }
      j["reference"] = o->reference;
      j["source"] = o->source;
    } else {
      const SensorRig rig = o->rig.empty() ? SensorRig::exampleRobot() : SensorRig::fromYaml(o->rig);
      // NaN or <= 0 made the frame search pick the last frame without a word.
      if (!(o->gap > 0) || !std::isfinite(o->gap)) throw InvalidInput("fuse: --gap must be > 0 and finite [s]");
      FusionSimSettings fs;
      fs.seed = o->seed;
      fs.duration_s = std::max(3.0, o->gap + 0.5);
      const FusionSimResult sim = simulateFusion(rig, fs);
      if (sim.frames.size() < 2) throw InvalidInput("fuse: fewer than two synchronised frames");
      const FusedFrame& a = sim.frames.front();
      const FusedFrame* b = &sim.frames.back();
      for (const auto& f : sim.frames)
        if (f.stamp - a.stamp >= o->gap) {
          b = &f;
          break;
        }
      ref = a.cloud;
      src = b->cloud;
      truth = a.T_world_base.inverse() * b->T_world_base;
      have_truth = true;
      guess = truth * poseFromXYZRPY(o->guess_t / std::sqrt(2.0), o->guess_t / std::sqrt(2.0), 0, 0, 0, o->guess_yaw_deg * 3.14159265358979 / 180.0);
      j["sync"] = {{"camera_frames", sim.sync.a_total}, {"lidar_scans", sim.sync.b_total}, {"paired", sim.sync.paired},
                   {"camera_dropped", sim.sync.a_dropped}, {"lidar_unused", sim.sync.b_unused},
                   {"camera_lost", sim.camera_lost}, {"lidar_lost", sim.lidar_lost},
                   {"mean_abs_dt_s", sim.sync.mean_abs_dt_s}, {"max_abs_dt_s", sim.sync.max_abs_dt_s}};
      j["frames"] = {{"reference_stamp", a.stamp}, {"source_stamp", b->stamp}, {"reference_camera_points", a.camera_points},
                     {"reference_lidar_points", a.lidar_points}, {"source_camera_points", b->camera_points},
                     {"source_lidar_points", b->lidar_points}};
      if (!o->json)
        std::cout << fmt::format("sync: {} camera frames, {} lidar scans (sensors lost {} / {}) -> {} pairs ({} camera frames dropped, {} scans unused), |dt| mean {:.1f} ms max {:.1f} ms\n"
                                 "merging fused frame t={:.3f} s ({} cam + {} lidar pts) and t={:.3f} s, guess off by {} m / {} deg\n",
                                 sim.sync.a_total, sim.sync.b_total, sim.camera_lost, sim.lidar_lost, sim.sync.paired, sim.sync.a_dropped, sim.sync.b_unused,
                                 1e3 * sim.sync.mean_abs_dt_s, 1e3 * sim.sync.max_abs_dt_s, a.stamp, a.camera_points,
                                 a.lidar_points, b->stamp, o->guess_t, o->guess_yaw_deg);
    }
    MergeResult base;
    const auto res = mergeClouds(ref, src, guess, o->m, have_truth ? &truth : nullptr, &base);
    if (!o->out.empty()) {
      std::filesystem::create_directories(o->out);
      writePointCloud((std::filesystem::path(o->out) / "reference.pcd").string(), ref);
      writePointCloud((std::filesystem::path(o->out) / "source.pcd").string(), src);
      for (const auto& r : res) {
        writePointCloud((std::filesystem::path(o->out) / (std::string("merged_") + toString(r.method) + ".pcd")).string(), r.merged);
        // the aligned source alone: the part of `merged` after the (downsampled) reference
        PointCloud aligned;
        for (std::size_t i = r.metrics.reference_points; i < r.merged.size(); ++i) aligned.push_back(r.merged.point(i));
        writePointCloud((std::filesystem::path(o->out) / (std::string("aligned_") + toString(r.method) + ".pcd")).string(), aligned);
      }
    }
    auto row = [&](const std::string& name, const MergeResult& r) {
      return nlohmann::json{{"method", name}, {"overlap_ratio", r.metrics.overlap_ratio}, {"mean_deviation_m", r.metrics.mean_deviation_m},
                            {"mean_inlier_deviation_m", r.metrics.mean_inlier_deviation_m}, {"median_deviation_m", r.metrics.median_deviation_m},
                            {"converged", r.registration.converged}, {"iterations", r.registration.iterations},
                            {"translation_error_m", r.translation_error_m}, {"rotation_error_deg", r.rotation_error_deg},
                            {"milliseconds", r.milliseconds}, {"reference_points", r.metrics.reference_points},
                            {"source_points", r.metrics.other_points}};
    };
    j["overlap_radius_m"] = o->m.overlap_radius_m;
    j["voxel_m"] = o->m.voxel_m;
    j["methods"] = nlohmann::json::array();
    j["methods"].push_back(row("guess", base));
    for (const auto& r : res) j["methods"].push_back(row(toString(r.method), r));
    if (o->json) {
      std::cout << j.dump() << "\n";
      return;
    }
    std::cout << fmt::format("{:<10}{:>10}{:>12}{:>12}{:>10}{:>10}{:>8}{:>10}\n", "method", "overlap", "mean_dev_m", "inlier_dev", "t_err_m",
                             "r_err_deg", "iters", "ms");
    for (const auto& r : j["methods"])
      std::cout << fmt::format("{:<10}{:>9.1f}%{:>12.4f}{:>12.4f}{:>10.4f}{:>10.3f}{:>8}{:>10.1f}\n", r["method"].get<std::string>(),
                               100 * r["overlap_ratio"].get<double>(), r["mean_deviation_m"].get<double>(),
                               r["mean_inlier_deviation_m"].get<double>(), r["translation_error_m"].get<double>(),
                               r["rotation_error_deg"].get<double>(), r["iterations"].get<int>(), r["milliseconds"].get<double>());
    std::cout << fmt::format("overlap radius {} m, clouds voxel-downsampled to {} m ({} reference / {} source points)\n",
                             o->m.overlap_radius_m, o->m.voxel_m, base.metrics.reference_points, base.metrics.other_points);
  });
}
VDBLOC_REGISTER_COMMAND("fuse", setup);
}  // namespace
