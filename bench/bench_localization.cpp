// Localization benchmarks: time per localization step (VLP-16 scan) per submap mode and method, the
// step per backend on a full OS0-128 scan, candidate scoring by batched virtual scans, and memory
// over a 10,000-scan looped run.
//   build/bench/vdbloc_bench --benchmark_filter=BM_Loc
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <fstream>
#include <map>
#include <random>
#include <string>

#include "../tests/localization_scene.hpp"
#include "vdbloc/core/backend.hpp"
#include "vdbloc/localization/localizer.hpp"

using namespace vdbloc;

namespace {

/// The test room, its map, a path and full scans of one sensor along it.
struct Data {
  test::RoomScene scene;
  SensorModel sensor;
  std::shared_ptr<const LocalizationMap> map;
  std::vector<Pose3> gt;
  std::vector<PointCloud> scans;
  Data(const std::string& sensor_name, int n, unsigned seed) : sensor(SensorModel::preset(sensor_name)) {
    map = std::make_shared<LocalizationMap>(LocalizationMap::fromPoints(scene.mapCloud(0.1), true, 0.1));
    std::mt19937 rng(seed);
    for (int k = 0; k < n; ++k) {
      gt.push_back(test::roomPath(double(k) / (n - 1)));
      scans.push_back(scene.scan(sensor, gt.back(), rng, 0.01, 1));  // every column (VLP-16: 16 x 1800 rays)
      scans.back().stamp = 0.1 * k;
    }
  }
};

/// VLP-16, 100 scans 0.14 m apart (1.4 m/s at 10 Hz).
const Data& data() {
  static const Data d("vlp16", 100, 1);
  return d;
}

/// OS0-128 (128 x 1024 rays), 40 scans 0.35 m apart: the GPU step case.
const Data& os0Data() {
  static const Data d("os0-128", 40, 3);
  return d;
}

double rssMb() {
  std::ifstream f("/proc/self/statm");
  std::size_t size = 0, res = 0;
  f >> size >> res;
  return double(res * std::size_t(::sysconf(_SC_PAGESIZE))) / 1048576.0;
}

void runSteps(benchmark::State& state, LocalizerConfig cfg, const Data& d = data()) {
  Localizer loc(d.map, d.sensor, cfg);
  std::size_t k = 0, ok = 0, steps = 0;
  double err = 0;
  std::map<std::string, double> stage_ms;
  loc.setInitialPose(d.gt[0]);
  for (auto _ : state) {
    if (k == d.scans.size()) {  // loop: back to the start
      k = 0;
      loc.setInitialPose(d.gt[0]);
    }
    // Odometry = ground truth here: the step cost is what is measured, accuracy is in the tests.
    const auto r = loc.process(d.scans[k], d.gt[k]);
    ok += r.status == LocalizationStatus::Ok;
    for (const auto& [name, ms] : r.milliseconds) stage_ms[name] += ms;
    err += (r.T_world_lidar.translation() - d.gt[k].translation()).norm();
    ++k;
    ++steps;
  }
  state.counters["ok_ratio"] = double(ok) / double(steps);
  state.counters["mean_err_m"] = err / double(steps);
  state.counters["scan_points"] = double(d.scans[0].size());
  for (const auto& [name, ms] : stage_ms) state.counters[name + "_ms"] = ms / double(steps);
}

void BM_LocStep(benchmark::State& state, SubmapMode submap, RegistrationMethod method) {
  LocalizerConfig c;
  c.submap = submap;
  c.registration.method = method;
  runSteps(state, c);
}
BENCHMARK_CAPTURE(BM_LocStep, gicp_raycast, SubmapMode::Raycast, RegistrationMethod::Gicp)->Unit(benchmark::kMillisecond)->Iterations(200);
BENCHMARK_CAPTURE(BM_LocStep, gicp_radius, SubmapMode::Radius, RegistrationMethod::Gicp)->Unit(benchmark::kMillisecond)->Iterations(200);
BENCHMARK_CAPTURE(BM_LocStep, gicp_whole, SubmapMode::Whole, RegistrationMethod::Gicp)->Unit(benchmark::kMillisecond)->Iterations(200);
BENCHMARK_CAPTURE(BM_LocStep, ndt_raycast, SubmapMode::Raycast, RegistrationMethod::Ndt)->Unit(benchmark::kMillisecond)->Iterations(200);
BENCHMARK_CAPTURE(BM_LocStep, ndt_radius, SubmapMode::Radius, RegistrationMethod::Ndt)->Unit(benchmark::kMillisecond)->Iterations(200);
BENCHMARK_CAPTURE(BM_LocStep, icp_raycast, SubmapMode::Raycast, RegistrationMethod::Icp)->Unit(benchmark::kMillisecond)->Iterations(200);
BENCHMARK_CAPTURE(BM_LocStep, direct, SubmapMode::Raycast, RegistrationMethod::Direct)->Unit(benchmark::kMillisecond)->Iterations(200);

/// Localization step per backend on a full OS0-128 scan (GPU target <= 2 ms); the CPU rows are the
/// baseline of the same run. Submap cast and registration hot paths run on `backend`.
void BM_LocStepOs0(benchmark::State& state, RegistrationMethod method, Backend backend,
                   SubmapMode submap = SubmapMode::Raycast) {
  if (backend == Backend::Cuda && !cudaStatus().available) {
    state.SkipWithError("no CUDA device");
    return;
  }
  if (backend == Backend::Vulkan && !vulkanStatus(true).available) {
    state.SkipWithError("Vulkan unavailable");
    return;
  }
  LocalizerConfig c;
  c.registration.method = method;
  c.backend = backend;
  c.registration.backend = backend;
  c.submap = submap;
  runSteps(state, c, os0Data());
}
BENCHMARK_CAPTURE(BM_LocStepOs0, gicp_cpu, RegistrationMethod::Gicp, Backend::Cpu)->Unit(benchmark::kMillisecond)->Iterations(40);
BENCHMARK_CAPTURE(BM_LocStepOs0, gicp_cuda, RegistrationMethod::Gicp, Backend::Cuda)->Unit(benchmark::kMillisecond)->Iterations(200);
BENCHMARK_CAPTURE(BM_LocStepOs0, gicp_vulkan, RegistrationMethod::Gicp, Backend::Vulkan)->Unit(benchmark::kMillisecond)->Iterations(200);
BENCHMARK_CAPTURE(BM_LocStepOs0, ndt_cpu, RegistrationMethod::Ndt, Backend::Cpu)->Unit(benchmark::kMillisecond)->Iterations(40);
BENCHMARK_CAPTURE(BM_LocStepOs0, ndt_cuda, RegistrationMethod::Ndt, Backend::Cuda)->Unit(benchmark::kMillisecond)->Iterations(200);
BENCHMARK_CAPTURE(BM_LocStepOs0, ndt_vulkan, RegistrationMethod::Ndt, Backend::Vulkan)->Unit(benchmark::kMillisecond)->Iterations(200);
// the whole map as the target (built and uploaded once, Autoware-style NDT): no submap stage
BENCHMARK_CAPTURE(BM_LocStepOs0, ndt_whole_cpu, RegistrationMethod::Ndt, Backend::Cpu, SubmapMode::Whole)->Unit(benchmark::kMillisecond)->Iterations(40);
BENCHMARK_CAPTURE(BM_LocStepOs0, ndt_whole_cuda, RegistrationMethod::Ndt, Backend::Cuda, SubmapMode::Whole)->Unit(benchmark::kMillisecond)->Iterations(200);
BENCHMARK_CAPTURE(BM_LocStepOs0, gicp_whole_cuda, RegistrationMethod::Gicp, Backend::Cuda, SubmapMode::Whole)->Unit(benchmark::kMillisecond)->Iterations(200);

/// Candidate scoring: 512 poses x 600 scan rays in one batched cast.
void BM_LocCandidateScoring(benchmark::State& state, Backend backend) {
  const auto& d = data();
  if (backend == Backend::Vulkan && !vulkanStatus(true).available) {
    state.SkipWithError("Vulkan unavailable");
    return;
  }
  if (backend == Backend::Cuda && !cudaStatus().available) {
    state.SkipWithError("CUDA unavailable");
    return;
  }
  LocalizerConfig c;
  c.backend = backend;
  Localizer loc(d.map, d.sensor, c);
  std::vector<Pose3> cands;
  for (int i = 0; i < 512; ++i)
    cands.push_back(d.gt[50] * poseFromXYZRPY(0.1 * (i % 8) - 0.4, 0.1 * ((i / 8) % 8) - 0.4, 0, 0, 0, 0.05 * (i / 64) - 0.2));
  double best = 0;
  for (auto _ : state) {
    const auto s = loc.scoreCandidates(d.scans[50], cands);
    best = *std::max_element(s.begin(), s.end());
  }
  state.counters["rays_per_s"] = benchmark::Counter(512.0 * 600.0, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["best_score"] = best;
}
BENCHMARK_CAPTURE(BM_LocCandidateScoring, cpu, Backend::Cpu)->Unit(benchmark::kMillisecond)->Iterations(5);
BENCHMARK_CAPTURE(BM_LocCandidateScoring, vulkan, Backend::Vulkan)->Unit(benchmark::kMillisecond)->Iterations(2);
BENCHMARK_CAPTURE(BM_LocCandidateScoring, cuda, Backend::Cuda)->Unit(benchmark::kMillisecond)->Iterations(20);

/// Memory over a long looped run: RSS after warm-up (1,000 steps) and at 10,000 steps.
void BM_LocLongRunMemory(benchmark::State& state) {
  const auto& d = data();
  for (auto _ : state) {
    Localizer loc(d.map, d.sensor);
    loc.setInitialPose(d.gt[0]);
    double rss_1k = 0, rss_end = 0;
    std::size_t ok = 0;
    const std::size_t steps = std::size_t(state.range(0));
    for (std::size_t i = 0; i < steps; ++i) {
      const std::size_t k = i % d.scans.size();
      if (k == 0) loc.setInitialPose(d.gt[0]);
      PointCloud s = d.scans[k];
      s.stamp = 0.1 * double(i);
      ok += loc.process(s, d.gt[k]).status == LocalizationStatus::Ok;
      if (i + 1 == 1000) rss_1k = rssMb();
    }
    rss_end = rssMb();
    state.counters["rss_after_1k_mb"] = rss_1k;
    state.counters["rss_end_mb"] = rss_end;
    state.counters["rss_growth_mb"] = rss_end - rss_1k;
    state.counters["ok_ratio"] = double(ok) / double(steps);
  }
}
BENCHMARK(BM_LocLongRunMemory)->Arg(10000)->Unit(benchmark::kSecond)->Iterations(1);

}  // namespace
