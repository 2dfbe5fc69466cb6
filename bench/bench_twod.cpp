// 2D localization benchmarks: AMCL filter update (motion + likelihood field + KLD resampling +
// clustering) vs particle count on the real aces map and scan; beam-model batch; KNN localize.
#include <benchmark/benchmark.h>

#include <filesystem>
#include <memory>

#include "bench_data.hpp"
#include "vdbloc/core/backend.hpp"
#include "vdbloc/twod/amcl.hpp"
#include "vdbloc/twod/knn.hpp"

using namespace vdbloc::twod;

namespace {
struct AcesData {
  std::shared_ptr<const OccupancyGrid> map;
  CarmenLog log;
  bool ok = false;
};
const AcesData& aces() {
  static AcesData d = [] {
    AcesData a;
    const std::string dir = vdbloc::bench::dataFile("carmen2d");
    if (!std::filesystem::exists(dir + "/aces.clf.bz2")) return a;
    a.map = std::make_shared<const OccupancyGrid>(OccupancyGrid::load(dir + "/maps/aces-corrected.yaml"));
    a.log = readCarmenLog(dir + "/aces.clf.bz2");
    a.ok = true;
    return a;
  }();
  return d;
}

// One AMCL filter update per iteration with N particles and 180 beams (likelihood field).
void BM_AmclUpdateLF(benchmark::State& st) {
  const auto& d = aces();
  if (!d.ok) {
    st.SkipWithError("carmen2d data missing (set VDBLOC_DATA_DIR)");
    return;
  }
  AmclSettings s;
  s.min_particles = s.max_particles = static_cast<int>(st.range(0));
  s.max_beams = static_cast<int>(st.range(1));
  s.update_min_d = 0.0;
  s.update_min_a_deg = 0.0;
  s.global_localization = false;
  s.refine_estimate = false;
  s.laser_model = "likelihood_field";
  s.threads = static_cast<int>(st.range(2));  // 0: all cores
  Amcl amcl(d.map, s);
  amcl.initGaussian({0.9, -0.18, -0.45}, {0.05, 0.05, 0.01});
  const auto& scan = d.log.scans[2000];
  Pose2 odom = scan.laser_pose;
  amcl.update(odom, scan);
  int k = 0;
  for (auto _ : st) {
    odom = odom * Pose2((k++ % 2) ? 0.02 : -0.02, 0.0, 0.0);  // a move, so that every call runs the filter
    const auto info = amcl.update(odom, scan);
    benchmark::DoNotOptimize(info.w_avg);
  }
  st.counters["particles"] = static_cast<double>(amcl.particles().size());
  st.counters["beams"] = static_cast<double>(st.range(1));
  st.counters["threads"] = static_cast<double>(st.range(2));
}
BENCHMARK(BM_AmclUpdateLF)
    ->Args({1000, 180, 0})->Args({5000, 180, 0})->Args({5000, 180, 1})->Args({10000, 180, 0})->Args({50000, 180, 0})
    ->Args({200000, 180, 0})->Args({5000, 60, 0})->Unit(benchmark::kMillisecond)->UseRealTime();

// Measurement batch only (N poses x beams), likelihood field vs beam model (rays cast in the grid).
void BM_AmclMeasurementBatch(benchmark::State& st) {
  const auto& d = aces();
  if (!d.ok) {
    st.SkipWithError("carmen2d data missing (set VDBLOC_DATA_DIR)");
    return;
  }
  AmclSettings s;
  s.max_beams = static_cast<int>(st.range(1));
  Amcl amcl(d.map, s);
  std::vector<Pose2> poses;
  for (int i = 0; i < st.range(0); ++i) poses.push_back({0.9 + 1e-4 * (i % 100), -0.18 + 1e-4 * (i / 100 % 100), -0.45});
  const auto model = st.range(2) ? LaserModel::Beam : LaserModel::LikelihoodField;
  const auto backend = st.range(3) ? vdbloc::Backend::Cuda : vdbloc::Backend::Cpu;
  if (backend == vdbloc::Backend::Cuda && !vdbloc::cudaStatus().available) {
    st.SkipWithError("no CUDA device");
    return;
  }
  const auto& scan = d.log.scans[2000];
  for (auto _ : st) benchmark::DoNotOptimize(amcl.logLikelihoods(poses, scan, model, backend));
  st.counters["rays_per_s"] = benchmark::Counter(static_cast<double>(st.range(0) * st.range(1)), benchmark::Counter::kIsIterationInvariantRate);
}
// args: particles, beams, beam model?, cuda?
BENCHMARK(BM_AmclMeasurementBatch)->Args({5000, 180, 0, 0})->Args({5000, 180, 1, 0})->Args({5000, 30, 1, 0})
    ->Args({5000, 180, 0, 1})->Args({5000, 180, 1, 1})->Args({50000, 180, 1, 1})
    ->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_KnnLocalizeRoom(benchmark::State& st) {
  const auto w = World2::knnRoom();
  auto sensor = vdbloc::SensorModel::preset("rplidar");
  std::mt19937_64 rng(1);
  KnnLocalizer loc;
  for (int k = 0; k < 10; ++k) {
    std::vector<RangeScan> refs;
    for (int i = 0; i < 20; ++i) refs.push_back(simulateScan(w, Pose2(1.5 + k, 2.0, 0.0), sensor, ScanNoise{}, rng));
    loc.addNode(KnnLocalizer::buildNode(Pose2(1.5 + k, 2.0, 0.0), refs));
  }
  const auto scan = simulateScan(w, Pose2(4.8, 2.1, st.range(0) * M_PI / 180.0), sensor, ScanNoise{}, rng);
  for (auto _ : st) benchmark::DoNotOptimize(loc.localize(scan, KnnMetric::Euclidean));
}
BENCHMARK(BM_KnnLocalizeRoom)->Arg(0)->Arg(8)->Unit(benchmark::kMillisecond)->UseRealTime();
}  // namespace
