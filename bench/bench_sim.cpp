// Simulator throughput: exact ray/primitive intersection of the built-in site (rays/s) for a
// VLP-16 and an OS0-128 scan along Spot's walk, one terrestrial scanner station, and the site's
// construction (generation + BVH build). Run: build/bench/vdbloc_bench --benchmark_filter=Sim
#include <benchmark/benchmark.h>

#include "vdbloc/sim/sensors.hpp"
#include "vdbloc/sim/site.hpp"
#include "vdbloc/sim/spot.hpp"

using namespace vdbloc;
using namespace vdbloc::sim;

namespace {
struct World {
  Site site = generateSite(1);
  Scene scene{site.primitives};
  SpotMotion motion{site.path, SpotSettings{}, 1};
};
const World& world() {
  static const World w;
  return w;
}
}  // namespace

static void BM_SimScan(benchmark::State& st, const char* sensor_name) {
  const World& w = world();
  const SensorModel sensor = SensorModel::preset(sensor_name);
  auto pose = [&](double t) { return w.motion.T_world_lidar(t); };
  double t = 0;
  for (auto _ : st) {
    PointCloud c = simulateScan({&w.scene}, sensor, pose, t, ScanSettings{}, 1);
    benchmark::DoNotOptimize(c.points.data());
    t += 0.7;  // poses along the route (hall, stairs, corridor, rooms, yard)
    if (t > w.motion.duration() - 1) t = 0;
  }
  st.counters["rays_per_s"] = benchmark::Counter(static_cast<double>(st.iterations() * sensor.numRays()), benchmark::Counter::kIsRate);
}
BENCHMARK_CAPTURE(BM_SimScan, vlp16, "vlp16")->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_SimScan, os0_128, "os0-128")->Unit(benchmark::kMillisecond)->UseRealTime();

static void BM_SimSurveyStation(benchmark::State& st) {
  const World& w = world();
  SurveySettings s;  // default 0.3 deg steps
  std::size_t rays = 0, k = 0;
  for (auto _ : st) {
    PointCloud c = simulateStation(w.scene, w.site.stations[k++ % w.site.stations.size()], s, 1);
    benchmark::DoNotOptimize(c.points.data());
    rays += static_cast<std::size_t>(360.0 / s.azimuth_step_deg) *
            static_cast<std::size_t>((s.elevation_max_deg - s.elevation_min_deg) / s.elevation_step_deg + 1);
  }
  st.counters["rays_per_s"] = benchmark::Counter(static_cast<double>(rays), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_SimSurveyStation)->Unit(benchmark::kMillisecond)->UseRealTime();

static void BM_SimSiteBuild(benchmark::State& st) {
  for (auto _ : st) {
    Site s = generateSite(1);
    Scene scene(s.primitives);
    benchmark::DoNotOptimize(scene.nodeCount());
  }
}
BENCHMARK(BM_SimSiteBuild)->Unit(benchmark::kMillisecond);
