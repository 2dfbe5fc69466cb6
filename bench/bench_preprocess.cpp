// Scan preprocessing (range filter 0.5..80 m + 0.25 m voxel downsampling) of one OS0-128-sized
// scan (131,072 points) per backend: the localizer's step 2. The CUDA rows include the upload,
// every kernel, the download and the copy into the output cloud (wall time per scan).
//   build/bench/vdbloc_bench --benchmark_filter='BM_Preprocess'
#include <benchmark/benchmark.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/point_types.h>

#include <cmath>
#include <random>

#include "../tests/localization_scene.hpp"
#include "../tests/preprocess_clouds.hpp"
#include "vdbloc/core/backend.hpp"
#include "vdbloc/core/preprocess.hpp"
#include "vdbloc/sensor/sensor_model.hpp"

using namespace vdbloc;

namespace {

bool skipUnavailable(benchmark::State& st, Backend b) {
  if (b == Backend::Cuda && !cudaStatus().available) {
    st.SkipWithError("no CUDA device");
    return true;
  }
  return false;
}

/// The OS0-128 scan of bench_localization's BM_LocStepOs0 (the test room, first pose of the path).
const PointCloud& locScan() {
  static const PointCloud c = [] {
    test::RoomScene scene;
    std::mt19937 rng(3);
    return scene.scan(SensorModel::preset("os0-128"), test::roomPath(0.0), rng, 0.01, 1);
  }();
  return c;
}

void run(benchmark::State& st, const PointCloud& scan, Backend b) {
  if (skipUnavailable(st, b)) return;
  ScanPreprocessor pre(b);
  const ScanPreprocessSettings s;  // 0.5 .. 80 m, 0.25 m
  std::size_t out_points = pre.process(scan, s).size();  // warm-up: buffers allocated once
  for (auto _ : st) {
    PointCloud out = pre.process(scan, s);
    out_points = out.size();
    benchmark::DoNotOptimize(out.points.data());
  }
  st.counters["in_points"] = double(scan.size());
  st.counters["out_points"] = double(out_points);
  st.counters["ran_cuda"] = pre.lastBackend() == Backend::Cuda ? 1.0 : 0.0;
  st.SetItemsProcessed(st.iterations() * std::int64_t(scan.size()));
}

void BM_Preprocess(benchmark::State& st, Backend b) {
  static const PointCloud scan = test::os0LikeScan(1, false);
  run(st, scan, b);
}

void BM_PreprocessLocScan(benchmark::State& st, Backend b) { run(st, locScan(), b); }

/// preprocessScan: a fresh ScanPreprocessor per scan (device and pinned allocations every time).
void BM_PreprocessOneShot(benchmark::State& st, Backend b) {
  if (skipUnavailable(st, b)) return;
  static const PointCloud scan = test::os0LikeScan(1, false);
  for (auto _ : st) {
    PointCloud out = preprocessScan(scan, 0.5, 80.0, 0.25, b);
    benchmark::DoNotOptimize(out.points.data());
  }
}

/// Peer: the same range filter (a loop, as in vdbloc's CPU path) into a pcl::PointXYZ cloud, then
/// pcl::VoxelGrid at 0.25 m (centroids too; its own output order). Single-threaded, as PCL's filter is.
void BM_PreprocessPcl(benchmark::State& st) {
  static const PointCloud scan = test::os0LikeScan(1, false);
  std::size_t out_points = 0;
  for (auto _ : st) {
    pcl::PointCloud<pcl::PointXYZ>::Ptr kept(new pcl::PointCloud<pcl::PointXYZ>);
    kept->reserve(scan.size());
    for (const auto& p : scan.points) {
      if (!std::isfinite(p.x()) || !std::isfinite(p.y()) || !std::isfinite(p.z())) continue;
      const double r2 = p.head<3>().cast<double>().squaredNorm();
      if (r2 >= 0.25 && r2 <= 6400.0) kept->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
    }
    pcl::VoxelGrid<pcl::PointXYZ> vg;
    vg.setInputCloud(kept);
    vg.setLeafSize(0.25f, 0.25f, 0.25f);
    pcl::PointCloud<pcl::PointXYZ> out;
    vg.filter(out);
    out_points = out.size();
    benchmark::DoNotOptimize(out.points.data());
  }
  st.counters["in_points"] = double(scan.size());
  st.counters["out_points"] = double(out_points);
}

}  // namespace

BENCHMARK(BM_PreprocessPcl)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Preprocess, cpu, Backend::Cpu)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Preprocess, cuda, Backend::Cuda)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_PreprocessLocScan, cpu, Backend::Cpu)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_PreprocessLocScan, cuda, Backend::Cuda)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_PreprocessOneShot, cuda, Backend::Cuda)->Unit(benchmark::kMillisecond)->UseRealTime();
