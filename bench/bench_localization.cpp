// Localization benchmarks: time per localization step (VLP-16 scan) per submap mode and method,
// candidate scoring by batched virtual scans, and memory over a 10,000-scan looped run.
//   build/bench/vdbloc_bench --benchmark_filter=BM_Loc
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <fstream>
#include <random>

#include "../tests/localization_scene.hpp"
#include "vdbloc/core/backend.hpp"
#include "vdbloc/localization/localizer.hpp"

using namespace vdbloc;

namespace {

struct Data {
  test::RoomScene scene;
  SensorModel sensor = SensorModel::preset("vlp16");
  std::shared_ptr<const LocalizationMap> map;
  std::vector<Pose3> gt;
  std::vector<PointCloud> scans;
  Data() {
    map = std::make_shared<LocalizationMap>(LocalizationMap::fromPoints(scene.mapCloud(0.1), true, 0.1));
    std::mt19937 rng(1);
    const int n = 100;  // 0.14 m per scan: 1.4 m/s at 10 Hz
    for (int k = 0; k < n; ++k) {
      gt.push_back(test::roomPath(double(k) / (n - 1)));
      // Full VLP-16 scan: 16 x 1800 rays.
      scans.push_back(scene.scan(sensor, gt.back(), rng, 0.01, 1));
      scans.back().stamp = 0.1 * k;
    }
  }
};

const Data& data() {
  static const Data d;
  return d;
}

double rssMb() {
  std::ifstream f("/proc/self/statm");
  std::size_t size = 0, res = 0;
  f >> size >> res;
  return double(res * std::size_t(::sysconf(_SC_PAGESIZE))) / 1048576.0;
}

void runSteps(benchmark::State& state, LocalizerConfig cfg) {
  const auto& d = data();
  Localizer loc(d.map, d.sensor, cfg);
  std::size_t k = 0, ok = 0, steps = 0;
  double err = 0;
  loc.setInitialPose(d.gt[0]);
  for (auto _ : state) {
    if (k == d.scans.size()) {  // loop: back to the start
      k = 0;
      loc.setInitialPose(d.gt[0]);
    }
    // Odometry = ground truth here: the step cost is what is measured, accuracy is in the tests.
    const auto r = loc.process(d.scans[k], d.gt[k]);
    ok += r.status == LocalizationStatus::Ok;
    err += (r.T_world_lidar.translation() - d.gt[k].translation()).norm();
    ++k;
    ++steps;
  }
  state.counters["ok_ratio"] = double(ok) / double(steps);
  state.counters["mean_err_m"] = err / double(steps);
  state.counters["scan_points"] = double(d.scans[0].size());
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
