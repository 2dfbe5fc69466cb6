// CUDA virtual scanner: the map's NanoVDB grids resident in device memory (cudaMalloc + cudaMemcpy of
// the host buffers; never CudaDeviceBuffer), batched poses x rays in one launch, the per-ray math of
// include/vdbloc/raycast/kernels/raycast_math.hpp, submap de-duplication on the device (flag array
// over map points + cub::DeviceSelect::Flagged: ascending, unique indices).
#include <cub/device/device_select.cuh>
#include <cuda_runtime.h>

#include <algorithm>
#include <array>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <utility>
#include <stdexcept>
#include <string>
#include <vector>

#include "cuda_buffers.cuh"
#include "raycast/raycast_backends.hpp"

namespace vdbloc::detail {
namespace {

void check(cudaError_t e, const char* what) {
  if (e != cudaSuccess) {
    cudaGetLastError();
    throw std::runtime_error(std::string("cuda raycast: ") + what + ": " + cudaGetErrorName(e) + ": " + cudaGetErrorString(e));
  }
}

using DevBuf = cudabuf::DeviceBuffer<unsigned char, check>;  // bytes
using PinBuf = cudabuf::PinnedBuffer<unsigned long long, check>;

struct KernelOut {
  std::uint8_t* hit;
  float* range;
  float4* p_sensor;
  float4* p_map;
  float4* normal;
  std::int32_t* map_point;
  std::uint8_t* flags;         // submap: per map point
  unsigned long long* hits;    // submap: hit counter
  unsigned* ray_clk = nullptr;             // clock=1: SM cycles per ray (fused kernel)
  unsigned long long* lane_ns = nullptr;   // clock=1: per thread, globaltimer at its start and its end
  unsigned* lane_sm = nullptr;             // clock=1: per thread, the SM it ran on
};

/// The SM the calling thread runs on, and the global nanosecond timer (clock=1 diagnostics).
__device__ __forceinline__ unsigned smId() {
  unsigned id;
  asm volatile("mov.u32 %0, %%smid;" : "=r"(id));
  return id;
}
__device__ __forceinline__ unsigned long long globalNs() {
  unsigned long long t;
  asm volatile("mov.u64 %0, %%globaltimer;" : "=l"(t));
  return t;
}

/// Launch shapes of the cast kernel. Registers bound occupancy (the unbounded refined kernel takes
/// ~160 registers: 3 blocks of 128 per SM); the masks (kern::MarchMasks, device copies) replace the
/// march's reads of leaf/lower node headers and leaf values by bit tests; persistent threads
/// (persist=1) take rays from a global counter until none is left, so a lane whose ray is done
/// does not idle until the slowest ray of its warp is (per-ray cost is skewed: on hdl_map the
/// refined cast of the slowest rays is ~100x the median). That won until session 8; since the
/// flat march and the single-sample exit search one ray per thread is faster (Tuning::persist). Which ray a thread
/// casts changes nothing in the result (each ray writes its own slot). Chosen at construction from
/// VDBLOC_CUDA_RAYCAST ("threads=T,minblocks=B,masks=0|1,persist=0|1"; docs/raycast.md) for
/// experiments; the default is the fastest measured shape.
struct LaunchShape {
  int threads = 128, min_blocks = 0;
};
constexpr LaunchShape kShapes[] = {{128, 0}, {128, 4}, {128, 6}, {256, 2}, {256, 3}, {64, 8}};

/// Writes the outputs of ray i (a miss writes the zeros of a default RayOut).
__device__ __forceinline__ void storeRay(const KernelOut& o, std::uint64_t i, const kern::RayOut& r) {
  if (o.hit) o.hit[i] = std::uint8_t(r.hit);
  if (o.range) o.range[i] = r.range;
  const float w = r.hit ? 1.f : 0.f;
  if (o.p_sensor) o.p_sensor[i] = make_float4(r.p_sensor[0], r.p_sensor[1], r.p_sensor[2], w);
  if (o.p_map) o.p_map[i] = make_float4(r.p_map[0], r.p_map[1], r.p_map[2], w);
  if (o.normal) o.normal[i] = make_float4(r.n_map[0], r.n_map[1], r.n_map[2], 0.f);
  if (o.map_point) o.map_point[i] = r.map_point;
  if (o.flags && r.hit && r.map_point >= 0) o.flags[r.map_point] = 1;  // benign race: all write 1
}

/// Adds the hits of the warp's lanes to the submap hit counter (when counting): one atomic per warp.
__device__ __forceinline__ void countHits(const KernelOut& o, bool hit) {
  if (!o.hits) return;
  const unsigned m = __ballot_sync(0xffffffffu, hit);
  if ((threadIdx.x & 31) == 0 && m) atomicAdd(o.hits, (unsigned long long)__popc(m));
}

/// Persistent threads: the lanes that are free together take consecutive rays from the counter
/// *next with one atomic. Returns this lane's ray (past the end when none is left); *lanes: the
/// lanes that took part.
__device__ __forceinline__ std::uint64_t nextRay(unsigned long long* next, unsigned* lanes = nullptr) {
  const unsigned lane = threadIdx.x & 31u;
  const unsigned m = __activemask();
  const int leader = __ffs(m) - 1;
  unsigned long long base = 0;
  if (int(lane) == leader) base = atomicAdd(next, (unsigned long long)__popc(m));
  base = __shfl_sync(m, base, leader);
  if (lanes) *lanes = m;
  return base + __popc(m & ((1u << lane) - 1u));
}

/// The ray thread (or counter slot) j casts when the rays are interleaved in `groups` groups
/// (Tuning::order): the n rays are cut into groups of m = ceil(n / groups) consecutive rays and
/// slot j takes ray j / groups of group j % groups, so the 32 lanes of a warp cast rays m apart
/// (OS0-128, 32 groups: the same azimuth, every 4th beam) instead of 32 neighbours of one beam.
/// The costliest rays (grazing the ground along one beam) then no longer fill whole warps. Slots
/// run to groups * m; the last few map past n and cast nothing. groups <= 1: j itself.
__host__ __device__ __forceinline__ std::uint64_t orderedRay(std::uint64_t j, std::uint64_t n, std::uint32_t groups) {
  if (groups <= 1) return j;
  const std::uint64_t m = (n + groups - 1) / groups;
  const std::uint64_t g = j % groups, r = g * m + j / groups;
  return r < n ? r : ~std::uint64_t(0);
}
__host__ __device__ __forceinline__ std::uint64_t orderedSlots(std::uint64_t n, std::uint32_t groups) {
  return groups <= 1 ? n : std::uint64_t(groups) * ((n + groups - 1) / groups);
}

/// One ray (flat index i over poses x rays); returns 1 on a hit. ExitBatch: as kern::resolveCandidate.
template <int Mode, int ExitBatch = 1>
__device__ __forceinline__ int castOne(const nanovdb::FloatGrid* grid, const nanovdb::Int32Grid* igrid,
                                       const kern::CastParams& P, const kern::Rigid3f* poses, const float4* dirs,
                                       std::uint64_t n_rays, std::uint64_t i, float min_r, float max_r,
                                       const kern::MarchMasks& mm, const KernelOut& o) {
  const std::uint64_t p = i / n_rays, k = i - p * n_rays;
  auto acc = grid->getAccessor();
  auto iacc = igrid->getAccessor();
  const float4 d = dirs[k];
  const float ds[3] = {d.x, d.y, d.z};
  kern::RayOut r;
  const bool want_mp = o.map_point != nullptr || o.flags != nullptr;
  kern::castSensorRay<ExitBatch>(*grid, acc, want_mp ? &iacc : nullptr, P, Mode, poses[p], ds, min_r, max_r, r,
                                 mm.leaf_neg ? &mm : nullptr);
  storeRay(o, i, r);
  return r.hit != 0 ? 1 : 0;
}

// One kernel per method (Mode: kern::kCastShell or kCastNaive), so that each gets its own registers.
// Timed (clock=1 without persist=1; one instance, the default shape): one ray per thread that also
// records its ray's SM cycles and the thread's start, end and SM, so that the one-pose cast's
// timeline shows what bounds it (the persistent kernel's clock changes how rays share warps).
// ExitBatch (exit_batch=B; the default shape only): the exit search's samples B at a time.
template <int Threads, int MinBlocks, int Mode, bool Persistent, bool Timed = false, int ExitBatch = 1>
__global__ void __launch_bounds__(Threads, MinBlocks > 0 ? MinBlocks : 1)
    castKernel(const nanovdb::FloatGrid* grid, const nanovdb::Int32Grid* igrid, kern::CastParams P,
               const kern::Rigid3f* poses, const float4* dirs, std::uint64_t n_rays, std::uint64_t n_total,
               float min_r, float max_r, kern::MarchMasks mm, KernelOut o, unsigned long long* next,
               std::uint32_t groups) {
  unsigned long long hits = 0;
  const std::uint64_t n_slots = orderedSlots(n_total, groups);
  if (!Persistent) {
    const std::uint64_t j = std::uint64_t(blockIdx.x) * blockDim.x + threadIdx.x;
    const std::uint64_t i = j < n_slots ? orderedRay(j, n_total, groups) : ~std::uint64_t(0);
    unsigned long long t_start = 0;
    long long c0 = 0;
    if constexpr (Timed) {
      t_start = globalNs();
      c0 = clock64();
    }
    if (i < n_total) hits = castOne<Mode, ExitBatch>(grid, igrid, P, poses, dirs, n_rays, i, min_r, max_r, mm, o);
    if constexpr (Timed) {
      const long long c1 = clock64();
      if (i < n_total) o.ray_clk[i] = unsigned(c1 - c0);
      o.lane_ns[2 * j] = t_start;
      o.lane_ns[2 * j + 1] = globalNs();
      o.lane_sm[j] = smId();
    }
    countHits(o, hits != 0);
    return;
  }
  unsigned long long t_start = 0;
  if (o.lane_ns) t_start = globalNs();
  while (true) {
    const std::uint64_t j = nextRay(next);
    if (j >= n_slots) break;
    const std::uint64_t i = orderedRay(j, n_total, groups);
    if (i >= n_total) continue;
    const long long c0 = o.ray_clk ? clock64() : 0;
    hits += castOne<Mode>(grid, igrid, P, poses, dirs, n_rays, i, min_r, max_r, mm, o);
    if (o.ray_clk) o.ray_clk[i] = unsigned(clock64() - c0);
  }
  if (o.hits && hits) atomicAdd(o.hits, hits);
  if (o.lane_ns) {
    const std::uint64_t tid = std::uint64_t(blockIdx.x) * blockDim.x + threadIdx.x;
    o.lane_ns[2 * tid] = t_start;
    o.lane_ns[2 * tid + 1] = globalNs();
    o.lane_sm[tid] = smId();
  }
}

// ---- wavefront cast: the march and the refinement as separate passes over queues of rays ----
// In the fused kernel the lanes of a warp that refine (~3 cell loads, regula falsi, the exit
// search of grazing rays) hold up the lanes that march, and the kernel carries the registers of
// both. Here a march pass takes every ray to its next candidate voxel and parks it
// (kern::ParkedRay); a refinement pass resolves the parked candidates: a surface ends the ray, a
// brush of the shell parks it for the next march pass. The rounds alternate until no ray is left;
// when few rays remain (the long tail of grazing rays) one fused pass finishes them. Results are
// those of the fused cast (the same per-ray functions in the same order: tests/test_raycast_cpu.cpp
// runs these passes on the CPU and holds them to the fused cast bit for bit).
constexpr int kWaveThreads = 128;
/// Batches from this many rays up are cast as wavefront rounds by default (Tuning::wave): 4
/// OS0-128 scans (2^22, 32 scans, until session 16). H100, session 16, OS0-128, kernel M rays/s,
/// wave=1 against wave=0 (the fused kernel), two repetitions: hdl_map 1 / 2 / 4 / 8 poses 68 / 121
/// / 205 / 364 against 196 / 202 / 200 / 214; the sphere 1,040-1,060 / 1,445-1,460 / 1,719-1,767 /
/// 1,947-1,951 against 1,297-1,312 / 1,267-1,274 / 1,277-1,282 / 1,290-1,292; balm 59 / 110 / 195
/// / 313 against 123 / 151 / 175 / 221 (one repetition: 16 / 32 poses, hdl_map 568 / 709 against
/// 232 / 230). Two poses stay on the fused kernel (hdl_map and balm lose there, the sphere gains).
constexpr std::uint64_t kWaveMinRays = std::uint64_t(1) << 19;

struct WaveArgs {
  const nanovdb::FloatGrid* grid;
  const nanovdb::Int32Grid* igrid;
  kern::CastParams P;
  const kern::Rigid3f* poses;
  const float4* dirs;
  std::uint64_t n_rays;
  float min_r, max_r;
  kern::MarchMasks mm;
  KernelOut o;
  /// The fresh march pass's ray order: each pose's rays interleaved in this many groups
  /// (orderedRay within the pose; Tuning::wave_order); 1: in order.
  std::uint32_t groups = 1;
};

/// The ray of flat index i, set up for the march (false: it cannot hit).
__device__ __forceinline__ bool setupWaveRay(const WaveArgs& A, std::uint64_t i, float* ds, nanovdb::Vec3f& o,
                                             nanovdb::Vec3f& d, kern::RaySetup& S, kern::MarchState& st) {
  const std::uint64_t p = i / A.n_rays, k = i - p * A.n_rays;
  const float4 dk = A.dirs[k];
  ds[0] = dk.x;
  ds[1] = dk.y;
  ds[2] = dk.z;
  kern::sensorRay(A.poses[p], ds, o, d);
  return kern::setupRay(A.P, o, d, A.max_r, S, st);
}

/// Appends e to queue q (counter *n) for the lanes with push set: one atomic per warp (lanes: the
/// lanes that call it together, the whole warp unless the kernel is persistent).
template <typename T>
__device__ __forceinline__ void pushWave(bool push, const T& e, T* q, unsigned* n, unsigned lanes = 0xffffffffu) {
  const unsigned m = __ballot_sync(lanes, push);
  if (!m) return;
  const unsigned lane = threadIdx.x & 31u;
  const int leader = __ffs(m) - 1;
  unsigned base = 0;
  if (int(lane) == leader) base = atomicAdd(n, unsigned(__popc(m)));
  base = __shfl_sync(lanes, base, leader);
  if (push) q[base + __popc(m & ((1u << lane) - 1u))] = e;
}

/// Stores ray i's end: a surface at t with normal n (hit: inside the range window), else a miss.
template <typename AccT>
__device__ __forceinline__ void storeEnd(const WaveArgs& A, const AccT& acc, std::uint64_t i, const float* ds,
                                         const nanovdb::Vec3f& o, const nanovdb::Vec3f& d, bool hit, float t,
                                         const nanovdb::Vec3f& n) {
  kern::RayOut r;
  if (hit) {
    auto iacc = A.igrid->getAccessor();
    const bool want_mp = A.o.map_point != nullptr || A.o.flags != nullptr;
    kern::sensorHit(acc, want_mp ? &iacc : nullptr, A.mm.leaf_neg ? &A.mm : nullptr, A.P, ds, o, d, t, n, r);
  }
  storeRay(A.o, i, r);
}

/// March pass: Fresh = every ray from its origin (count of them), else the parked rays of in
/// (they step past their resolved candidate). A candidate parks the ray in out; a miss is stored.
/// One ray per thread, or (Persistent: VDBLOC_CUDA_RAYCAST wfetch=1) persistent threads whose
/// lanes take the next rays from the counter *next as they finish theirs, as the fused kernel's do
/// (a lane whose ray ends early does not idle until the longest march of its warp is done).
template <bool Fresh>
__device__ __forceinline__ void marchWaveRay(const WaveArgs& A, bool valid, std::uint64_t j, const kern::ParkedRay* in,
                                             kern::ParkedRay* out, unsigned* n_out, unsigned lanes) {
  bool park = false;
  kern::ParkedRay e;
  std::uint64_t i = 0;
  if (valid && Fresh && A.groups > 1) {  // slot j: pose j / sp, ray orderedRay(j % sp) of that pose
    const std::uint64_t sp = orderedSlots(A.n_rays, A.groups), r = orderedRay(j % sp, A.n_rays, A.groups);
    valid = r < A.n_rays;
    i = (j / sp) * A.n_rays + r;
  } else if (valid) {
    i = Fresh ? j : std::uint64_t(in[j].ray);
  }
  if (valid) {
    float ds[3];
    nanovdb::Vec3f o, d;
    kern::RaySetup S;
    kern::MarchState st;
    if (setupWaveRay(A, i, ds, o, d, S, st)) {
      if (!Fresh) kern::unparkRay(in[j], true, st);
      auto acc = A.grid->getAccessor();
      park = kern::marchRay(acc, S, st, A.mm.leaf_neg ? &A.mm : nullptr);
      if (park) e = kern::parkRay(std::uint32_t(i), st);
    }
    if (!park) storeRay(A.o, i, kern::RayOut());
  }
  pushWave(park, e, out, n_out, lanes);
}

template <bool Fresh, int MinBlocks, bool Persistent>
__global__ void __launch_bounds__(kWaveThreads, MinBlocks) waveMarchKernel(WaveArgs A, std::uint64_t count,
                                                                const kern::ParkedRay* in, kern::ParkedRay* out,
                                                                unsigned* n_out, unsigned long long* next) {
  if constexpr (!Persistent) {  // an instance of its own: the persistent loop would cost it registers
    const std::uint64_t j = std::uint64_t(blockIdx.x) * kWaveThreads + threadIdx.x;
    marchWaveRay<Fresh>(A, j < count, j, in, out, n_out, 0xffffffffu);
  } else {
    while (true) {
      unsigned lanes;
      const std::uint64_t j = nextRay(next, &lanes);
      const unsigned busy = __ballot_sync(lanes, j < count);  // the lanes that go on (they push together)
      if (j >= count) break;
      marchWaveRay<Fresh>(A, true, j, in, out, n_out, busy);
    }
  }
}

/// A grazing crossing that the refinement pass leaves to the exit pass (Tuning::exitq).
using kern::ExitRay;

/// Refinement pass over the parked candidates of in: a surface is stored (a hit inside the range
/// window, else a miss), a brush goes back to the march queue out. ExitQ (exitq=1): the grazing
/// crossings go to the exit queue (exits, counter *n_exit) instead of searching for the shell's
/// exit here, so that the lanes of a warp do the same short work (on hdl_map a steep hit takes
/// 2.8 grid reads, a grazing one 21-26, and one candidate in 12 is grazing: almost every warp holds
/// one). The same functions in the same order: the results do not change.
template <bool ExitQ>
__global__ void __launch_bounds__(kWaveThreads) waveRefineKernel(WaveArgs A, const kern::ParkedRay* in,
                                                                 std::uint64_t count, kern::ParkedRay* out,
                                                                 unsigned* n_out, ExitRay* exits, unsigned* n_exit) {
  const std::uint64_t j = std::uint64_t(blockIdx.x) * kWaveThreads + threadIdx.x;
  bool again = false, hit = false, graze = false;
  kern::ParkedRay e;
  ExitRay x;
  if (j < count) {
    e = in[j];
    float ds[3];
    nanovdb::Vec3f o, d;
    kern::RaySetup S;
    kern::MarchState st;
    setupWaveRay(A, e.ray, ds, o, d, S, st);  // true: the ray was parked
    kern::unparkRay(e, false, st);
    auto acc = A.grid->getAccessor();
    float t = 0.f;
    nanovdb::Vec3f n(0.f);
    float tw = 0.f, c = 0.f;
    int r;
    if constexpr (ExitQ) r = kern::resolveStart(acc, A.P, S, st, t, n, tw, c);
    else r = kern::resolveCandidate(acc, A.P, S, st, t, n) ? kern::kResolvedHit : kern::kResolvedOn;
    if (r == kern::kResolvedHit) {
      hit = t >= A.min_r && t <= A.max_r;
      storeEnd(A, acc, e.ray, ds, o, d, hit, t, n);
    } else if (ExitQ && r == kern::kResolvedGrazing) {
      graze = true;
      x = ExitRay{e, tw, c, n};  // resolveStart leaves the march state of a grazing crossing as it was
    } else {
      again = true;
      e = kern::parkRay(e.ray, st);
    }
  }
  pushWave(again, e, out, n_out);
  if constexpr (ExitQ) pushWave(graze, x, exits, n_exit);
  countHits(A.o, hit);
}

/// Exit pass (exitq=1) over the grazing crossings of in: the shell's exit, the midpoint and its
/// check (kern::resolveGrazing). A surface is stored; a brush goes back to the march queue out.
/// ExitBatch (exit_batch=B): the exit search reads B samples per memory round trip
/// (kern::findExitBatched; the same results). One crossing j of count (all of a warp's lanes call
/// it together).
template <int ExitBatch>
__device__ __forceinline__ void exitWaveRay(const WaveArgs& A, const ExitRay* in, std::uint64_t j, std::uint64_t count,
                                            kern::ParkedRay* out, unsigned* n_out) {
  bool again = false, hit = false;
  kern::ParkedRay e;
  if (j < count) {
    const ExitRay x = in[j];
    e = x.e;
    float ds[3];
    nanovdb::Vec3f o, d;
    kern::RaySetup S;
    kern::MarchState st;
    setupWaveRay(A, e.ray, ds, o, d, S, st);
    kern::unparkRay(e, false, st);
    auto acc = A.grid->getAccessor();
    float t = 0.f;
    if (kern::resolveGrazing<ExitBatch>(acc, A.P, S, st, x.tw, x.c, t)) {
      hit = t >= A.min_r && t <= A.max_r;
      storeEnd(A, acc, e.ray, ds, o, d, hit, t, x.n);
    } else {
      again = true;
      e = kern::parkRay(e.ray, st);
    }
  }
  pushWave(again, e, out, n_out);
  countHits(A.o, hit);
}
/// One thread per crossing (count read by the host), or (DeviceCount: exit_sync=0) the count
/// *dcount that the refinement pass left on the device, walked by a grid of resident blocks, so
/// that the host need not read it before the launch.
template <int ExitBatch, bool DeviceCount>
__global__ void __launch_bounds__(kWaveThreads) waveExitKernel(WaveArgs A, const ExitRay* in, std::uint64_t count,
                                                               const unsigned* dcount, kern::ParkedRay* out,
                                                               unsigned* n_out) {
  const std::uint64_t j = std::uint64_t(blockIdx.x) * kWaveThreads + threadIdx.x;
  if constexpr (!DeviceCount) {
    exitWaveRay<ExitBatch>(A, in, j, count, out, n_out);
  } else {
    count = *dcount;
    const std::uint64_t lane = threadIdx.x & 31u, stride = std::uint64_t(gridDim.x) * kWaveThreads;
    for (std::uint64_t k = j; k - lane < count; k += stride)  // the same trip count for a warp's lanes
      exitWaveRay<ExitBatch>(A, in, k, count, out, n_out);
  }
}

/// waveMarchKernel for the pass (fresh: every ray from its origin), Tuning::march_blocks (8: capped
/// for 8 blocks per SM, else unbounded) and Tuning::wfetch (persistent lanes).
using MarchKernelFn = decltype(&waveMarchKernel<true, 8, false>);
MarchKernelFn marchKernelFor(bool fresh, bool capped, bool persistent) {
  if (fresh)
    return capped ? (persistent ? waveMarchKernel<true, 8, true> : waveMarchKernel<true, 8, false>)
                  : (persistent ? waveMarchKernel<true, 1, true> : waveMarchKernel<true, 1, false>);
  return capped ? (persistent ? waveMarchKernel<false, 8, true> : waveMarchKernel<false, 8, false>)
                : (persistent ? waveMarchKernel<false, 1, true> : waveMarchKernel<false, 1, false>);
}

/// waveExitKernel for Tuning::exit_batch (1, 2 or 4) and the count's place (DeviceCount).
using ExitKernelFn = decltype(&waveExitKernel<1, false>);
ExitKernelFn exitKernelFor(int exit_batch, bool device_count) {
  return exit_batch == 4   ? (device_count ? waveExitKernel<4, true> : waveExitKernel<4, false>)
         : exit_batch == 2 ? (device_count ? waveExitKernel<2, true> : waveExitKernel<2, false>)
                           : (device_count ? waveExitKernel<1, true> : waveExitKernel<1, false>);
}

/// The tail: the parked rays of in (back from a brush) cast to the end in one pass (in queue order:
/// interleaving the queue, as the fused kernel interleaves its rays, was slower on 64 hdl_map scans,
/// session 16: H200, G = 8 / 32 / 128 780-797 / 794-797 / 777-805 against 832-834 M rays/s).
__global__ void __launch_bounds__(kWaveThreads) waveFinishKernel(WaveArgs A, const kern::ParkedRay* in,
                                                                 std::uint64_t count) {
  const std::uint64_t j = std::uint64_t(blockIdx.x) * kWaveThreads + threadIdx.x;
  bool hit = false;
  if (j < count) {
    const kern::ParkedRay e = in[j];
    float ds[3];
    nanovdb::Vec3f o, d;
    kern::RaySetup S;
    kern::MarchState st;
    setupWaveRay(A, e.ray, ds, o, d, S, st);
    kern::unparkRay(e, true, st);
    auto acc = A.grid->getAccessor();
    kern::MarchCursor<decltype(acc)> cur(&acc.root(), A.mm.leaf_neg ? &A.mm : nullptr);
    float t = 0.f;
    nanovdb::Vec3f n(0.f);
    while (kern::marchRay(acc, S, st, cur)) {
      if (kern::resolveCandidate(acc, A.P, S, st, t, n)) {
        hit = t >= A.min_r && t <= A.max_r;
        break;
      }
    }
    storeEnd(A, acc, e.ray, ds, o, d, hit, t, n);
  }
  countHits(A.o, hit);
}

// ---- two-pass cast (Tuning::passes = 2): the march to each ray's first candidate in a kernel with
// the march's registers only (kWaveThreads, capped for 8 blocks per SM), parked in the ray's own
// slot, then the fused cast from there for every ray in the same slot order (no queue: the rays keep
// the interleaved order, so the grazing ones stay one or two per warp). The same results as the
// fused kernel (the per-ray functions of the wavefront passes, in the same order).
/// Marks a slot that holds no parked ray (the ray ended in the first pass).
constexpr std::uint32_t kNotParked = 0xffffffffu;

__global__ void __launch_bounds__(kWaveThreads, 8) slotMarchKernel(WaveArgs A, std::uint64_t n_total, kern::ParkedRay* park) {
  const std::uint64_t j = std::uint64_t(blockIdx.x) * kWaveThreads + threadIdx.x;
  const std::uint64_t i = j < orderedSlots(n_total, A.groups) ? orderedRay(j, n_total, A.groups) : ~std::uint64_t(0);
  if (i >= n_total) return;
  float ds[3];
  nanovdb::Vec3f o, d;
  kern::RaySetup S;
  kern::MarchState st;
  bool parked = false;
  if (setupWaveRay(A, i, ds, o, d, S, st)) {
    auto acc = A.grid->getAccessor();
    parked = kern::marchRay(acc, S, st, A.mm.leaf_neg ? &A.mm : nullptr);
  }
  kern::ParkedRay e;
  if (parked) {
    e = kern::parkRay(std::uint32_t(i), st);
  } else {
    e.ray = kNotParked;
    storeRay(A.o, i, kern::RayOut());
  }
  park[i] = e;
}

template <int Threads, int MinBlocks>
__global__ void __launch_bounds__(Threads, MinBlocks) slotFinishKernel(WaveArgs A, std::uint64_t n_total,
                                                                        const kern::ParkedRay* park) {
  const std::uint64_t j = std::uint64_t(blockIdx.x) * Threads + threadIdx.x;
  const std::uint64_t i = j < orderedSlots(n_total, A.groups) ? orderedRay(j, n_total, A.groups) : ~std::uint64_t(0);
  bool hit = false;
  if (i < n_total) {
    const kern::ParkedRay e = park[i];
    if (e.ray != kNotParked) {
      float ds[3];
      nanovdb::Vec3f o, d;
      kern::RaySetup S;
      kern::MarchState st;
      setupWaveRay(A, i, ds, o, d, S, st);  // true: the ray was parked
      kern::unparkRay(e, false, st);        // its first candidate, not yet resolved
      auto acc = A.grid->getAccessor();
      kern::MarchCursor<decltype(acc)> cur(&acc.root(), A.mm.leaf_neg ? &A.mm : nullptr);
      float t = 0.f;
      nanovdb::Vec3f n(0.f);
      bool end = kern::resolveCandidate(acc, A.P, S, st, t, n);
      while (!end && kern::marchRay(acc, S, st, cur)) end = kern::resolveCandidate(acc, A.P, S, st, t, n);
      hit = end && t >= A.min_r && t <= A.max_r;
      storeEnd(A, acc, i, ds, o, d, hit, t, n);
    }
  }
  countHits(A.o, hit);
}

using CastKernelFn = void (*)(const nanovdb::FloatGrid*, const nanovdb::Int32Grid*, kern::CastParams,
                              const kern::Rigid3f*, const float4*, std::uint64_t, std::uint64_t, float, float,
                              kern::MarchMasks, KernelOut, unsigned long long*, std::uint32_t);
template <int Mode, bool Persistent, std::size_t... I>
constexpr std::array<CastKernelFn, sizeof...(I)> castKernels(std::index_sequence<I...>) {
  return {&castKernel<kShapes[I].threads, kShapes[I].min_blocks, Mode, Persistent>...};
}
constexpr std::size_t kNumShapes = sizeof(kShapes) / sizeof(kShapes[0]);
/// The index of the shape {threads, min_blocks} in kShapes (kNumShapes if absent).
constexpr std::size_t shapeIndex(int threads, int min_blocks) {
  for (std::size_t k = 0; k < kNumShapes; ++k)
    if (kShapes[k].threads == threads && kShapes[k].min_blocks == min_blocks) return k;
  return kNumShapes;
}
static_assert(shapeIndex(256, 2) < kNumShapes && shapeIndex(128, 0) < kNumShapes, "the default launch shapes are in kShapes");
/// The shape of the timed fused kernel (clock=1 without persist=1): the default one.
constexpr std::size_t kTimedShape = shapeIndex(256, 2);

/// Parses VDBLOC_CUDA_RAYCAST; unknown shapes fall back to the default with a warning.
struct Tuning {
  /// The refined fused kernel's launch shape (index into kShapes): 256 threads, at least 2 blocks
  /// per SM since session 12. H100, one OS0-128 pose with 32 ray groups, two repetitions, kernel
  /// M rays/s against {128, 0}: hdl_map 197.3-197.8 against 182.4, the sphere 1,154-1,155 against
  /// 948-951, hdl_map submap 0.874-0.878 against 0.927-0.929 ms wall (128/4: 186.6-187.0, 1,083;
  /// 64/8: 177.4-177.5, 1,024-1,029; 128/6: 150.4-150.8; persist=1: 156.4-156.6).
  std::size_t shape = shapeIndex(256, 2);
  /// The naive baseline's shape: {128, 0}, a plain launch, as in every earlier measurement.
  /// threads=T,minblocks=B set both.
  std::size_t naive_shape = shapeIndex(128, 0);
  bool masks = true;
  /// Persistent threads in the fused kernel (persist=1) or one ray per thread
  /// (the default since session 9). H100, one OS0-128 pose, two repetitions: hdl_map 125.7-126.4
  /// against 122.8-123.2 M rays/s, the sphere 1,031 against 952-953, submap kernel 0.908 against
  /// 0.925 ms (the fused kernel casts batches below kWaveMinRays; the wavefront takes the rest).
  bool persist = false;
  /// Refined casts as wavefront passes (1), as the fused kernel (0), or by batch size (-1, the
  /// default): the wavefront from kWaveMinRays rays up. Measured on the H200 (docs/benchmarks.md):
  /// hdl_map OS0-128 x 64 poses (8.4 M rays) 417 against 300 M rays/s kernel, the sphere 1,430
  /// against 1,160; one pose (131k rays) 40 against 83 (the rounds' launches and queue reads, and
  /// the finish pass waits for the slowest ray as the fused kernel does).
  int wave = -1;
  long long tail = -1;     ///< wavefront: finish in one fused pass at most this many rays (-1: n / 64, >= 2048)
  bool stats = false;      ///< print the rays of each wavefront round to stderr
  /// Wavefront march passes with registers capped for 8 blocks of 128 per SM (8, the default), or
  /// unbounded (0: 90-92 registers, 5 blocks). H100, hdl_map / sphere OS0-128 x 64: 553-557 / 2,121-2,125
  /// against 533-537 / 1,999-2,005 M rays/s (and on the H200 in run 4, 447 against 417 on hdl_map).
  int march_blocks = 8;
  int brushes = -1;        ///< brushes=N: CastParams::max_brushes for experiments (-1: kMaxBrushes)
  /// clock=1: the fused kernel times every ray and thread (stderr summary, printClock): one ray per
  /// thread in the default shape (the timed instance), or the persistent kernel with persist=1.
  bool clock = false;
  bool dist = true;        ///< dist=0: the march without the cell distances (kern::MarchMasks::lower_dist)
  /// The march with the voxel distances in leaves (kern::MarchMasks::leaf_dist; vdist=0: without,
  /// as before session 13). On since session 13: H200, OS0-128, two repetitions each, kernel M rays/s
  /// with against without: hdl_map one pose 195.8 against 185.7-186.1, 64 poses 593.7-594.4 against
  /// 529.6-533.9; the sphere 1,323-1,324 against 1,137-1,141, 64 poses 2,473-2,474 against 2,030;
  /// the hdl_map submap 0.820 against 0.856-0.858 ms kernel. Same results (RayOrderChangesNothing).
  bool vdist = true;
  bool ileaf = true;       ///< ileaf=0: map points by the index grid's accessor (not MarchMasks::index_first_leaf)
  bool wfetch = false;     ///< wfetch=1: wavefront march passes with persistent threads (lanes fetch rays)
  /// order=G: the fused refined kernel casts the rays interleaved in G groups (orderedRay; 0 or 1:
  /// in their order). naive_order=1 interleaves the naive baseline's rays the same way (by default
  /// it casts them in order, as plain NanoVDB code would). 32 by default since session 12 (H100,
  /// OS0-128, one pose, kernel M rays/s, in order against 32 groups: hdl_map 125.8 against 182.4,
  /// the sphere 1,040 against 954; the hdl_map submap 0.979 against 0.925 ms wall, 0.817 against
  /// 0.676 at max_brushes 2; G = 16 and 64 within 3 % of 32). The wavefront (from kWaveMinRays rays)
  /// keeps the rays in order.
  int order = 32;
  bool naive_order = false;
  /// wave_order=G: the wavefront's first march pass takes each pose's rays interleaved in G groups
  /// (1: in order, the default). Slower on the H100 (session 12, OS0-128 x 64, two repetitions):
  /// hdl_map 542-547 M rays/s in order against 450-452 (G = 8), 399 (32) and 469-471 (128); the
  /// sphere 2,105-2,106 against 1,577-1,831. Neighbouring rays march through the same nodes, and
  /// a march-only pass has no refinement to diverge on.
  int wave_order = 1;
  /// passes=2: the fused cast as two kernels, the march to each ray's first candidate (march
  /// registers) and then the rest (slotMarchKernel, slotFinishKernel; the fused kernel's ray order).
  int passes = 1;
  /// exitq=1: the wavefront's refinement passes leave grazing crossings to an exit pass of their own
  /// (waveRefineKernel<true>, waveExitKernel), so that a refinement pass's lanes do the same short
  /// work. H100, OS0-128 x 64 poses, kernel M rays/s, exitq=1 against exitq=0 in one call
  /// (docs/benchmarks.md, session 16): hdl_map 834.8 against 590.6, balm 583.5 against 406.4, the
  /// sphere 2,244 against 2,341: it has no grazing crossings, and waveRefineKernel<true> takes 1.94
  /// against 1.78 ms for its 8.4 M candidates. So by default (exitq=-1, auto) a cast uses the exit
  /// pass unless the last cast that used it had fewer than kExitRare of its first pass's candidates
  /// grazing; every kExitProbe-th cast then uses it again to look. Same results either way
  /// (RayOrderChangesNothing); exitq=0 / 1 force it. H100, two repetitions, auto / 1 / 0: hdl_map
  /// 829-851 / 825-834 / 579-580, balm 587-589 / 586 / 405-407, the sphere 2,331-2,340 / 2,240-2,242
  /// / 2,337-2,341.
  int exitq = -1;
  /// exit_batch=B (1, 2 or 4): the exit search reads its samples B at a time in the wavefront's
  /// exit pass (with exitq=1) and in the fused kernel of the default shape (one-scan casts and
  /// submaps; not persist=1 or clock=1); elsewhere one at a time. On the CPU a search takes 8.6
  /// samples on hdl_map (29 % run all 16), so B = 4 cuts its memory round trips to 2.4; session 9's
  /// batches of 4 in the wavefront's refinement pass (which also holds the cell walk's registers)
  /// were 1.5x slower. Slower on the H100 too (session 16, one call): the exit pass B = 2 / 4 791.9 /
  /// 784.7 against 834.8 M rays/s (hdl_map x 64); the fused kernel one hdl_map pose 172.9 / 161.6
  /// against 194.9, the submap kernel 0.889 / 0.944 against 0.824 ms (the spills grow).
  int exit_batch = 1;
  /// exit_sync=0 (the default since session 16): the exit pass takes the count of grazing
  /// crossings from the device (resident blocks walk it) instead of the host reading it first
  /// (exit_sync=1): one host round trip less per round, one exit launch per round even when it has
  /// nothing to do, and no spills (ptxas: 94 registers, 0 B, against 96 and 12 B). H100, OS0-128,
  /// two repetitions, kernel M rays/s, exit_sync=0 against 1: hdl_map 64 poses 837.0-843.6 against
  /// 822.6-834.6, 4 poses 206.2-208.1 against 200.9-201.3; balm 585-587 against 585-586 and 197-198
  /// against 191-193; the sphere 2,229-2,237 against 2,233-2,243.
  bool exit_sync = false;
  /// overlap=1 (with the exit pass): round r's exit pass runs on a second stream while round
  /// r + 1 marches the rays its refinement pass parked; the exit pass's brushes go to a queue of
  /// their own (two, in turn) that the march after that takes. Mixed on the H100 (session 16,
  /// two repetitions, against overlap=0): 8 poses hdl_map 377-379 against 367-368 M rays/s, balm
  /// 339-341 against 317; 64 poses hdl_map 790-797 against 832-843, balm 546 against 579-589; the
  /// sphere level (no exit pass). The same with one exit thread per crossing (call 13): 8 poses
  /// hdl_map 382-384 against 373-376, 64 poses 796-800 against 834-839. Likely why 64 poses lose:
  /// a brush now waits a round before it marches on, and chains of brushes are the slowest rays.
  /// -1 (the default since session 17): on for batches up to kOverlapMaxRays (8 OS0-128 scans),
  /// off above. Session 17 (H100, call 1, two repetitions, overlap=1 against the default then):
  /// hdl_map 4 / 8 / 16 / 32 / 64 poses 219.6-220.0 / 377.8-382.9 / 587.5-591.7 / 714.5-717.6 /
  /// 793.9-795.7 against 211.4-212.0 / 373.9-374.7 / 587.7-588.1 / 725.9-729.0 / 829.0-835.1; balm
  /// 228.9-231.0 / 341.6-343.3 / 429.8-433.4 / 481.5-485.2 / 541.3-543.2 against 200.9-201.5 /
  /// 319.9-320.8 / 442.1-447.0 / 520.4-529.6 / 586.5-588.2; the sphere level (no exit pass). Call 3,
  /// the auto default against overlap=0: hdl_map 4 / 8 poses 221.4-221.6 / 381.0-384.3 against
  /// 211.4-212.1 / 374.4-375.7, balm 230.3-232.1 / 341.9-343.0 against 200.8-202.8 / 322.0-322.6.
  int overlap = -1;
  /// carve=P: cudaFuncAttributePreferredSharedMemoryCarveout P (percent of the unified L1 / shared
  /// memory given to shared memory; 0 = the most L1) for all of the refined cast's kernels, none of
  /// which uses shared memory. -1 (the default since session 18): 0 for the wavefront's kernels,
  /// the driver's choice for the fused kernel; -2: the driver's choice everywhere (the default
  /// before). H100, session 18, OS0-128, kernel M rays/s, three repetitions in one call (call 3):
  /// carve=0 / the driver's choice / carve=100: the sphere 64 poses 2,339-2,355 / 2,213-2,217 /
  /// 1,726-1,734 (call 1: 2,340-2,342 against 2,205-2,226); balm 64 poses 588.6-589.5 / 577.3-582.6
  /// / 423.7-424.4; hdl_map 64 poses 832.0-837.9 / 826.2-842.5 / 605-617; one sphere pose
  /// 1,261.6-1,264.6 / 1,269.7-1,273.1 (so the fused kernel keeps the driver's choice); one hdl_map
  /// pose and the submap level. naive_carve=P: the same for the naive baseline's kernel (level:
  /// the sphere 64 poses 1,157-1,158 either way).
  int carve = -1;
  int naive_carve = -1;
};
/// Tuning::overlap=-1: the exit passes overlap the next march for batches up to this many rays.
constexpr std::uint64_t kOverlapMaxRays = std::uint64_t(1) << 20;
Tuning readTuning() {
  Tuning t;
  const char* e = std::getenv("VDBLOC_CUDA_RAYCAST");
  if (!e) return t;
  int threads = kShapes[t.shape].threads, minb = kShapes[t.shape].min_blocks, tail = -1;
  const std::string s(e);
  auto num = [&](const char* key, int& v) {  // key at the start or after a comma ("order=" is not "naive_order=")
    for (std::size_t at = s.find(key); at != std::string::npos; at = s.find(key, at + 1))
      if (at == 0 || s[at - 1] == ',') {
        v = std::atoi(s.c_str() + at + std::strlen(key));
        return;
      }
  };
  auto flag = [&](const char* key, bool& v) {  // key=0 / key=1, absent: v as it is
    int i = v ? 1 : 0;
    num(key, i);
    v = i != 0;
  };
  num("threads=", threads);
  num("minblocks=", minb);
  flag("masks=", t.masks);
  flag("persist=", t.persist);
  num("wave=", t.wave);
  num("tail=", tail);
  flag("stats=", t.stats);
  num("march_blocks=", t.march_blocks);
  num("brushes=", t.brushes);
  flag("clock=", t.clock);
  flag("dist=", t.dist);
  flag("vdist=", t.vdist);
  flag("ileaf=", t.ileaf);
  flag("wfetch=", t.wfetch);
  num("order=", t.order);
  flag("naive_order=", t.naive_order);
  num("wave_order=", t.wave_order);
  num("passes=", t.passes);
  num("exitq=", t.exitq);
  num("exit_batch=", t.exit_batch);
  flag("exit_sync=", t.exit_sync);
  num("overlap=", t.overlap);
  num("carve=", t.carve);
  num("naive_carve=", t.naive_carve);
  if (t.exit_batch != 1 && t.exit_batch != 2 && t.exit_batch != 4) {
    std::fprintf(stderr, "vdbloc: VDBLOC_CUDA_RAYCAST exit_batch=%d: not 1, 2 or 4; using 1\n", t.exit_batch);
    t.exit_batch = 1;
  }
  t.tail = tail;
  const std::size_t k = shapeIndex(threads, minb);
  const bool found = k < kNumShapes;
  if (found) t.shape = k;
  if (found && (s.find("threads=") != std::string::npos || s.find("minblocks=") != std::string::npos)) t.naive_shape = k;
  if (!found) std::fprintf(stderr, "vdbloc: VDBLOC_CUDA_RAYCAST: no kernel shape threads=%d minblocks=%d; using the default\n", threads, minb);
  return t;
}

__global__ void iotaKernel(std::uint32_t* a, std::size_t n) {
  const std::size_t i = std::size_t(blockIdx.x) * blockDim.x + threadIdx.x;
  if (i < n) a[i] = std::uint32_t(i);
}

class CudaRaycast final : public RaycastDevice {
public:
  CudaRaycast(const void* grid, std::size_t gb, const void* igrid, std::size_t ib, std::size_t n_points) : n_points_(n_points) {
    int n = 0;
    check(cudaGetDeviceCount(&n), "cudaGetDeviceCount");
    if (n == 0) throw std::runtime_error("cuda raycast: no CUDA device");
    grid_.alloc(gb);
    igrid_.alloc(ib);
    check(cudaMemcpy(grid_.ptr, grid, gb, cudaMemcpyHostToDevice), "upload grid");
    check(cudaMemcpy(igrid_.ptr, igrid, ib, cudaMemcpyHostToDevice), "upload index grid");
    if (tuning_.masks) {
      // the march masks (host/raycast/virtual_scanner.cpp), with node pointers rebased to the device grid
      MarchMaskStore ms;
      buildMarchMasks(grid, ms, tuning_.ileaf ? igrid : nullptr, tuning_.dist, tuning_.vdist);
      if (ms.masks.leaf_neg) {
        leaf_neg_.alloc(ms.leaf_neg.size() * 8);
        lower_neg_.alloc(ms.lower_neg.size() * 8);
        check(cudaMemcpy(leaf_neg_.ptr, ms.leaf_neg.data(), ms.leaf_neg.size() * 8, cudaMemcpyHostToDevice), "upload masks");
        check(cudaMemcpy(lower_neg_.ptr, ms.lower_neg.data(), ms.lower_neg.size() * 8, cudaMemcpyHostToDevice), "upload masks");
        const char* hb = static_cast<const char*>(grid);
        char* db = grid_.as<char>();
        mm_.leaf_neg = leaf_neg_.as<const std::uint64_t>();
        mm_.lower_neg = lower_neg_.as<const std::uint64_t>();
        if (ms.masks.lower_dist) {  // built only with dist=1
          lower_dist_.alloc(ms.lower_dist.size());
          check(cudaMemcpy(lower_dist_.ptr, ms.lower_dist.data(), ms.lower_dist.size(), cudaMemcpyHostToDevice),
                "upload masks");
          mm_.lower_dist = lower_dist_.as<const std::uint8_t>();
        }
        if (ms.masks.leaf_dist) {  // built only with vdist=1
          leaf_dist_.alloc(ms.leaf_dist.size());
          check(cudaMemcpy(leaf_dist_.ptr, ms.leaf_dist.data(), ms.leaf_dist.size(), cudaMemcpyHostToDevice), "upload masks");
          mm_.leaf_dist = leaf_dist_.as<const std::uint8_t>();
        }
        mm_.first_leaf = db + (static_cast<const char*>(ms.masks.first_leaf) - hb);
        mm_.first_lower = db + (static_cast<const char*>(ms.masks.first_lower) - hb);
        if (ms.masks.index_first_leaf)
          mm_.index_first_leaf = igrid_.as<char>() + (static_cast<const char*>(ms.masks.index_first_leaf) -
                                                      static_cast<const char*>(igrid));
      }
    }
    flags_.alloc(n_points_ > 0 ? n_points_ : 1);
    check(cudaMemset(flags_.ptr, 0, flags_.count), "cudaMemset");
    counter_.alloc(sizeof(unsigned long long) * 2);
    next_.alloc(sizeof(unsigned long long));
    wave_count_.alloc(6 * sizeof(unsigned));
    int dev = 0;
    check(cudaGetDevice(&dev), "cudaGetDevice");
    check(cudaDeviceGetAttribute(&sms_, cudaDevAttrMultiProcessorCount, dev), "cudaDeviceGetAttribute");
    iota_.alloc((n_points_ > 0 ? n_points_ : 1) * sizeof(std::uint32_t));
    if (n_points_ > 0) iotaKernel<<<unsigned((n_points_ + 255) / 256), 256>>>(iota_.as<std::uint32_t>(), n_points_);
    check(cudaGetLastError(), "iotaKernel launch");
    check(cudaEventCreate(&ev0_), "cudaEventCreate");
    check(cudaEventCreate(&ev1_), "cudaEventCreate");
    if (tuning_.carve != -2 || tuning_.naive_carve >= 0) setCarveouts();
  }
  /// Tuning::carve / naive_carve: the carveout preference of every kernel a cast may launch.
  void setCarveouts() {
    auto set = [](auto fn, int pct) {
      if (pct >= 0)
        check(cudaFuncSetAttribute(fn, cudaFuncAttributePreferredSharedMemoryCarveout, std::min(pct, 100)),
              "cudaFuncSetAttribute carveout");
    };
    const int c = tuning_.carve < 0 ? (tuning_.carve == -1 ? 0 : -1) : tuning_.carve;  // the wavefront's
    const int fused = tuning_.carve;  // -1 / -2: the driver's choice
    for (auto fn : castKernels<kern::kCastShell, false>(std::make_index_sequence<kNumShapes>())) set(fn, fused);
    for (auto fn : castKernels<kern::kCastShell, true>(std::make_index_sequence<kNumShapes>())) set(fn, fused);
    set(slotMarchKernel, fused);
    set(slotFinishKernel<256, 2>, fused);
    for (auto fn : castKernels<kern::kCastNaive, false>(std::make_index_sequence<kNumShapes>())) set(fn, tuning_.naive_carve);
    for (bool fresh : {false, true})
      for (bool capped : {false, true})
        for (bool persistent : {false, true}) set(marchKernelFor(fresh, capped, persistent), c);
    set(waveRefineKernel<true>, c);
    set(waveRefineKernel<false>, c);
    for (int b : {1, 2, 4})
      for (bool d : {false, true}) set(exitKernelFor(b, d), c);
    set(waveFinishKernel, c);
  }
  ~CudaRaycast() override {
    cudaEventDestroy(ev0_);
    cudaEventDestroy(ev1_);
    if (side_) {
      cudaEventDestroy(ev_refined_);
      for (cudaEvent_t e : ev_exited_) cudaEventDestroy(e);
      cudaStreamDestroy(side_);
    }
  }

  void upload(const RayBatch& b) {
    const std::size_t pb = b.n_poses * sizeof(kern::Rigid3f), db = b.n_rays * sizeof(float4);
    poses_.alloc(pb);
    check(cudaMemcpy(poses_.ptr, b.poses, pb, cudaMemcpyHostToDevice), "upload poses");
    // the direction table rarely changes: uploaded only when it differs from the resident one
    dirs_resident_.sync(b, [&] {
      dirs_.alloc(db);
      check(cudaMemcpy(dirs_.ptr, b.dirs, db, cudaMemcpyHostToDevice), "upload directions");
    });
  }

  /// Refined casts as wavefront rounds (see waveMarchKernel): the host reads each queue's length
  /// (one 4-byte copy per pass) to size the next launch.
  /// Tuning::passes = 2: slotMarchKernel then slotFinishKernel over the rays interleaved as the fused
  /// kernel's (order=G), the parked rays in one slot per ray.
  void launchTwoPass(const RayBatch& b, const KernelOut& o) {
    const std::uint64_t n = std::uint64_t(b.n_poses) * b.n_rays;
    queue_[0].alloc(std::size_t(n) * sizeof(kern::ParkedRay));
    auto* park = queue_[0].as<kern::ParkedRay>();
    const std::uint32_t groups = tuning_.order <= 1 ? 1u : std::uint32_t(tuning_.order);
    const WaveArgs A{grid_.as<const nanovdb::FloatGrid>(), igrid_.as<const nanovdb::Int32Grid>(), b.params,
                     poses_.as<const kern::Rigid3f>(), dirs_.as<const float4>(), b.n_rays, b.min_range, b.max_range,
                     mm_, o, groups};
    const std::uint64_t slots = orderedSlots(n, groups);
    slotMarchKernel<<<unsigned((slots + kWaveThreads - 1) / kWaveThreads), kWaveThreads>>>(A, n, park);
    check(cudaGetLastError(), "slotMarchKernel launch");
    slotFinishKernel<256, 2><<<unsigned((slots + 255) / 256), 256>>>(A, n, park);
    check(cudaGetLastError(), "slotFinishKernel launch");
  }

  void launchWavefront(const RayBatch& b, const KernelOut& o) {
    const std::uint64_t n = std::uint64_t(b.n_poses) * b.n_rays;
    for (auto& q : queue_) q.alloc(std::size_t(n) * sizeof(kern::ParkedRay));
    auto* to_refine = queue_[0].as<kern::ParkedRay>();
    auto* to_march = queue_[1].as<kern::ParkedRay>();
    auto* cnt = wave_count_.as<unsigned>();  // [0]: rays parked for refinement, [1]: for the march, [2]: exits
    const WaveArgs A{grid_.as<const nanovdb::FloatGrid>(), igrid_.as<const nanovdb::Int32Grid>(), b.params,
                     poses_.as<const kern::Rigid3f>(), dirs_.as<const float4>(), b.n_rays, b.min_range, b.max_range,
                     mm_, o, std::uint32_t(std::max(1, tuning_.wave_order))};
    const auto blocks = waveBlocks;
    auto read = [&](int k) { return readCount(k); };
    const std::uint64_t tail = tuning_.tail >= 0 ? std::uint64_t(tuning_.tail) : std::max<std::uint64_t>(2048, n / 64);
    std::string log;
    // stats: time of each pass between events recorded after the launches (a pass after a queue
    // read includes the host round trip of that read)
    std::vector<cudaEvent_t> evs;
    std::vector<const char*> passes;
    auto mark = [&](const char* pass) {
      if (!tuning_.stats) return;
      cudaEvent_t e = nullptr;
      check(cudaEventCreate(&e), "cudaEventCreate");
      check(cudaEventRecord(e), "cudaEventRecord");
      evs.push_back(e);
      passes.push_back(pass);
    };
    mark("start");
    check(cudaMemsetAsync(cnt, 0, 6 * sizeof(unsigned)), "cudaMemset");
    // march passes: registers capped for 8 blocks per SM (march_blocks=8, the default) or unbounded
    // (march_blocks=0: 90-92 on sm_90 since the flat march, 5 blocks per SM)
    const bool mb8 = tuning_.march_blocks == 8, pm = tuning_.wfetch;
    const MarchKernelFn march_fresh = marchKernelFor(true, mb8, pm), march_again = marchKernelFor(false, mb8, pm);
    // wfetch=1: as many blocks as are resident at once, the lanes taking rays from next_
    auto marchBlocks = [&](decltype(march_fresh) fn, std::uint64_t k) -> unsigned {
      if (!tuning_.wfetch) return blocks(k);
      int per_sm = 0;
      check(cudaOccupancyMaxActiveBlocksPerMultiprocessor(&per_sm, fn, kWaveThreads, 0), "occupancy");
      check(cudaMemsetAsync(next_.ptr, 0, sizeof(unsigned long long)), "cudaMemset");
      return unsigned(std::min<std::uint64_t>(blocks(k), std::uint64_t(std::max(per_sm, 1)) * std::uint64_t(sms_)));
    };
    unsigned long long* next = tuning_.wfetch ? next_.as<unsigned long long>() : nullptr;
    // the fresh pass's slots: every ray, or with wave_order=G each pose's rays interleaved
    const std::uint64_t fresh_slots = A.groups > 1 ? std::uint64_t(b.n_poses) * orderedSlots(b.n_rays, A.groups) : n;
    march_fresh<<<marchBlocks(march_fresh, fresh_slots), kWaveThreads>>>(A, fresh_slots, nullptr, to_refine, cnt, next);
    check(cudaGetLastError(), "waveMarchKernel launch");
    mark("march");
    // exitq=-1 (auto): the exit pass unless the last cast that used it found grazing crossings
    // rare in its first refinement pass (then every kExitProbe-th cast uses it again to look)
    const bool exitq = tuning_.exitq > 0 || (tuning_.exitq < 0 && (!exits_rare_ || casts_without_exitq_ >= kExitProbe));
    casts_without_exitq_ = exitq ? 0 : casts_without_exitq_ + 1;
    const bool overlap = tuning_.overlap > 0 || (tuning_.overlap < 0 && n <= kOverlapMaxRays);
    if (exitq && overlap) {  // no pass times with overlap (two streams)
      for (cudaEvent_t e : evs) cudaEventDestroy(e);
      return overlappedRounds(A, tail, march_again, marchBlocks, next);
    }
    if (tuning_.stats) log += exitq ? " (exit pass)" : " (no exit pass)";
    // exit_sync=0: the exit passes take as many blocks as are resident at once
    const ExitKernelFn exit_fn = exitKernelFor(tuning_.exit_batch, !tuning_.exit_sync);
    std::uint64_t exit_resident = 0;
    if (exitq && !tuning_.exit_sync) {
      int per_sm = 0;
      check(cudaOccupancyMaxActiveBlocksPerMultiprocessor(&per_sm, exit_fn, kWaveThreads, 0), "occupancy");
      exit_resident = std::uint64_t(std::max(per_sm, 1)) * std::uint64_t(sms_);
    }
    for (int round = 0;; ++round) {
      const std::uint64_t nr = read(0);
      if (tuning_.stats) log += " refine " + std::to_string(nr);
      if (nr == 0) break;
      check(cudaMemsetAsync(cnt + 1, 0, 2 * sizeof(unsigned)), "cudaMemset");
      std::uint64_t nm = 0;    // rays parked for the march after this round
      bool nm_known = false;   // read with the exit count (no exit pass ran)
      if (exitq) {
        // the grazing crossings of this pass (at most one per candidate; the first pass is the
        // largest, so the buffer rarely grows after it)
        exits_.alloc(std::size_t(nr) * sizeof(ExitRay));
        ExitRay* exits = exits_.as<ExitRay>();
        waveRefineKernel<true><<<blocks(nr), kWaveThreads>>>(A, to_refine, nr, to_march, cnt + 1, exits, cnt + 2);
        check(cudaGetLastError(), "waveRefineKernel launch");
        mark("refine");
        unsigned v[2] = {0, 0};  // the march queue's and the exit queue's lengths, in one read
        if (tuning_.exit_sync) {
          // read before the exit pass: without grazing crossings (the sphere) the round needs no
          // other read than before the exit pass existed
          readCounts(1, v, 2);
          nm_known = v[1] == 0;
          if (v[1] > 0) {
            exit_fn<<<blocks(v[1]), kWaveThreads>>>(A, exits, v[1], nullptr, to_march, cnt + 1);
            check(cudaGetLastError(), "waveExitKernel launch");
            mark("exit");
          }
        } else {
          // exit_sync=0: the count stays on the device (at most one thread per candidate of this
          // pass); read after the pass, when the exit count is still this round's
          exit_fn<<<unsigned(std::min<std::uint64_t>(blocks(nr), exit_resident)), kWaveThreads>>>(A, exits, 0, cnt + 2,
                                                                                                 to_march, cnt + 1);
          check(cudaGetLastError(), "waveExitKernel launch");
          mark("exit");
          readCounts(1, v, 2);
          nm_known = true;
        }
        nm = v[0];
        if (round == 0) noteGrazing(v[1], nr);
        if (tuning_.stats) log += " exit " + std::to_string(v[1]);
      } else {
        waveRefineKernel<false><<<blocks(nr), kWaveThreads>>>(A, to_refine, nr, to_march, cnt + 1, nullptr, nullptr);
        check(cudaGetLastError(), "waveRefineKernel launch");
        mark("refine");
      }
      if (!nm_known) nm = read(1);
      if (tuning_.stats) log += " march " + std::to_string(nm);
      if (nm == 0) break;
      if (nm <= tail || round >= 63) {
        if (tuning_.stats) log += " (finish)";
        waveFinishKernel<<<blocks(nm), kWaveThreads>>>(A, to_march, nm);
        check(cudaGetLastError(), "waveFinishKernel launch");
        mark("finish");
        break;
      }
      check(cudaMemsetAsync(cnt, 0, sizeof(unsigned)), "cudaMemset");
      march_again<<<marchBlocks(march_again, nm), kWaveThreads>>>(A, nm, to_march, to_refine, cnt, next);
      check(cudaGetLastError(), "waveMarchKernel launch");
      mark("march");
    }
    if (tuning_.stats) {
      std::string times;
      if (!evs.empty()) check(cudaEventSynchronize(evs.back()), "cudaEventSynchronize");
      for (std::size_t k = 1; k < evs.size(); ++k) {
        float ms = 0.f;
        cudaEventElapsedTime(&ms, evs[k - 1], evs[k]);
        char b[48];
        std::snprintf(b, sizeof b, " %s %.3f", passes[k], double(ms));
        times += b;
      }
      for (cudaEvent_t e : evs) cudaEventDestroy(e);
      std::fprintf(stderr, "vdbloc cuda wavefront: %llu rays:%s; pass ms:%s\n", (unsigned long long)n, log.c_str(), times.c_str());
    }
  }

  /// Tuning::overlap: the wavefront's rounds after the first march pass (its rays parked in
  /// queue_[0], counter [0]) with each exit pass on side_, alongside the next march. Counters: [0]
  /// rays to refine, [1] to march (from the refinement pass), [2 + k] grazing crossings of a round
  /// of parity k (exitq_[k]), [4 + k] that round's brushes (back_[k]). Round r's exit pass runs
  /// beside round r + 1's march; its brushes are appended to the march queue of round r + 1's
  /// refinement pass once the default stream has waited for it. Every ray's steps stay in order, so
  /// the results are those of the other rounds.
  template <typename MarchFn, typename BlocksFn>
  void overlappedRounds(const WaveArgs& A, std::uint64_t tail, MarchFn march_again, BlocksFn marchBlocks,
                        unsigned long long* next) {
    if (!side_) {
      check(cudaStreamCreateWithFlags(&side_, cudaStreamNonBlocking), "cudaStreamCreateWithFlags");
      check(cudaEventCreateWithFlags(&ev_refined_, cudaEventDisableTiming), "cudaEventCreate");
      for (cudaEvent_t& e : ev_exited_) check(cudaEventCreateWithFlags(&e, cudaEventDisableTiming), "cudaEventCreate");
    }
    auto* to_refine = queue_[0].as<kern::ParkedRay>();
    auto* to_march = queue_[1].as<kern::ParkedRay>();
    auto* cnt = wave_count_.as<unsigned>();
    const auto blocks = waveBlocks;
    auto read = [&](int k) { return readCount(k); };  // on the default stream (what it waits for is in its order)
    const ExitKernelFn exit_fn = exitKernelFor(tuning_.exit_batch, false);
    bool pending[2] = {false, false};  // round parity k's exit pass launched, not yet waited for
    // the default stream waits for parity k's exit pass; returns its brushes
    auto join = [&](int k) -> std::uint64_t {
      if (!pending[k]) return 0;
      pending[k] = false;
      check(cudaStreamWaitEvent(nullptr, ev_exited_[k], 0), "cudaStreamWaitEvent");
      return read(4 + k);
    };
    auto march = [&](kern::ParkedRay* in, std::uint64_t k) {
      if (k == 0) return;
      march_again<<<marchBlocks(march_again, k), kWaveThreads>>>(A, k, in, to_refine, cnt, next);
      check(cudaGetLastError(), "waveMarchKernel launch");
    };
    auto append = [&](kern::ParkedRay* q, std::uint64_t at, const kern::ParkedRay* src, std::uint64_t k) {
      if (k > 0)
        check(cudaMemcpyAsync(q + at, src, std::size_t(k) * sizeof(kern::ParkedRay), cudaMemcpyDeviceToDevice),
              "append wavefront queue");
    };
    auto finish = [&](const kern::ParkedRay* in, std::uint64_t k) {
      if (k == 0) return;
      waveFinishKernel<<<blocks(k), kWaveThreads>>>(A, in, k);
      check(cudaGetLastError(), "waveFinishKernel launch");
    };
    for (int round = 0;; ++round) {
      const int k = round & 1;
      const std::uint64_t nr = read(0);
      if (nr == 0) {  // nothing to refine: the last exit pass's brushes, if any, march on
        const std::uint64_t nb = join(k ^ 1);
        if (nb == 0) break;
        check(cudaMemsetAsync(cnt, 0, sizeof(unsigned)), "cudaMemset");
        march(back_[k ^ 1].as<kern::ParkedRay>(), nb);
        continue;
      }
      // exitq_[k] and back_[k] were last used by round - 2's exit pass, joined in round - 1
      exitq_[k].alloc(std::size_t(nr) * sizeof(ExitRay));
      back_[k].alloc(std::size_t(nr) * sizeof(kern::ParkedRay));
      ExitRay* exits = exitq_[k].as<ExitRay>();
      check(cudaMemsetAsync(cnt + 1, 0, sizeof(unsigned)), "cudaMemset");
      check(cudaMemsetAsync(cnt + 2 + k, 0, sizeof(unsigned)), "cudaMemset");
      check(cudaMemsetAsync(cnt + 4 + k, 0, sizeof(unsigned)), "cudaMemset");
      waveRefineKernel<true><<<blocks(nr), kWaveThreads>>>(A, to_refine, nr, to_march, cnt + 1, exits, cnt + 2 + k);
      check(cudaGetLastError(), "waveRefineKernel launch");
      check(cudaEventRecord(ev_refined_, nullptr), "cudaEventRecord");
      // the march queue and both parities' crossing counts in one read; the exit pass then takes
      // one thread per crossing, so that its blocks retire as they finish and leave the SMs to the
      // march beside it (resident blocks walking the count would hold them to the end)
      unsigned v[3] = {0, 0, 0};
      readCounts(1, v, 3);
      const std::uint64_t nm = v[0], ne = v[1 + k];
      if (round == 0) noteGrazing(ne, nr);
      if (ne > 0) {
        check(cudaStreamWaitEvent(side_, ev_refined_, 0), "cudaStreamWaitEvent");
        exit_fn<<<blocks(ne), kWaveThreads, 0, side_>>>(A, exits, ne, nullptr, back_[k].as<kern::ParkedRay>(),
                                                        cnt + 4 + k);
        check(cudaGetLastError(), "waveExitKernel launch");
        check(cudaEventRecord(ev_exited_[k], side_), "cudaEventRecord");
        pending[k] = true;
      }
      // round - 1's brushes join the march queue (one pass over both: a pass of its own for the
      // few brushes would wait for their slowest march as long as the big one does)
      const std::uint64_t nb = join(k ^ 1);
      append(to_march, nm, back_[k ^ 1].as<kern::ParkedRay>(), nb);
      check(cudaMemsetAsync(cnt, 0, sizeof(unsigned)), "cudaMemset");
      if (nm + nb <= tail || round >= 63) {
        const std::uint64_t nk = join(k);  // this round's brushes too: one finish pass for all
        append(to_march, nm + nb, back_[k].as<kern::ParkedRay>(), nk);
        finish(to_march, nm + nb + nk);
        break;
      }
      march(to_march, nm + nb);
    }
    for (int k = 0; k < 2; ++k) join(k);  // the results are all in before the caller's downloads
  }

  /// Blocks of kWaveThreads for k rays of a wavefront pass.
  static unsigned waveBlocks(std::uint64_t k) { return unsigned((k + kWaveThreads - 1) / kWaveThreads); }
  /// Wavefront queue lengths: counters [first, first + n) of wave_count_ into v, on the default
  /// stream (after what it has queued).
  void readCounts(int first, unsigned* v, int n) {
    check(cudaMemcpy(v, wave_count_.as<unsigned>() + first, std::size_t(n) * sizeof(unsigned), cudaMemcpyDeviceToHost),
          "read wavefront queue lengths");
  }
  std::uint64_t readCount(int k) {
    unsigned v = 0;
    readCounts(k, &v, 1);
    return v;
  }
  /// Tuning::exitq=-1: a first refinement pass's grazing crossings ne of its nr candidates.
  void noteGrazing(std::uint64_t ne, std::uint64_t nr) { exits_rare_ = double(ne) < kExitRare * double(nr); }

  void launch(const RayBatch& batch, const KernelOut& out) {
    RayBatch b = batch;
    KernelOut o = out;
    if (tuning_.brushes >= 0) b.params.max_brushes = tuning_.brushes;
    const std::uint64_t n = std::uint64_t(b.n_poses) * b.n_rays;
    const bool wave = tuning_.wave > 0 || (tuning_.wave < 0 && n >= kWaveMinRays);
    if (b.mode != kern::kCastNaive && wave && n < (std::uint64_t(1) << 32)) return launchWavefront(b, o);
    // the naive baseline runs as plain NanoVDB code would: one ray per thread (castSensorRay's
    // naive mode reads the grid, never the masks)
    if (b.mode != kern::kCastNaive && tuning_.passes == 2 && !tuning_.persist && !tuning_.clock &&
        n < std::uint64_t(kNotParked))
      return launchTwoPass(b, o);
    static const auto shell = castKernels<kern::kCastShell, false>(std::make_index_sequence<kNumShapes>());
    static const auto shell_p = castKernels<kern::kCastShell, true>(std::make_index_sequence<kNumShapes>());
    static const auto naive = castKernels<kern::kCastNaive, false>(std::make_index_sequence<kNumShapes>());
    const bool naive_mode = b.mode == kern::kCastNaive, persist = tuning_.persist && !naive_mode;
    const bool clocked = tuning_.clock && !naive_mode;
    std::size_t shape = naive_mode ? tuning_.naive_shape : tuning_.shape;
    CastKernelFn fn = (naive_mode ? naive : (persist ? shell_p : shell))[shape];
    if (!naive_mode && !persist && shape == kTimedShape && tuning_.exit_batch > 1)  // exit_batch=2|4
      fn = tuning_.exit_batch == 4 ? &castKernel<kShapes[kTimedShape].threads, kShapes[kTimedShape].min_blocks,
                                                 kern::kCastShell, false, false, 4>
                                   : &castKernel<kShapes[kTimedShape].threads, kShapes[kTimedShape].min_blocks,
                                                 kern::kCastShell, false, false, 2>;
    if (clocked && !persist) {  // the timed instance has the default shape only
      if (shape != kTimedShape) std::fprintf(stderr, "vdbloc: VDBLOC_CUDA_RAYCAST clock=1: timing the default shape 256/2\n");
      shape = kTimedShape;
      fn = &castKernel<kShapes[kTimedShape].threads, kShapes[kTimedShape].min_blocks, kern::kCastShell, false, true>;
    }
    const int threads = kShapes[shape].threads;
    const std::uint32_t groups =
        (naive_mode && !tuning_.naive_order) || tuning_.order <= 1 ? 1u : std::uint32_t(tuning_.order);
    const std::uint64_t slots = orderedSlots(n, groups);
    std::uint64_t blocks = (slots + threads - 1) / threads;
    if (persist) {
      int per_sm = 0;
      check(cudaOccupancyMaxActiveBlocksPerMultiprocessor(&per_sm, fn, threads, 0), "occupancy");
      blocks = std::min<std::uint64_t>(blocks, std::uint64_t(std::max(per_sm, 1)) * std::uint64_t(sms_));
      check(cudaMemsetAsync(next_.ptr, 0, sizeof(unsigned long long)), "cudaMemset");
    }
    const std::size_t n_threads = std::size_t(blocks) * threads;
    if (clocked) {
      clk_.alloc(std::size_t(n) * sizeof(unsigned));
      lane_.alloc(n_threads * 2 * sizeof(unsigned long long));
      lane_sm_.alloc(n_threads * sizeof(unsigned));
      check(cudaMemsetAsync(lane_.ptr, 0, lane_.count), "cudaMemset");
      o.ray_clk = clk_.as<unsigned>();
      o.lane_ns = lane_.as<unsigned long long>();
      o.lane_sm = lane_sm_.as<unsigned>();
    }
    fn<<<unsigned(blocks), unsigned(threads)>>>(grid_.as<const nanovdb::FloatGrid>(), igrid_.as<const nanovdb::Int32Grid>(),
                                                b.params, poses_.as<const kern::Rigid3f>(), dirs_.as<const float4>(),
                                                b.n_rays, n, b.min_range, b.max_range, mm_, o,
                                                next_.as<unsigned long long>(), groups);
    check(cudaGetLastError(), "castKernel launch");
    if (clocked) printClock(n, b.n_rays, n_threads, persist ? 0u : groups, threads);
  }

  /// clock=1: where the time of a fused cast goes, to stderr. The SM cycles of the rays (quantiles,
  /// the costliest rays by flat index), when the threads started and ended relative to the first
  /// start, when each SM's last thread ended, how many threads were still running at fractions of
  /// the span, and (one ray per thread: groups > 0) the costliest rays' threads: start, end, SM.
  void printClock(std::uint64_t n, std::uint64_t n_rays, std::size_t n_threads, std::uint32_t groups, int threads) {
    std::vector<unsigned> clk(n), sm(n_threads);
    std::vector<unsigned long long> lane(2 * n_threads);
    check(cudaMemcpy(clk.data(), clk_.ptr, clk.size() * sizeof(unsigned), cudaMemcpyDeviceToHost), "download clock");
    check(cudaMemcpy(lane.data(), lane_.ptr, lane.size() * sizeof(unsigned long long), cudaMemcpyDeviceToHost), "download clock");
    check(cudaMemcpy(sm.data(), lane_sm_.ptr, sm.size() * sizeof(unsigned), cudaMemcpyDeviceToHost), "download clock");
    std::vector<std::uint32_t> order(n);
    for (std::uint64_t i = 0; i < n; ++i) order[i] = std::uint32_t(i);
    std::sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) { return clk[a] > clk[b]; });
    double sum = 0;
    for (unsigned c : clk) sum += c;
    auto q = [&](double f) { return clk[order[std::min<std::uint64_t>(n - 1, std::uint64_t(double(n) * (1.0 - f)))]]; };
    unsigned long long t0 = ~0ull, t_last = 0;
    for (std::size_t k = 0; k < n_threads; ++k)
      if (lane[2 * k]) {
        t0 = std::min(t0, lane[2 * k]);
        t_last = std::max(t_last, lane[2 * k + 1]);
      }
    const double span = t_last > t0 ? double(t_last - t0) * 1e-3 : 0.0;  // us
    std::vector<double> starts, ends;
    unsigned n_sm = 0;
    for (std::size_t k = 0; k < n_threads; ++k)
      if (lane[2 * k]) {
        starts.push_back(double(lane[2 * k] - t0) * 1e-3);
        ends.push_back(double(lane[2 * k + 1] - t0) * 1e-3);
        n_sm = std::max(n_sm, sm[k] + 1);
      }
    std::vector<double> sm_end(n_sm, 0.0);
    for (std::size_t k = 0; k < n_threads; ++k)
      if (lane[2 * k]) sm_end[sm[k]] = std::max(sm_end[sm[k]], double(lane[2 * k + 1] - t0) * 1e-3);
    std::string alive;  // from the (start, end) pairs, before they are sorted apart
    for (double f : {0.1, 0.25, 0.5, 0.75, 0.9, 0.99}) {
      std::size_t a = 0;
      for (std::size_t k = 0; k < starts.size(); ++k) a += starts[k] <= f * span && ends[k] > f * span ? 1 : 0;
      alive += " " + std::to_string(int(f * 100)) + "%:" + std::to_string(a);
    }
    for (auto* v : {&starts, &ends, &sm_end}) std::sort(v->begin(), v->end());
    auto qs = [](const std::vector<double>& v, double f) {  // quantile of a sorted vector
      return v.empty() ? 0.0 : v[std::min(v.size() - 1, std::size_t(double(v.size()) * f))];
    };
    std::string top;
    std::vector<std::int64_t> thread_of;
    if (groups > 0) {  // one ray per thread: slot j casts orderedRay(j)
      thread_of.assign(n, -1);
      for (std::size_t j = 0; j < n_threads; ++j) {
        const std::uint64_t i = j < orderedSlots(n, groups) ? orderedRay(j, n, groups) : ~std::uint64_t(0);
        if (i < n) thread_of[i] = std::int64_t(j);
      }
    }
    for (std::size_t k = 0; k < std::min<std::size_t>(12, n); ++k) {
      const std::uint32_t i = order[k];
      char b[128];
      std::snprintf(b, sizeof b, " %llu/%llu:%u", (unsigned long long)(i / n_rays), (unsigned long long)(i % n_rays), clk[i]);
      top += b;
      if (!thread_of.empty() && thread_of[i] >= 0) {
        const std::size_t j = std::size_t(thread_of[i]);
        std::snprintf(b, sizeof b, "[%.1f-%.1f us sm %u blk %zu]", double(lane[2 * j] - t0) * 1e-3,
                      double(lane[2 * j + 1] - t0) * 1e-3, sm[j], j / std::size_t(threads));
        top += b;
      }
    }
    int khz = 0, dev = 0;
    cudaGetDevice(&dev);
    cudaDeviceGetAttribute(&khz, cudaDevAttrClockRate, dev);
    std::fprintf(stderr,
                 "vdbloc cuda clock: %llu rays, %zu threads, %u SMs, SM clock %d MHz, span %.1f us; ray cycles mean %.0f "
                 "p50 %u p90 %u p99 %u p99.9 %u max %u; thread start us p50 %.1f p90 %.1f p99 %.1f max %.1f; "
                 "thread end us p10 %.1f p50 %.1f p90 %.1f p99 %.1f max %.1f; SM last end us min %.1f p10 %.1f "
                 "p50 %.1f p90 %.1f max %.1f; threads running at%s; costliest (pose/ray:cycles[thread])%s\n",
                 (unsigned long long)n, ends.size(), n_sm, khz / 1000, span, sum / double(n), q(0.5), q(0.9), q(0.99),
                 q(0.999), clk[order[0]], qs(starts, 0.5), qs(starts, 0.9), qs(starts, 0.99), qs(starts, 1.0),
                 qs(ends, 0.1), qs(ends, 0.5), qs(ends, 0.9), qs(ends, 0.99), qs(ends, 1.0), qs(sm_end, 0.0),
                 qs(sm_end, 0.1), qs(sm_end, 0.5), qs(sm_end, 0.9), qs(sm_end, 1.0), alive.c_str(), top.c_str());
  }

  void cast(const RayBatch& b, const RayOutputs& out) override {
    const std::size_t n = b.n_poses * b.n_rays;
    upload(b);
    std::size_t off = 0;
    auto slot = [&](bool want, std::size_t elem) -> std::size_t {
      if (!want) return SIZE_MAX;
      const std::size_t s = off;
      off += (n * elem + 255) & ~std::size_t(255);
      return s;
    };
    const std::size_t s_hit = slot(out.hit, 1), s_range = slot(out.range, 4), s_ps = slot(out.p_sensor, 16),
                      s_pm = slot(out.p_map, 16), s_n = slot(out.normal, 16), s_mp = slot(out.map_point, 4);
    results_.alloc(off > 0 ? off : 256);
    char* base = results_.as<char>();
    auto at = [&](std::size_t s) -> void* { return s == SIZE_MAX ? nullptr : base + s; };
    KernelOut o{static_cast<std::uint8_t*>(at(s_hit)), static_cast<float*>(at(s_range)), static_cast<float4*>(at(s_ps)),
                static_cast<float4*>(at(s_pm)), static_cast<float4*>(at(s_n)), static_cast<std::int32_t*>(at(s_mp)),
                nullptr, nullptr};
    check(cudaEventRecord(ev0_), "cudaEventRecord");
    launch(b, o);
    check(cudaEventRecord(ev1_), "cudaEventRecord");
    auto down = [&](void* dst, std::size_t s, std::size_t elem) {
      if (dst) check(cudaMemcpy(dst, base + s, n * elem, cudaMemcpyDeviceToHost), "download results");
    };
    down(out.hit, s_hit, 1);
    down(out.range, s_range, 4);
    down(out.p_sensor, s_ps, 16);
    down(out.p_map, s_pm, 16);
    down(out.normal, s_n, 16);
    down(out.map_point, s_mp, 4);
    check(cudaEventSynchronize(ev1_), "cudaEventSynchronize");
    float ms = 0.f;
    cudaEventElapsedTime(&ms, ev0_, ev1_);
    last_kernel_ms_ = ms;
  }

  void submap(const RayBatch& b, std::vector<std::uint32_t>& indices, std::size_t* hits) override {
    upload(b);
    indices.clear();
    *hits = 0;
    if (n_points_ == 0) return;
    auto* count = counter_.as<unsigned long long>();
    check(cudaEventRecord(ev0_), "cudaEventRecord");
    check(cudaMemsetAsync(count, 0, 2 * sizeof(unsigned long long)), "cudaMemset");
    KernelOut o{nullptr, nullptr, nullptr, nullptr, nullptr, nullptr, flags_.as<std::uint8_t>(), count};
    RayBatch b1 = b;
    b1.mode = kern::kCastShell;
    launch(b1, o);
    // compact the flagged map points (ascending indices), then clear the flags for the next call
    selected_.alloc(n_points_ * sizeof(std::uint32_t));
    std::size_t temp = 0;
    const std::uint32_t* iota = iota_.as<const std::uint32_t>();
    auto* num_sel = reinterpret_cast<int*>(count + 1);
    check(cub::DeviceSelect::Flagged(nullptr, temp, iota, flags_.as<std::uint8_t>(), selected_.as<std::uint32_t>(),
                                     num_sel, int(n_points_)),
          "cub temp size");
    temp_.alloc(temp > 0 ? temp : 16);
    check(cub::DeviceSelect::Flagged(temp_.ptr, temp, iota, flags_.as<std::uint8_t>(), selected_.as<std::uint32_t>(),
                                     num_sel, int(n_points_)),
          "cub select");
    check(cudaMemsetAsync(flags_.ptr, 0, n_points_), "cudaMemset flags");
    check(cudaEventRecord(ev1_), "cudaEventRecord");
    counts_host_.alloc(2);
    check(cudaMemcpyAsync(counts_host_.ptr, count, 2 * sizeof(unsigned long long), cudaMemcpyDeviceToHost),
          "download counts");
    check(cudaStreamSynchronize(nullptr), "download counts");
    int k = 0;
    std::memcpy(&k, &counts_host_.ptr[1], sizeof k);
    if (k < 0 || std::size_t(k) > n_points_) throw std::runtime_error("cuda raycast: submap count out of range");
    indices.resize(std::size_t(k));
    if (k > 0) check(cudaMemcpy(indices.data(), selected_.ptr, std::size_t(k) * 4, cudaMemcpyDeviceToHost), "download indices");
    float ms = 0.f;
    cudaEventElapsedTime(&ms, ev0_, ev1_);
    last_kernel_ms_ = ms;
    *hits = std::size_t(counts_host_.ptr[0]);
  }

  double lastKernelMs() const override { return last_kernel_ms_; }

private:
  Tuning tuning_ = readTuning();
  /// Tuning::exitq=-1: the last exit-pass cast's first pass had fewer than kExitRare grazing
  /// crossings per candidate; the casts since one used the exit pass
  static constexpr double kExitRare = 0.01;
  static constexpr int kExitProbe = 16;
  bool exits_rare_ = false;
  int casts_without_exitq_ = 0;
  /// Tuning::overlap: the exit passes' stream (non-blocking: the legacy default stream does not
  /// wait for it unless told), its events, and the queues of two rounds' crossings and brushes
  cudaStream_t side_ = nullptr;
  cudaEvent_t ev_refined_ = nullptr, ev_exited_[2] = {nullptr, nullptr};
  DevBuf back_[2], exitq_[2];
  std::size_t n_points_;
  kern::MarchMasks mm_;
  DevBuf leaf_neg_, lower_neg_, lower_dist_, leaf_dist_, next_;
  int sms_ = 1;
  DevBuf grid_, igrid_, poses_, dirs_, results_, flags_, counter_, selected_, temp_, iota_;
  DevBuf queue_[2], exits_, wave_count_, clk_, lane_, lane_sm_;
  ResidentDirections dirs_resident_;
  PinBuf counts_host_;
  cudaEvent_t ev0_ = nullptr, ev1_ = nullptr;
  double last_kernel_ms_ = 0.0;
};

}  // namespace

std::unique_ptr<RaycastDevice> makeCudaRaycast(const void* grid, std::size_t gb, const void* igrid, std::size_t ib,
                                               std::size_t n_points) {
  return std::make_unique<CudaRaycast>(grid, gb, igrid, ib, n_points);
}

}  // namespace vdbloc::detail
