// Point transform on each backend (the wiring kernel; a memory-bound baseline).
#include <benchmark/benchmark.h>

#include <random>

#include "vdbloc/core/transform.hpp"

using namespace vdbloc;

static void BM_Transform(benchmark::State& st, Backend b) {
  if (b == Backend::Cuda && !cudaStatus().available) { st.SkipWithError("no CUDA device"); return; }
  if (b == Backend::Vulkan && !vulkanStatus(true).available) { st.SkipWithError("no Vulkan device"); return; }
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> u(-50.f, 50.f);
  PointCloud c;
  for (long i = 0; i < st.range(0); ++i) c.push_back({u(rng), u(rng), u(rng)});
  PointCloud out = c;
  const Pose3 T = poseFromXYZRPY(1, 2, 3, 0.1, 0.2, 0.3);
  for (auto _ : st) {
    transformPoints(c.points.data(), out.points.data(), c.size(), T, b);
    benchmark::DoNotOptimize(out.points.data());
  }
  st.SetItemsProcessed(st.iterations() * st.range(0));
}
BENCHMARK_CAPTURE(BM_Transform, cpu, Backend::Cpu)->Arg(100000)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Transform, cuda, Backend::Cuda)->Arg(100000)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Transform, vulkan, Backend::Vulkan)->Arg(100000)->Unit(benchmark::kMicrosecond);
