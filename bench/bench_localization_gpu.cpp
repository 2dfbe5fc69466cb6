// Localization step per backend for a full OS0-128 scan (131,072 rays), the GPU target
// (<= 2 ms on the H100). The CPU rows are the baseline measured in the same run.
//   build/bench/vdbloc_bench --benchmark_filter=BM_LocStepOs0
#include <benchmark/benchmark.h>

#include <map>
#include <random>
#include <string>

#include "../tests/localization_scene.hpp"
#include "vdbloc/core/backend.hpp"
#include "vdbloc/localization/localizer.hpp"

using namespace vdbloc;

namespace {

struct Os0Data {
  test::RoomScene scene;
  SensorModel sensor = SensorModel::preset("os0-128");
  std::shared_ptr<const LocalizationMap> map;
  std::vector<Pose3> gt;
  std::vector<PointCloud> scans;
  Os0Data() {
    map = std::make_shared<LocalizationMap>(LocalizationMap::fromPoints(scene.mapCloud(0.1), true, 0.1));
    std::mt19937 rng(3);
    const int n = 40;  // 0.35 m per scan along the room path
    for (int k = 0; k < n; ++k) {
      gt.push_back(test::roomPath(double(k) / (n - 1)));
      scans.push_back(scene.scan(sensor, gt.back(), rng, 0.01, 1));  // every column: 128 x 1024 rays
      scans.back().stamp = 0.1 * k;
    }
  }
};

const Os0Data& os0() {
  static const Os0Data d;
  return d;
}

void BM_LocStepOs0(benchmark::State& state, RegistrationMethod method, Backend backend) {
  if (backend == Backend::Cuda && !cudaStatus().available) {
    state.SkipWithError("no CUDA device");
    return;
  }
  if (backend == Backend::Vulkan && !vulkanStatus(true).available) {
    state.SkipWithError("Vulkan unavailable");
    return;
  }
  const auto& d = os0();
  LocalizerConfig c;
  c.registration.method = method;
  c.backend = backend;               // raycast submap and candidate scoring
  c.registration.backend = backend;  // registration hot paths
  Localizer loc(d.map, d.sensor, c);
  loc.setInitialPose(d.gt[0]);
  std::size_t k = 0, ok = 0, steps = 0;
  double err = 0;
  std::map<std::string, double> stage_ms;
  for (auto _ : state) {
    if (k == d.scans.size()) {
      k = 0;
      loc.setInitialPose(d.gt[0]);
    }
    const auto r = loc.process(d.scans[k], d.gt[k]);
    ok += r.status == LocalizationStatus::Ok;
    for (const auto& [k_ms, v] : r.milliseconds) stage_ms[k_ms] += v;
    err += (r.T_world_lidar.translation() - d.gt[k].translation()).norm();
    ++k;
    ++steps;
  }
  state.counters["ok_ratio"] = double(ok) / double(steps);
  state.counters["mean_err_m"] = err / double(steps);
  state.counters["scan_points"] = double(d.scans[0].size());
  for (const auto& [k_ms, v] : stage_ms) state.counters[k_ms + "_ms"] = v / double(steps);
}
BENCHMARK_CAPTURE(BM_LocStepOs0, gicp_cpu, RegistrationMethod::Gicp, Backend::Cpu)->Unit(benchmark::kMillisecond)->Iterations(40);
BENCHMARK_CAPTURE(BM_LocStepOs0, gicp_cuda, RegistrationMethod::Gicp, Backend::Cuda)->Unit(benchmark::kMillisecond)->Iterations(200);
BENCHMARK_CAPTURE(BM_LocStepOs0, gicp_vulkan, RegistrationMethod::Gicp, Backend::Vulkan)->Unit(benchmark::kMillisecond)->Iterations(200);
BENCHMARK_CAPTURE(BM_LocStepOs0, ndt_cpu, RegistrationMethod::Ndt, Backend::Cpu)->Unit(benchmark::kMillisecond)->Iterations(40);
BENCHMARK_CAPTURE(BM_LocStepOs0, ndt_cuda, RegistrationMethod::Ndt, Backend::Cuda)->Unit(benchmark::kMillisecond)->Iterations(200);
BENCHMARK_CAPTURE(BM_LocStepOs0, ndt_vulkan, RegistrationMethod::Ndt, Backend::Vulkan)->Unit(benchmark::kMillisecond)->Iterations(200);

}  // namespace
