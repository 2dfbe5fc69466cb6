#include "localize_run.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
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

namespace fs = std::filesystem;

namespace vdbloc::cli {

std::array<double, 6> parseInit(const std::vector<double>& v) {
  if (v.size() != 6) throw InvalidInput("--init needs 6 numbers: X Y Z ROLL PITCH YAW (metres, radians)");
  std::array<double, 6> a{};
  for (int i = 0; i < 6; ++i) {
    if (!std::isfinite(v[std::size_t(i)])) throw InvalidInput("--init: non-finite value");
    // X Y Z of 1e300 ran to NaN metrics and a json "type must be number, but is null" after the outputs
    if (i < 3 && !(std::abs(v[std::size_t(i)]) <= 1e9)) throw InvalidInput("--init: position beyond 1e9 m (wrong units?)");
    a[std::size_t(i)] = v[std::size_t(i)];
  }
  return a;
}

std::string selfExe() {
  std::error_code ec;
  auto p = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string("vdbloc") : p.string();
}

std::string pythonExe() {
  if (const char* e = std::getenv("VDBLOC_PYTHON")) return e;
  return "python3";
}

std::string shq(const std::string& s) {
  std::string o = "'";
  for (char c : s) o += (c == '\'') ? std::string("'\\''") : std::string(1, c);
  return o + "'";
}

int runCommand(const std::string& cmd) {
  spdlog::debug("run: {}", cmd);
  const int rc = std::system(cmd.c_str());
  if (rc == -1) return -1;
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : 128;
}

namespace {

using Clock = std::chrono::steady_clock;

/// Streams text to `path`.tmp and renames on commit(); removes the temporary otherwise.
class StreamedFile {
public:
  explicit StreamedFile(std::string path) : path_(std::move(path)), tmp_(path_ + ".tmp" + std::to_string(::getpid())) {
    f_.open(tmp_, std::ios::trunc);
    if (!f_) throw IoError(path_, "cannot open for writing");
  }
  ~StreamedFile() {
    if (!done_) {
      f_.close();
      std::error_code ec;
      fs::remove(tmp_, ec);
    }
  }
  std::ofstream& s() { return f_; }
  void commit() {
    f_.flush();
    if (!f_) throw IoError(path_, "write failed");
    f_.close();
    std::error_code ec;
    fs::rename(tmp_, path_, ec);
    if (ec) throw IoError(path_, "rename failed: " + ec.message());
    done_ = true;
  }

private:
  std::string path_, tmp_;
  std::ofstream f_;
  bool done_ = false;
};

/// Fixed-size histogram of milliseconds (0.02 ms bins to 2 s): percentiles without per-scan storage.
class MsHistogram {
public:
  void add(double ms) {
    sum_ += ms;
    max_ = std::max(max_, ms);
    ++n_;
    const auto b = std::size_t(std::clamp(ms / kBin, 0.0, double(kBins - 1)));
    ++bins_[b];
  }
  double mean() const { return n_ ? sum_ / double(n_) : 0.0; }
  double percentile(double q) const {
    if (!n_) return 0.0;
    const std::size_t target = std::size_t(std::ceil(q * double(n_)));
    std::size_t acc = 0;
    for (std::size_t b = 0; b < kBins; ++b) {
      acc += bins_[b];
      if (acc >= std::max<std::size_t>(target, 1)) return (double(b) + 0.5) * kBin;
    }
    return max_;
  }
  nlohmann::json json() const {
    return {{"mean", mean()}, {"p50", percentile(0.5)}, {"p95", percentile(0.95)}, {"max", max_}, {"sum", sum_}};
  }

private:
  static constexpr double kBin = 0.02;
  static constexpr std::size_t kBins = 100000;
  std::vector<std::uint32_t> bins_ = std::vector<std::uint32_t>(kBins, 0);
  double sum_ = 0.0, max_ = 0.0;
  std::size_t n_ = 0;
};

/// Gate flag names joined by '|' (commas would split the CSV field).
std::string csvFlags(std::uint32_t f) {
  std::string s = gateFlagsToString(f);
  std::replace(s.begin(), s.end(), ',', '|');
  return s;
}

void progressBar(std::size_t done, std::size_t total, double ms_per_scan, const std::string& status) {
  const int width = 30;
  const int fill = total ? int(double(width) * double(done) / double(total)) : width;
  std::fprintf(stderr, "\r[%s%s] %zu/%zu scans  %.1f ms/scan  %s   ", std::string(std::size_t(fill), '=').c_str(),
               std::string(std::size_t(width - fill), ' ').c_str(), done, total, ms_per_scan, status.c_str());
  std::fflush(stderr);
}

nlohmann::json runLocalizationIn(const LocalizeRunOptions& o);

}  // namespace

nlohmann::json runLocalization(const LocalizeRunOptions& o) {
  // A failed run (a truncated scan half-way) must not leave the output folder it created behind.
  return removeNewEmptyFolderOnFailure(o.out, [&] { return runLocalizationIn(o); });
}

namespace {
nlohmann::json runLocalizationIn(const LocalizeRunOptions& o) {
  const auto wall0 = Clock::now();
  if (o.out.empty()) throw InvalidInput("localize: --out is required");
  if (o.scans.empty()) throw InvalidInput("localize: --scans is required");
  if (o.loop < 1) throw InvalidInput("localize: --loop must be >= 1");
  // A negative count was treated as 0 (no injection, exit 0), hiding a typo.
  if (o.inject_odom_jumps < 0)
    throw InvalidInput("localize: --inject-odom-jumps must be >= 0, got " + std::to_string(o.inject_odom_jumps));
  if (o.inject_kidnaps < 0) throw InvalidInput("localize: --inject-kidnaps must be >= 0, got " + std::to_string(o.inject_kidnaps));
  if (o.inject_kidnaps > 0 && o.kidnap_skip < 1)
    throw InvalidInput("localize: --kidnap-skip must be >= 1, got " + std::to_string(o.kidnap_skip));
  if (o.odom_frame != "lidar" && o.odom_frame != "base") throw InvalidInput("localize: --odom-frame must be lidar or base");
  if (!o.ply.empty()) {
    // Checked now, not after the run: a bad --ply path must not fail the run after its outputs exist.
    if (fs::is_directory(o.ply)) throw IoError(o.ply, "--ply: is a directory");
    if (cloudFormatFromPath(o.ply) == CloudFormat::Auto)
      throw IoError(o.ply, "--ply: unknown point-cloud extension (known: .pcd .ply .bin .csv .xyz .txt)");
    const fs::path parent = fs::path(o.ply).parent_path();
    if (!parent.empty() && !fs::is_directory(parent)) throw IoError(o.ply, "--ply: folder " + parent.string() + " does not exist");
  }
  auto files = listScans(o.scans);
  const std::size_t n_all = files.size();  // stamps and per-scan poses are matched over the whole folder
  if (o.max_scans > 0 && files.size() > o.max_scans) files.resize(o.max_scans);
  const std::size_t n = files.size();

  Rig rig;
  if (!o.rig.empty()) rig = readRig(o.rig);
  Trajectory odom, gt;
  if (!o.odom.empty()) odom = readTrajectory(o.odom);
  if (!o.gt.empty()) gt = readTrajectory(o.gt);
  auto stamps = scanStamps(n_all, {&odom, &gt}, rig.sensor.rate_hz);
  stamps.resize(n);
  auto odomAt = [&](std::size_t k) -> Pose3 {
    Pose3 T = odom.size() == n_all ? odom[k].T : poseAt(odom, stamps[k]);
    if (o.odom_frame == "base") T = T * rig.T_base_lidar;
    return T;
  };
  auto gtAt = [&](std::size_t k) -> Pose3 { return gt.size() == n_all ? gt[k].T : poseAt(gt, stamps[k]); };

  const auto rss0 = residentBytes();
  std::shared_ptr<const LocalizationMap> map = o.preloaded_map;
  const auto tmap = Clock::now();
  if (!map) {
    if (o.map.empty()) throw InvalidInput("localize: --map is required");
    // The level set is always built: raycast submaps, direct registration and recovery use it.
    map = std::make_shared<LocalizationMap>(LocalizationMap::load(o.map, true, o.level_set_voxel_m));
  }
  const double map_ms = std::chrono::duration<double, std::milli>(Clock::now() - tmap).count();
  Localizer loc(map, rig.sensor, o.config);

  fs::create_directories(o.out);
  ReadOptions ro;
  ro.non_finite = NonFinitePolicy::Drop;
  ro.allow_empty = true;
  ro.read_attributes = false;

  // Initial pose: --init, else the first odometry pose, else the global search.
  std::string init_source;
  Pose3 T_init = Pose3::Identity();
  if (o.init) {
    const auto& v = *o.init;
    T_init = poseFromXYZRPY(v[0], v[1], v[2], v[3], v[4], v[5]);
    init_source = "init";
  } else if (!odom.empty()) {
    T_init = odomAt(0);
    init_source = "odometry";
  } else if (o.config.global_search) {
    PointCloud first = readPointCloud(files[0], ro);
    const auto found = loc.globalInitialize(first);
    if (!found) throw InvalidInput("localize: the global search found no pose for the first scan (" + files[0] + ")");
    T_init = *found;
    init_source = "global_search";
  } else {
    throw InvalidInput("localize: no initial pose: give --init X Y Z ROLL PITCH YAW, --odom, or set global_search: true");
  }

  StreamedFile tum(o.out + "/trajectory.tum"), csv(o.out + "/per_scan.csv");
  tum.s().precision(9);
  csv.s().precision(9);
  csv.s() << "index,stamp,x,y,z,qx,qy,qz,qw,var_x,var_y,var_z,var_roll,var_pitch,var_yaw,fitness,rmse_m,inlier_ratio,"
             "map_inlier_ratio,map_rmse_m,inliers,iterations,status,gate_flags,relocalized,candidates,scan_points,submap_points,ms_predict,"
             "ms_preprocess,ms_submap,ms_register,ms_gate,ms_recover,ms_total,err_pos_m,err_rot_deg,"
             "ms_submap_extract,ms_submap_target,ms_register_source,ms_register_optimize,ms_register_report\n";
  const char* stages[] = {"predict", "preprocess", "submap", "register", "gate", "recover", "total"};
  std::map<std::string, MsHistogram> hist;
  std::map<std::string, int> status_count{{"ok", 0}, {"rejected", 0}, {"recovered", 0}, {"lost", 0}};
  int relocalizations = 0;
  std::vector<double> rss_samples_mb;
  const bool tty = o.progress && ::isatty(2);
  auto last_bar = Clock::now();
  PointCloud aligned;
  const std::size_t total = n * std::size_t(o.loop);
  const double period = n > 1 ? (stamps.back() - stamps.front()) + (stamps[1] - stamps[0]) : 0.1;
  std::size_t done = 0;
  // Forced failures: steps at which an odometry jump or a kidnapping happens (spread out, seeded).
  struct Injection {
    std::size_t step;
    std::string kind;
    Pose3 jump = Pose3::Identity();
    std::string status;  // at the step
    bool detected = false;
    double err_after_m = -1.0;
  };
  std::vector<Injection> inj;
  const int n_inj = o.inject_odom_jumps + o.inject_kidnaps;
  if (n_inj > 0) {
    if (gt.empty()) throw InvalidInput("localize: failure injection needs ground truth (--gt)");
    if (o.inject_odom_jumps > 0 && odom.empty()) throw InvalidInput("localize: odometry jumps need --odom");
    const std::size_t usable = n > std::size_t(o.inject_kidnaps * o.kidnap_skip) ? n - std::size_t(o.inject_kidnaps * o.kidnap_skip) : 0;
    const std::size_t spacing = usable / std::size_t(n_inj + 1);
    if (spacing < std::size_t(o.recovery_window + 2))
      throw InvalidInput(fmt::format("localize: {} scans are too few for {} injections ({} apart, need {})", n, n_inj, spacing,
                                     o.recovery_window + 2));
    std::mt19937 rng(o.inject_seed);
    std::uniform_real_distribution<double> U(0.0, 1.0);
    std::vector<std::string> kinds;
    for (int i = 0; i < o.inject_odom_jumps; ++i) kinds.push_back("odom_jump");
    for (int i = 0; i < o.inject_kidnaps; ++i) kinds.push_back("kidnap");
    std::shuffle(kinds.begin(), kinds.end(), rng);
    for (int i = 0; i < n_inj; ++i) {
      Injection e;
      e.step = spacing * std::size_t(i + 1) + std::size_t(U(rng) * double(spacing / 3));
      e.kind = kinds[std::size_t(i)];
      const double a = 2 * M_PI * U(rng), m = 1.0 + U(rng), yaw = (5.0 + 15.0 * U(rng)) * (U(rng) < 0.5 ? -1 : 1) * M_PI / 180.0;
      e.jump = poseFromXYZRPY(m * std::cos(a), m * std::sin(a), 0.0, 0.0, 0.0, yaw);
      inj.push_back(e);
    }
  }
  std::size_t next_inj = 0, skip = 0;
  Pose3 J = Pose3::Identity();  // accumulated effect of the injections on the odometry (left factor)
  Trajectory gt_steps;
  std::vector<double> err_steps;  // per step (only with injections, bounded by the input)

  for (int pass = 0; pass < o.loop; ++pass) {
    loc.setInitialPose(T_init);
    next_inj = 0;
    skip = 0;
    J = Pose3::Identity();
    for (std::size_t k = 0; k < n; ++k, ++done) {
      bool injected_here = false;
      // The odometry handed to the localizer is K * odom[f]: the odometry of the scan's own time
      // (f), so its deltas stay the robot's real motion, with K holding what the injections did.
      if (pass == 0 && next_inj < inj.size() && inj[next_inj].step == k) {
        const std::size_t f_prev = k - 1 + skip;  // k >= 1: injections never come first
        if (inj[next_inj].kind == "kidnap") {
          // Carried away: the scans jump kidnap_skip frames ahead; the odometry does not notice
          // (it reports one ordinary step) and then goes on with the motion from there.
          skip += std::size_t(o.kidnap_skip);
          if (!odom.empty() && k + skip < n) J = J * odomAt(f_prev + 1) * odomAt(k + skip).inverse();
        } else if (k + skip < n) {
          // The odometry estimate jumps (in the LiDAR frame at that scan) and keeps the offset:
          // later deltas are right again, the pose stays off.
          const Pose3 O = odomAt(k + skip);
          J = J * O * inj[next_inj].jump * O.inverse();
        }
        injected_here = true;
      }
      const std::size_t f = k + skip;  // file (and ground-truth) index of this step
      if (f >= n) break;
      PointCloud scan = readPointCloud(files[f], ro);
      scan.stamp = stamps[k] + pass * period;
      const auto res = odom.empty() ? loc.process(scan) : loc.process(scan, J * odomAt(f));
      if (pass == 0 && !gt.empty()) gt_steps.push_back({scan.stamp, gtAt(f)});
      if (injected_here) {
        inj[next_inj].status = toString(res.status);
        inj[next_inj].detected = res.status != LocalizationStatus::Ok;
        ++next_inj;
      }
      const Pose3& T = res.T_world_lidar;
      const Eigen::Quaterniond q(T.rotation());
      const Eigen::Vector3d p = T.translation();
      tum.s() << fmt::format("{:.9f} {:.9g} {:.9g} {:.9g} {:.9g} {:.9g} {:.9g} {:.9g}\n", res.stamp, p.x(), p.y(), p.z(), q.x(),
                             q.y(), q.z(), q.w());
      double ep = std::nan(""), er = std::nan("");
      if (!gt.empty()) {
        const Pose3 E = gtAt(f).inverse() * T;
        ep = E.translation().norm();
        er = rotationAngle(E) * 180.0 / M_PI;
        if (pass == 0 && !inj.empty()) err_steps.push_back(ep);
      }
      const auto& c = res.covariance;
      auto m = [&](const char* s) { return res.milliseconds.count(s) ? res.milliseconds.at(s) : 0.0; };
      csv.s() << fmt::format(
          "{},{:.9f},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.6g},{:.6g},{:.6g},{:.6g},{:.6g},{:.6g},{:.6g},{:.6g},{:.4f},{:.4f},{:.5f},"
          "{},{},{},{},{},{},{},{},{:.4f},{:.4f},{:.4f},{:.4f},{:.4f},{:.4f},{:.4f},{:.6g},{:.6g},{:.4f},{:.4f},{:.4f},{:.4f},{:.4f}\n",
          done, res.stamp, p.x(), p.y(), p.z(), q.x(), q.y(), q.z(), q.w(), c(0, 0), c(1, 1), c(2, 2), c(3, 3), c(4, 4), c(5, 5),
          res.fitness, res.rmse_m, res.inlier_ratio, res.map_inlier_ratio, res.map_rmse_m, res.inliers, res.iterations, toString(res.status),
          csvFlags(res.gate_flags), res.relocalized ? 1 : 0, res.candidates_scored, res.scan_points, res.submap_points,
          m("predict"), m("preprocess"), m("submap"), m("register"), m("gate"), m("recover"), m("total"), ep, er,
          m("submap_extract"), m("submap_target"), m("register_source"), m("register_optimize"), m("register_report"));
      for (const char* s : stages) hist[s].add(m(s));
      ++status_count[toString(res.status)];
      relocalizations += res.relocalized ? 1 : 0;
      if (!o.ply.empty() && pass == 0 && !scan.empty()) {
        aligned.append(transformCloud(voxelDownsample(scan, 0.1), T));
        if (aligned.size() > 2000000) aligned = voxelDownsample(aligned, 0.1);
      }
      // About 40 RSS samples over the run, whatever its length (fixed-size record).
      if (total >= 40 ? (done % (total / 40) == 0) : true)
        if (rss_samples_mb.size() < 64) rss_samples_mb.push_back(double(residentBytes()) / 1048576.0);
      if (tty && (std::chrono::duration<double>(Clock::now() - last_bar).count() > 0.1 || done + 1 == total)) {
        progressBar(done + 1, total, hist["total"].mean(), toString(res.status));
        last_bar = Clock::now();
      }
    }
  }
  if (tty) std::fprintf(stderr, "\n");
  // The PLY first: if it fails, the uncommitted trajectory and per-scan files are removed too.
  if (!o.ply.empty()) {
    if (aligned.empty()) throw InvalidInput("localize: --ply: no aligned scan points");
    writePointCloud(o.ply, voxelDownsample(aligned, 0.1));
  }
  tum.commit();
  csv.commit();

  nlohmann::json j;
  j["label"] = o.label;
  j["scans"] = n;
  j["loop"] = o.loop;
  j["steps"] = total;
  j["method"] = toString(o.config.registration.method);
  j["submap"] = o.config.registration.method == RegistrationMethod::Direct ? "level_set" : toString(o.config.submap);
  j["backend"] = toString(o.config.backend);
  j["registration_backend"] = toString(o.config.registration.backend);
  j["sensor"] = rig.sensor.name;
  j["init_source"] = init_source;
  j["status_counts"] = status_count;
  j["relocalizations"] = relocalizations;
  j["map_points"] = map->points.size();
  j["map_load_ms"] = map_ms;
  nlohmann::json msj;
  for (const char* s : stages) msj[s] = hist[s].json();
  j["ms"] = msj;
  j["wall_s"] = std::chrono::duration<double>(Clock::now() - wall0).count();
  j["rss_start_mb"] = double(rss0) / 1048576.0;
  j["rss_end_mb"] = double(residentBytes()) / 1048576.0;
  j["peak_rss_mb"] = double(peakResidentBytes()) / 1048576.0;
  j["rss_samples_mb"] = rss_samples_mb;
  j["config_yaml"] = toYaml(o.config);
  j["outputs"] = {{"trajectory", o.out + "/trajectory.tum"}, {"per_scan", o.out + "/per_scan.csv"}};
  if (!gt.empty()) {
    // Evaluate the first pass (the trajectory file streamed to disk, read back).
    Trajectory est = readTrajectory(o.out + "/trajectory.tum", TrajectoryFormat::Tum);
    if (est.size() > gt_steps.size()) est.resize(gt_steps.size());
    TrajectoryMetricsSettings ms;
    ms.max_dt_s = 1e-6;
    j["metrics"] = nlohmann::json::parse(toJson(evaluateTrajectory(est, gt_steps, ms)));
    j["groundtruth"] = o.gt;
  }
  if (!inj.empty()) {
    nlohmann::json list = nlohmann::json::array();
    int detected = 0, recovered = 0, done_inj = 0;
    for (std::size_t i = 0; i < inj.size(); ++i) {
      if (inj[i].status.empty()) continue;  // not reached (kidnap skips ran past the end)
      ++done_inj;
      const std::size_t at = std::min(inj[i].step + std::size_t(o.recovery_window), err_steps.size() - 1);
      inj[i].err_after_m = err_steps[at];
      detected += inj[i].detected;
      recovered += inj[i].err_after_m < 0.2;
      list.push_back({{"step", inj[i].step}, {"kind", inj[i].kind}, {"status", inj[i].status}, {"detected", inj[i].detected},
                      {"err_after_m", inj[i].err_after_m}});
    }
    j["injections"] = {{"count", done_inj}, {"detected", detected}, {"recovered", recovered},
                       {"recovery_window_scans", o.recovery_window}, {"list", list}};
  }
  writeTextAtomic(o.out + "/summary.json", j.dump(2) + "\n");
  return j;
}
}  // namespace

}  // namespace vdbloc::cli
