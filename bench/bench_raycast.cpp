// Virtual scanner throughput and latency (docs/benchmarks.md, ## raycast):
//   rays/s per backend for VLP-16 (28,800 rays) and OS0-128 (131,072 rays), one pose and a batch of
//   64, on hdl_map and on a map built from balm_seq scans + poses; the naive NanoVDB ZeroCrossing
//   march on the same grid and rays in the same run; submap extraction latency (raycast vs radius
//   crop); map build time and grid bytes per map point.
// Data: $VDBLOC_DATA_DIR (else the configured ../shared/data); absent data -> the benchmark is
// skipped with a message. Vulkan runs only on a non-CPU device unless VDBLOC_BENCH_VULKAN=1 (lavapipe
// is far too slow for these ray counts). VDBLOC_BENCH_MAPS=sphere,hdl,balm picks the maps (sphere:
// generated, the reference scene; needs no data).
#include <benchmark/benchmark.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <type_traits>
#include <unordered_map>

#if defined(__x86_64__) || defined(__i386__)
#include <x86intrin.h>
#endif

#include <nanovdb/NanoVDB.h>

#include "../tests/raycast_shapes.hpp"
#include "bench_data.hpp"
#include "raycast/raycast_backends.hpp"
#include "vdbloc/raycast/kernels/raycast_math.hpp"
#include "vdbloc/core/transform.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/io/trajectory_io.hpp"
#include "vdbloc/raycast/virtual_scanner.hpp"

using namespace vdbloc;
namespace fs = std::filesystem;

namespace {

using vdbloc::bench::dataDir;

struct BenchMap {
  LevelSetMap map;
  std::vector<Pose3> poses;  // 64 sensor poses
  std::string error;         // non-empty: skip with this message
  double build_ms = 0.0;
  std::size_t input_points = 0;
};

/// Voxel-hash downsampling (one point per cell, the first).
PointCloud downsample(const PointCloud& c, float cell) {
  std::unordered_map<std::uint64_t, std::size_t> seen;
  PointCloud out;
  for (std::size_t i = 0; i < c.size(); ++i) {
    const Eigen::Vector3f p = c.point(i);
    if (!p.allFinite()) continue;
    const auto k = [&](float x) { return std::uint64_t(std::int64_t(std::floor(x / cell)) + (1 << 20)) & 0x1fffff; };
    const std::uint64_t key = (k(p.x()) << 42) | (k(p.y()) << 21) | k(p.z());
    if (seen.emplace(key, i).second) out.push_back(p);
  }
  return out;
}

BenchMap makeHdl() {
  BenchMap b;
  const fs::path f = dataDir() / "hdl_map/map2.pcd";
  if (!fs::exists(f)) {
    b.error = "hdl_map not found at " + f.string() + " (set VDBLOC_DATA_DIR)";
    return b;
  }
  const PointCloud c = readPointCloud(f.string());
  b.input_points = c.size();
  LevelSetBuildSettings s;  // defaults: 5 cm
  s.source = f.string();
  const auto t0 = std::chrono::steady_clock::now();
  b.map = LevelSetMap::build(c, s);
  b.build_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  for (int k = 0; k < 64; ++k) {  // a ring of poses around the site centre, sensor 0.2 m up, varying heading
    const double a = 2.0 * M_PI * k / 64.0;
    b.poses.push_back(poseFromXYZRPY(6.0 * std::cos(a), 6.0 * std::sin(a), 0.2, 0.0, 0.0, a + 0.5));
  }
  return b;
}

/// The reference scene (a sphere level set, every ray a hit): the sensor inside a 5 m
/// sphere of map points (3 cm apart) built at 5 cm, 64 poses within 1.5 m of its centre. No data
/// needed; with hdl (long misses through a sparse band) it brackets the per-ray cost.
BenchMap makeSphere() {
  BenchMap b;
  const PointCloud c = test::sphereCloud(Eigen::Vector3f::Zero(), 5.0f, 0.03f);
  b.input_points = c.size();
  LevelSetBuildSettings s;  // defaults: 5 cm
  s.source = "sphere R 5 m (generated)";
  const auto t0 = std::chrono::steady_clock::now();
  b.map = LevelSetMap::build(c, s);
  b.build_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  while (b.poses.size() < 64) {
    const Eigen::Vector3d p(1.5 * u(rng), 1.5 * u(rng), 1.5 * u(rng));
    if (p.norm() > 1.5) continue;
    b.poses.push_back(poseFromXYZRPY(p.x(), p.y(), p.z(), 0.2 * u(rng), 0.2 * u(rng), M_PI * u(rng)));
  }
  return b;
}

BenchMap makeBalm() {
  BenchMap b;
  const fs::path dir = dataDir() / "balm_seq";
  if (!fs::exists(dir / "poses.txt")) {
    b.error = "balm_seq not found at " + dir.string() + " (set VDBLOC_DATA_DIR)";
    return b;
  }
  const Trajectory traj = readTrajectory((dir / "poses.txt").string(), TrajectoryFormat::Balm);
  PointCloud acc;
  for (std::size_t i = 0; i < traj.size(); i += 10) {  // every 10th scan (2 Hz -> one per 5 s)
    char name[32];
    std::snprintf(name, sizeof name, "scan_%03zu.pcd", i);
    ReadOptions ro;
    ro.non_finite = NonFinitePolicy::Drop;
    PointCloud s = readPointCloud((dir / name).string(), ro);
    PointCloud near;  // stray returns at hundreds of metres (PEERS) are dropped
    for (std::size_t k = 0; k < s.size(); ++k)
      if (s.point(k).norm() < 60.f) near.push_back(s.point(k));
    acc.append(transformCloud(near, traj[i].T));
  }
  const PointCloud ds = downsample(acc, 0.05f);
  b.input_points = ds.size();
  LevelSetBuildSettings s;
  s.source = dir.string() + " (every 10th scan, 5 cm downsampled)";
  const auto t0 = std::chrono::steady_clock::now();
  b.map = LevelSetMap::build(ds, s);
  b.build_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  for (std::size_t k = 0; k < 64; ++k) b.poses.push_back(traj[std::min(traj.size() - 1, k)].T);
  return b;
}

const BenchMap& benchMap(const std::string& name) {
  static std::mutex mu;
  static std::map<std::string, std::unique_ptr<BenchMap>> cache;
  std::lock_guard<std::mutex> lock(mu);
  auto& slot = cache[name];
  if (!slot) {
    try {
      slot = std::make_unique<BenchMap>(name == "hdl" ? makeHdl() : name == "sphere" ? makeSphere() : makeBalm());
    } catch (const std::exception& e) {
      slot = std::make_unique<BenchMap>();
      slot->error = e.what();
    }
  }
  return *slot;
}

/// Warm-up before a GPU row's timed loop: f repeated for at least kGpuWarmUp of wall time (at
/// least once). One call absorbs uploads and pipeline compilation; the rest gives the clocks time
/// to rise, since the H100 idles at 345 MHz and drops to 800-1,100 MHz between processes and while
/// the host builds a map (nvidia-smi, session 18). It does not keep the Vulkan driver's clocks up
/// over a long process of mostly idle rows: tools/gpu_raycast_variants.sh runs each map's Vulkan
/// rows in a process of their own (docs/benchmarks.md, session 18). CPU rows warm up once.
constexpr double kGpuWarmUp = 0.3;  // seconds
template <typename F>
void warmUp(Backend b, F&& f) {
  const auto t0 = std::chrono::steady_clock::now();
  do f();
  while (b != Backend::Cpu && std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() < kGpuWarmUp);
}

bool backendRunnable(Backend b, std::string* why) {
  if (b == Backend::Cuda) {
    const auto s = cudaStatus();
    if (!s.available) *why = "CUDA unavailable: " + s.reason;
    return s.available;
  }
  if (b == Backend::Vulkan) {
    const auto s = vulkanStatus(true);
    if (!s.available) {
      *why = "Vulkan unavailable: " + s.reason;
      return false;
    }
    const char* e = std::getenv("VDBLOC_BENCH_VULKAN");
    if (s.cpu_device && !(e && std::string(e) == "1")) {
      *why = "Vulkan device is a CPU implementation (" + s.device + "); set VDBLOC_BENCH_VULKAN=1 to run";
      return false;
    }
  }
  return true;
}

/// What a BM_Raycast row casts: the refined cast (the default), plain NanoVDB zero crossing (the
/// naive baseline), or vdbloc's own march stopped at its first voxel-level candidate (refinement
/// off, RaycastSettings::refine = false): the march's share of the refined cast, on the same rays
/// as the naive baseline's march.
enum class CastMode { Refined, Naive, VoxelLevel };

void BM_Raycast(benchmark::State& st, std::string map_name, std::string sensor, int batch, Backend backend, CastMode mode) {
  std::string why;
  if (!backendRunnable(backend, &why)) return st.SkipWithError(why.c_str());
  const BenchMap& bm = benchMap(map_name);
  if (!bm.error.empty()) return st.SkipWithError(bm.error.c_str());
  RaycastSettings rs;
  rs.naive_zero_crossing = mode == CastMode::Naive;
  rs.refine = mode != CastMode::VoxelLevel;
  rs.want_points = false;  // ranges + normals: what particle filters / scan matching consume
  rs.want_map_points = false;
  VirtualScanner vs(bm.map, SensorModel::preset(sensor), backend, rs);
  const std::vector<Pose3> poses(bm.poses.begin(), bm.poses.begin() + batch);
  ScanResult r;
  warmUp(backend, [&] { r = vs.castBatch(poses); });  // uploads, pipeline JIT, clocks
  double kernel_ms = 0.0;
  std::size_t hits = 0;
  const std::clock_t c0 = std::clock();  // process CPU time, all threads
  for (auto _ : st) {
    r = vs.castBatch(poses);
    kernel_ms += r.kernel_ms;
    hits = r.hitCount();
    benchmark::DoNotOptimize(r.range_m.data());
  }
  const double cpu_s = double(std::clock() - c0) / CLOCKS_PER_SEC;
  const double rays = double(r.size());
  // all threads' CPU per ray: steadier than wall time on a shared machine (other jobs steal cores)
  st.counters["cpu_ns_per_ray"] = cpu_s * 1e9 / (rays * double(st.iterations()));
  st.counters["rays"] = rays;
  st.counters["hit_frac"] = double(hits) / rays;
  st.counters["rays_per_s"] = benchmark::Counter(rays * double(st.iterations()), benchmark::Counter::kIsRate);
  st.counters["kernel_Mrays_per_s"] = rays * double(st.iterations()) / (kernel_ms * 1e3);
}

/// max_brushes: RaycastSettings::max_brushes (the rows named .../brushes:N; the others the default).
void BM_Submap(benchmark::State& st, std::string map_name, Backend backend, bool radius_crop, int max_brushes) {
  std::string why;
  if (!backendRunnable(backend, &why)) return st.SkipWithError(why.c_str());
  const BenchMap& bm = benchMap(map_name);
  if (!bm.error.empty()) return st.SkipWithError(bm.error.c_str());
  const SensorModel s = SensorModel::preset("os0-128");
  RaycastSettings rs;
  rs.max_brushes = max_brushes;
  VirtualScanner vs(bm.map, s, backend, rs);
  Submap sub;
  warmUp(backend, [&] { sub = radius_crop ? radiusCropSubmap(bm.map, bm.poses[0], 20.f) : vs.extractSubmap(bm.poses[0]); });
  double kernel_ms = 0.0, points = 0.0;
  std::size_t k = 0;
  const std::clock_t c0 = std::clock();  // process CPU time, all threads
  for (auto _ : st) {
    const Pose3& T = bm.poses[k++ % bm.poses.size()];
    sub = radius_crop ? radiusCropSubmap(bm.map, T, 20.f) : vs.extractSubmap(T);
    kernel_ms += sub.kernel_ms;
    points += double(sub.indices.size());
    benchmark::DoNotOptimize(sub.indices.data());
  }
  // the mean over the iterations' poses (the poses cycle: the last one alone varies with the count)
  st.counters["points"] = points / double(st.iterations());
  st.counters["cpu_ms"] = 1e3 * double(std::clock() - c0) / CLOCKS_PER_SEC / double(st.iterations());
  st.counters["kernel_ms"] = kernel_ms / double(st.iterations());
}

/// A cycle counter for BM_RaycastSplit's shares (the TSC on x86; else steady_clock nanoseconds).
inline std::uint64_t ticks() {
#if defined(__x86_64__) || defined(__i386__)
  return __rdtsc();
#else
  return std::uint64_t(std::chrono::steady_clock::now().time_since_epoch().count());
#endif
}

/// The float grid's accessor with a count of its reads: one leaf probe per cell the refinement
/// loads or per sample it takes (then up to 8 leaf values), a plain value read where a cell's
/// corner has no leaf. The march reads the tree through its own cursor and the masks, not this.
struct CountingAccessor {
  const nanovdb::ReadAccessor<float, 0, 1, 2>* acc;
  mutable std::uint64_t reads = 0;
  const nanovdb::NanoRoot<float>& root() const { return acc->root(); }
  const nanovdb::NanoLeaf<float>* probeLeaf(const nanovdb::Coord& c) const {
    ++reads;
    return acc->probeLeaf(c);
  }
  float getValue(const nanovdb::Coord& c) const {
    ++reads;
    return acc->getValue(c);
  }
};

/// What one pass of BM_RaycastSplit adds up. A resolution is one kern::resolveCandidate call (the
/// counting pass runs it as its two stages, resolveStart and resolveGrazing: the same steps); a
/// steep hit is one whose incidence cosine is >= kern::kMidpointBelowCos (no exit search).
struct SplitStats {
  std::uint64_t march = 0, resolve = 0;  // ticks
  std::uint64_t candidates = 0, hits = 0, steep = 0, no_crossing = 0, brushes = 0;
  std::uint64_t reads_steep = 0, reads_grazing = 0, reads_no_crossing = 0, reads_brush = 0;
  std::vector<std::uint64_t> ray_ticks;
  /// Counting pass: the grid reads of each candidate's two stages (kern::resolveStart, then
  /// kern::resolveGrazing for a grazing crossing: the shell exit search), the candidates of ray r
  /// at [ray_first[r], ray_first[r + 1]).
  std::vector<std::array<std::uint32_t, 2>> cand_reads;
  std::vector<std::uint32_t> ray_first;
  std::vector<std::uint8_t> ray_brushes;  ///< counting pass: each ray's brushes
};

/// A SIMT model of the CUDA wavefront's refinement passes from the counting pass's reads: round k
/// resolves the k-th candidate of every ray that has one, the queue in ray order, 32 lanes to a
/// warp; a warp waits for its lane with the most reads. `whole`: one pass resolves each candidate
/// whole (both stages, the default); `exitq`: the refinement pass does the first stage and an exit pass of its
/// own the grazing crossings' second stage, over the compacted grazing candidates. `ideal`: every
/// lane busy (the reads / 32). Sums over all rounds, in reads per warp slot.
struct WarpModel {
  double whole = 0, exitq = 0, ideal = 0;
};
WarpModel warpModel(const SplitStats& C) {
  WarpModel M;
  const std::size_t rays = C.ray_first.empty() ? 0 : C.ray_first.size() - 1;
  for (std::size_t k = 0;; ++k) {
    std::vector<std::array<std::uint32_t, 2>> q;
    for (std::size_t r = 0; r < rays; ++r)
      if (C.ray_first[r] + k < C.ray_first[r + 1]) q.push_back(C.cand_reads[C.ray_first[r] + k]);
    if (q.empty()) break;
    std::vector<std::uint32_t> exits;
    for (std::size_t w = 0; w < q.size(); w += 32) {
      std::uint32_t both = 0, start = 0;
      for (std::size_t l = w; l < std::min(q.size(), w + 32); ++l) {
        both = std::max(both, q[l][0] + q[l][1]);
        start = std::max(start, q[l][0]);
        M.ideal += double(q[l][0] + q[l][1]) / 32.0;
        if (q[l][1] > 0) exits.push_back(q[l][1]);
      }
      M.whole += both;
      M.exitq += start;
    }
    for (std::size_t w = 0; w < exits.size(); w += 32)
      M.exitq += *std::max_element(exits.begin() + std::ptrdiff_t(w), exits.begin() + std::ptrdiff_t(std::min(exits.size(), w + 32)));
  }
  return M;
}

/// Casts the rays of `batch` poses one by one as kern::castRay does (march to a candidate, resolve
/// it, go on), timing the two steps with tick() (a null tick: no timing) and, with a
/// CountingAccessor, counting the grid reads of each resolution.
template <typename AccT, typename Tick>
void splitCast(const AccT& acc, const BenchMap& bm, int batch, const kern::CastParams& P, const kern::MarchMasks* mm,
               const SensorModel& sensor, const std::vector<Eigen::Vector3f>& dirs, Tick tick, SplitStats& S) {
  constexpr bool counting = std::is_same_v<AccT, CountingAccessor>;
  auto reads = [&]() -> std::uint64_t {
    if constexpr (counting) return acc.reads;
    else return 0;
  };
  for (int p = 0; p < batch; ++p) {
    const kern::Rigid3f T = toRigid3f(bm.poses[std::size_t(p)]);
    for (const Eigen::Vector3f& ds : dirs) {
      const float dir_s[3] = {ds.x(), ds.y(), ds.z()};
      nanovdb::Vec3f o, d;
      kern::sensorRay(T, dir_s, o, d);
      const std::uint64_t r0 = tick();
      if constexpr (counting) S.ray_first.push_back(std::uint32_t(S.cand_reads.size()));
      int ray_brushes = 0;
      kern::RaySetup R;
      kern::MarchState ms;
      if (kern::setupRay(P, o, d, sensor.max_range_m, R, ms)) {
        kern::MarchCursor<AccT> cur(&acc.root(), mm);
        while (true) {
          const std::uint64_t t0 = tick();
          const bool cand = kern::marchRay(acc, R, ms, cur);
          const std::uint64_t t1 = tick();
          S.march += t1 - t0;
          if (!cand) break;
          ++S.candidates;
          const int b0 = ms.brushes;
          const std::uint64_t n0 = reads();
          float t_m;
          nanovdb::Vec3f n;
          bool hit;
          if constexpr (counting) {  // kern::resolveCandidate in its two stages, to count each stage's reads
            float tw = 0.f, c = 0.f;
            const int stage = kern::resolveStart(acc, P, R, ms, t_m, n, tw, c);
            const std::uint64_t n1 = reads();
            hit = stage == kern::kResolvedGrazing ? kern::resolveGrazing(acc, P, R, ms, tw, c, t_m)
                                                  : stage == kern::kResolvedHit;
            S.cand_reads.push_back({std::uint32_t(n1 - n0), std::uint32_t(reads() - n1)});
          } else {  // timed: what the cast runs
            hit = kern::resolveCandidate(acc, P, R, ms, t_m, n);
          }
          S.resolve += tick() - t1;
          const std::uint64_t dn = reads() - n0;
          if (hit) {
            S.hits += t_m >= sensor.min_range_m && t_m <= sensor.max_range_m;
            const bool steep = -n.dot(R.R.d) >= kern::kMidpointBelowCos;
            S.steep += steep;
            (steep ? S.reads_steep : S.reads_grazing) += dn;
            break;
          }
          if (ms.brushes == b0) {
            ++S.no_crossing;
            S.reads_no_crossing += dn;
          } else {
            S.reads_brush += dn;
          }
        }
        S.brushes += std::uint64_t(ms.brushes);
        ray_brushes = ms.brushes;
      }
      if constexpr (counting) S.ray_brushes.push_back(std::uint8_t(std::min(ray_brushes, 255)));
      S.ray_ticks.push_back(tick() - r0);
    }
  }
  if constexpr (counting) S.ray_first.push_back(std::uint32_t(S.cand_reads.size()));
}

/// Where the refined CPU cast of OS0-128 at the map's first `batch` poses spends its time, one
/// thread, ray by ray as kern::castRay casts it: the march to each candidate (kern::marchRay) against
/// the resolution of the candidates (kern::resolveCandidate: the sub-voxel refinement, the surface
/// step and, for grazing rays, the shell exit search). A first pass times the two (timer ticks
/// cost ~20 cycles each, ~2 % of a median ray); a second counts the grid reads of each resolution
/// (CountingAccessor, untimed). Counters: candidates per ray, the share of candidates whose
/// interpolated field shows no crossing (the march goes on), brushes per ray, the time shares, the
/// ray-cost quantiles relative to the median (a one-pose GPU cast lasts about as long as its
/// costliest rays; no maximum: one interrupt inside a ray sets it), the grid reads per resolution
/// by outcome (a steep hit, a grazing hit, no crossing, a brush) and each outcome's share of them,
/// and the SIMT model of the wavefront's refinement passes (warpModel: reads a warp waits for, per
/// ray, with each candidate resolved whole, with the exit search in a pass of its own, and with
/// every lane busy).
void BM_RaycastSplit(benchmark::State& st, std::string map_name, int batch) {
  const BenchMap& bm = benchMap(map_name);
  if (!bm.error.empty()) return st.SkipWithError(bm.error.c_str());
  const auto* grid = static_cast<const nanovdb::FloatGrid*>(bm.map.gridData());
  const kern::CastParams P = detail::castParamsOf(bm.map);
  detail::MarchMaskStore masks;  // as the CPU backend casts (cell distances, no voxel distances)
  detail::buildMarchMasks(bm.map.gridData(), masks, bm.map.indexGridData(), true, false);
  const SensorModel sensor = SensorModel::preset("os0-128");
  const std::vector<Eigen::Vector3f> dirs = sensor.directions();
  SplitStats T, C;
  for (auto _ : st) {
    T = SplitStats();
    const auto acc = grid->getAccessor();
    splitCast(acc, bm, batch, P, &masks.masks, sensor, dirs, ticks, T);
  }
  {
    const auto acc = grid->getAccessor();
    const CountingAccessor cacc{&acc};
    splitCast(cacc, bm, batch, P, &masks.masks, sensor, dirs, [] { return std::uint64_t(0); }, C);
  }
  const double rays = double(T.ray_ticks.size());
  std::sort(T.ray_ticks.begin(), T.ray_ticks.end());
  const auto q = [&](double f) { return double(T.ray_ticks[std::min(T.ray_ticks.size() - 1, std::size_t(f * rays))]); };
  const double med = q(0.5), tot = double(T.march + T.resolve);
  const auto per = [](std::uint64_t a, std::uint64_t b) { return double(a) / double(std::max<std::uint64_t>(b, 1)); };
  st.counters["rays"] = rays;
  st.counters["hit_frac"] = double(T.hits) / rays;
  st.counters["candidates_per_ray"] = double(T.candidates) / rays;
  st.counters["no_crossing_frac"] = per(T.no_crossing, T.candidates);
  st.counters["brushes_per_ray"] = double(T.brushes) / rays;
  st.counters["march_share"] = double(T.march) / tot;
  st.counters["resolve_share"] = double(T.resolve) / tot;
  st.counters["ray_p90_over_p50"] = q(0.9) / med;
  st.counters["ray_p99_over_p50"] = q(0.99) / med;
  st.counters["ray_p999_over_p50"] = q(0.999) / med;
  const std::uint64_t grazing = C.hits - C.steep, brush_calls = C.candidates - C.hits - C.no_crossing;
  const double reads = double(C.reads_steep + C.reads_grazing + C.reads_no_crossing + C.reads_brush);
  st.counters["reads_per_ray"] = reads / rays;
  st.counters["reads_steep_hit"] = per(C.reads_steep, C.steep);
  st.counters["reads_grazing_hit"] = per(C.reads_grazing, grazing);
  st.counters["reads_no_crossing"] = per(C.reads_no_crossing, C.no_crossing);
  st.counters["reads_brush"] = per(C.reads_brush, brush_calls);
  st.counters["share_steep_hit"] = double(C.reads_steep) / reads;
  st.counters["share_grazing_hit"] = double(C.reads_grazing) / reads;
  st.counters["share_no_crossing"] = double(C.reads_no_crossing) / reads;
  st.counters["share_brush"] = double(C.reads_brush) / reads;
  const WarpModel W = warpModel(C);
  st.counters["warp_reads_per_ray_whole"] = W.whole * 32.0 / rays;
  st.counters["warp_reads_per_ray_exitq"] = W.exitq * 32.0 / rays;
  st.counters["warp_reads_per_ray_ideal"] = W.ideal * 32.0 / rays;
  // the rays with more than 4 candidates: those a 64-scan CUDA wavefront leaves to its finish pass
  // (4 rounds on hdl_map), and how many of their candidates are brushes (with overlap=1 each brush
  // waits a round before it marches on)
  std::uint64_t long_rays = 0, long_cands = 0, long_brushes = 0;
  for (std::size_t r = 0; r + 1 < C.ray_first.size(); ++r) {
    const std::uint32_t c = C.ray_first[r + 1] - C.ray_first[r];
    if (c <= 4) continue;
    ++long_rays;
    long_cands += c;
    long_brushes += C.ray_brushes[r];
  }
  st.counters["rays_over_4_candidates_frac"] = double(long_rays) / rays;
  st.counters["their_candidates"] = per(long_cands, long_rays);
  st.counters["their_brushes"] = per(long_brushes, long_rays);
}

void BM_MapBuild(benchmark::State& st, std::string map_name) {
  for (auto _ : st) {
    const BenchMap& bm = benchMap(map_name);  // built once; the time is the first build's
    if (!bm.error.empty()) return st.SkipWithError(bm.error.c_str());
    st.SetIterationTime(bm.build_ms / 1e3);
  }
  const BenchMap& bm = benchMap(map_name);
  if (!bm.error.empty()) return;
  const LevelSetMapInfo& i = bm.map.info();
  st.counters["build_s"] = bm.build_ms / 1e3;
  st.counters["map_points"] = double(i.point_count);
  st.counters["active_voxels"] = double(i.active_voxels);
  st.counters["grid_MB"] = double(i.grid_bytes) / 1e6;
  st.counters["grid_bytes_per_point"] = double(i.grid_bytes) / double(i.point_count);
  st.counters["all_grids_bytes_per_point"] = double(i.grid_bytes + i.index_grid_bytes) / double(i.point_count);
}

struct Registrar {
  Registrar() {
    std::vector<std::string> maps = {"sphere", "hdl", "balm"};
    if (const char* e = std::getenv("VDBLOC_BENCH_MAPS")) {
      maps.clear();
      std::string s = e;
      for (std::size_t p = 0; p <= s.size();) {
        const std::size_t q = std::min(s.find(',', p), s.size());
        if (q > p) maps.push_back(s.substr(p, q - p));
        p = q + 1;
      }
    }
    // VDBLOC_BENCH_RAYCAST_BATCHES=1,4,16,64: the batch sizes (poses per cast) of BM_Raycast (default 1,64)
    std::vector<int> batches = {1, 64};
    if (const char* e = std::getenv("VDBLOC_BENCH_RAYCAST_BATCHES")) {
      batches.clear();
      for (const char* p = e; *p;) {
        char* end = nullptr;
        const long v = std::strtol(p, &end, 10);
        if (end == p) break;
        if (v >= 1 && v <= 64) batches.push_back(int(v));
        p = *end == ',' ? end + 1 : end;
      }
    }
    if (batches.empty()) batches = {1, 64};
    const std::pair<const char*, Backend> backends[] = {{"cpu", Backend::Cpu}, {"cuda", Backend::Cuda}, {"vulkan", Backend::Vulkan}};
    for (const auto& m : maps) {
      benchmark::RegisterBenchmark(("BM_MapBuild/" + m).c_str(), BM_MapBuild, m)
          ->Iterations(1)->UseManualTime()->Unit(benchmark::kMillisecond);
      for (const auto& [bname, b] : backends)
        for (const char* sensor : {"vlp16", "os0-128"})
          for (int batch : batches)
            for (const auto& [mname, mode] : {std::pair<const char*, CastMode>{"refined", CastMode::Refined},
                                               {"naive_zero_crossing", CastMode::Naive},
                                               {"voxel_level", CastMode::VoxelLevel}}) {
              const std::string n = "BM_Raycast/" + m + "/" + sensor + "/poses:" + std::to_string(batch) + "/" + bname + "/" + mname;
              auto* bm = benchmark::RegisterBenchmark(n.c_str(), BM_Raycast, m, std::string(sensor), batch, b, mode);
              bm->Unit(benchmark::kMillisecond)->UseRealTime();
              if (b == Backend::Cpu && batch > 1) bm->Iterations(1);  // 1.8M-8.4M rays: one pass is enough
            }
      for (const auto& [bname, b] : backends)
        for (int mb : {RaycastSettings().max_brushes, 4, 2}) {
          const std::string n = "BM_Submap/" + m + "/os0-128/raycast/" + bname +
                                (mb == RaycastSettings().max_brushes ? "" : "/brushes:" + std::to_string(mb));
          benchmark::RegisterBenchmark(n.c_str(), BM_Submap, m, b, false, mb)->Unit(benchmark::kMicrosecond)->UseRealTime();
        }
      benchmark::RegisterBenchmark(("BM_RaycastSplit/" + m + "/os0-128/poses:4/cpu").c_str(), BM_RaycastSplit, m, 4)
          ->Unit(benchmark::kMillisecond)->Iterations(1);
      benchmark::RegisterBenchmark(("BM_Submap/" + m + "/radius_crop_20m/cpu").c_str(), BM_Submap, m, Backend::Cpu, true,
                                   RaycastSettings().max_brushes)
          ->Unit(benchmark::kMicrosecond)->UseRealTime();
    }
  }
} registrar;

}  // namespace
