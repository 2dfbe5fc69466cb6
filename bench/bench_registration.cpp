// Registration benchmarks: vdbloc ICP / point-to-plane / GICP / NDT (each backend) against PCL's
// NDT, GICP and ICP on the same data, downsampling and starts (PEERS.md settings), the kitti_pair
// convergence-basin sweep, and the standalone GPU cases (20k-point scan vs 100k-point target).
//
//   vdbloc_bench --benchmark_filter=Registration     # everything below
//   vdbloc_bench --benchmark_filter=RegGpu           # the GPU cases only (prints skips)
// Data: $VDBLOC_DATA_DIR, else ../shared/data; the GPU cases use a synthetic scene unless
// VDBLOC_BENCH_REG_SOURCE and VDBLOC_BENCH_REG_TARGET name point-cloud files.
#include <benchmark/benchmark.h>

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/features/normal_3d.h>
#include <pcl/registration/gicp.h>
#include <pcl/registration/icp.h>
#include <pcl/registration/ndt.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <random>

#include "bench_data.hpp"
#include "registration/reg_gpu.hpp"
#include "registration/reg_internal.hpp"
#include "vdbloc/core/filters.hpp"
#include "vdbloc/core/transform.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/pcl/conversions.hpp"
#include "vdbloc/registration/registration.hpp"

using namespace vdbloc;

namespace {
using vdbloc::bench::dataFile;

struct Pair {
  PointCloud source, target;
  Pose3 T_gt = Pose3::Identity();  // identity for room_scans (no ground truth)
  Pose3 init = Pose3::Identity();
  bool has_gt = false;
  bool ok = false;
};

PointCloud load(const std::string& p, double leaf) {
  ReadOptions o;
  o.non_finite = NonFinitePolicy::Drop;
  o.read_attributes = false;
  return voxelDownsample(readPointCloud(p, o), leaf);
}

const Pair& kitti() {
  static const Pair p = [] {
    Pair k;
    if (!std::filesystem::exists(dataFile("kitti_pair/source.ply"))) return k;
    k.source = load(dataFile("kitti_pair/source.ply"), 0.25);
    k.target = load(dataFile("kitti_pair/target.ply"), 0.25);
    std::ifstream f(dataFile("kitti_pair/T_target_source.txt"));
    Eigen::Matrix4d M;
    for (int i = 0; i < 16; ++i) f >> M(i / 4, i % 4);
    k.T_gt = orthonormalized(M);
    k.has_gt = true;
    k.ok = true;
    return k;
  }();
  return p;
}

const Pair& room() {
  static const Pair p = [] {
    Pair k;
    if (!std::filesystem::exists(dataFile("room_scans/room_scan1.pcd"))) return k;
    k.source = load(dataFile("room_scans/room_scan2.pcd"), 0.2);
    k.target = load(dataFile("room_scans/room_scan1.pcd"), 0.2);
    k.init = poseFromXYZRPY(1.79387, 0.720047, 0, 0, 0, 0.6931);
    k.ok = true;
    return k;
  }();
  return p;
}

// room_scans has no ground truth: errors are reported against our GICP result from the guess
// (forward/backward agreement 2 mm / 0.05 deg, see docs/registration.md).
Pose3 roomReference() {
  static const Pose3 T = [] {
    RegistrationSettings s;
    s.method = RegistrationMethod::Gicp;
    s.max_correspondence_distance_m = 0.5;
    s.translation_eps_m = 1e-6;
    s.rotation_eps_rad = 1e-6;
    return registerPointClouds(room().source, room().target, s, room().init).T_target_source;
  }();
  return T;
}

const Pair& pairFor(int which) { return which == 0 ? kitti() : room(); }
Pose3 referenceFor(int which) { return which == 0 ? kitti().T_gt : roomReference(); }

void setError(benchmark::State& st, const Pose3& est, const Pose3& ref) {
  const Pose3 d = ref.inverse() * est;
  st.counters["err_m"] = d.translation().norm();
  st.counters["err_deg"] = rotationAngle(d) * 180.0 / M_PI;
}

bool backendOk(benchmark::State& st, Backend b) {
  if (b == Backend::Cuda && !cudaStatus().available) {
    st.SkipWithError(("no CUDA: " + cudaStatus().reason).c_str());
    return false;
  }
  if (b == Backend::Vulkan && !vulkanStatus(true).available) {
    st.SkipWithError(("no Vulkan: " + vulkanStatus(true).reason).c_str());
    return false;
  }
  return true;
}

RegistrationSettings settings(RegistrationMethod m, int which, Backend b) {
  RegistrationSettings s;
  s.method = m;
  s.backend = b;
  s.max_correspondence_distance_m = which == 0 ? 1.0 : 0.5;
  s.num_neighbors = 10;
  s.ndt_resolution_m = 1.0;
  return s;
}

// ---- vdbloc --------------------------------------------------------------------------------
void BM_Registration_vdbloc(benchmark::State& st, int which, RegistrationMethod m, Backend b, int threads = 0,
                            double translation_eps_m = 1e-4) {
  const Pair& P = pairFor(which);
  if (!P.ok) {
    st.SkipWithError("data not found (set VDBLOC_DATA_DIR)");
    return;
  }
  if (!backendOk(st, b)) return;
  RegistrationSettings rs = settings(m, which, b);
  rs.num_threads = threads;
  rs.translation_eps_m = translation_eps_m;
  Registration reg(rs);
  reg.setTarget(P.target);
  RegistrationResult r;
  for (auto _ : st) {
    r = reg.align(P.source, P.init);
    benchmark::DoNotOptimize(r.T_target_source);
  }
  setError(st, r.T_target_source, referenceFor(which));
  st.counters["iters"] = r.iterations;
  st.counters["converged"] = r.converged;
  st.counters["target_ms"] = reg.targetBuildMilliseconds();
  st.counters["optimize_ms"] = r.milliseconds["optimize"];
  st.counters["src_pts"] = static_cast<double>(P.source.size());
}

// ---- PCL peers (PEERS.md settings) ------------------------------------------------------------
using PclCloud = pcl::PointCloud<pcl::PointXYZ>;

void BM_Registration_pcl(benchmark::State& st, int which, const std::string& method) {
  const Pair& P = pairFor(which);
  if (!P.ok) {
    st.SkipWithError("data not found (set VDBLOC_DATA_DIR)");
    return;
  }
  auto src = toPcl<pcl::PointXYZ>(P.source).makeShared();
  auto tgt = toPcl<pcl::PointXYZ>(P.target).makeShared();
  const Eigen::Matrix4f guess = P.init.matrix().cast<float>();
  const double max_corr = which == 0 ? 1.0 : 0.5;
  Eigen::Matrix4f T = Eigen::Matrix4f::Identity();
  int iters = 0;
  bool conv = false;
  PclCloud out;
  if (method == "ndt") {
    pcl::NormalDistributionsTransform<pcl::PointXYZ, pcl::PointXYZ> ndt;
    ndt.setResolution(1.0f);
    ndt.setStepSize(0.1);
    ndt.setTransformationEpsilon(1e-4);
    ndt.setMaximumIterations(64);
    ndt.setInputTarget(tgt);
    for (auto _ : st) {
      ndt.setInputSource(src);
      ndt.align(out, guess);
      T = ndt.getFinalTransformation();
    }
    iters = ndt.getFinalNumIteration();
    conv = ndt.hasConverged();
  } else if (method == "gicp") {
    pcl::GeneralizedIterativeClosestPoint<pcl::PointXYZ, pcl::PointXYZ> g;
    g.setMaxCorrespondenceDistance(max_corr);
    g.setCorrespondenceRandomness(20);
    g.setMaximumIterations(64);
    g.setInputTarget(tgt);
    for (auto _ : st) {
      g.setInputSource(src);  // source covariances are recomputed per source, as ours are
      g.align(out, guess);
      T = g.getFinalTransformation();
    }
    conv = g.hasConverged();
  } else if (method == "icp") {
    pcl::IterativeClosestPoint<pcl::PointXYZ, pcl::PointXYZ> icp;
    icp.setMaxCorrespondenceDistance(max_corr);
    icp.setMaximumIterations(64);
    icp.setTransformationEpsilon(1e-8);
    icp.setInputTarget(tgt);
    for (auto _ : st) {
      icp.setInputSource(src);
      icp.align(out, guess);
      T = icp.getFinalTransformation();
    }
    conv = icp.hasConverged();
  } else {  // icp-plane: target normals k 20 (computed once, like our target normals)
    using PN = pcl::PointNormal;
    pcl::PointCloud<PN>::Ptr tn(new pcl::PointCloud<PN>), sn(new pcl::PointCloud<PN>);
    auto withNormals = [](const PclCloud::Ptr& c, pcl::PointCloud<PN>::Ptr& o) {
      pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> ne;
      pcl::PointCloud<pcl::Normal> n;
      ne.setInputCloud(c);
      ne.setKSearch(20);
      ne.compute(n);
      pcl::concatenateFields(*c, n, *o);
    };
    withNormals(tgt, tn);
    withNormals(src, sn);
    pcl::IterativeClosestPointWithNormals<PN, PN> icp;
    icp.setMaxCorrespondenceDistance(max_corr);
    icp.setMaximumIterations(64);
    icp.setTransformationEpsilon(1e-8);
    icp.setInputTarget(tn);
    pcl::PointCloud<PN> o2;
    for (auto _ : st) {
      icp.setInputSource(sn);
      icp.align(o2, guess);
      T = icp.getFinalTransformation();
    }
    conv = icp.hasConverged();
  }
  Pose3 est = Pose3::Identity();
  est.matrix() = T.cast<double>();
  est = orthonormalized(est.matrix());
  setError(st, est, referenceFor(which));
  st.counters["iters"] = iters;
  st.counters["converged"] = conv;
}

// ---- convergence-basin sweep (kitti_pair) -------------------------------------------------------
void BM_Registration_basin(benchmark::State& st, RegistrationMethod m) {
  const Pair& P = kitti();
  if (!P.ok) {
    st.SkipWithError("data not found (set VDBLOC_DATA_DIR)");
    return;
  }
  const int trials = static_cast<int>(st.range(0));
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<Pose3> starts;
  for (int t = 0; t < trials; ++t) {
    Eigen::Vector3d dt(u(rng), u(rng), 0.2 * u(rng));
    dt *= std::abs(u(rng)) / std::max(dt.norm(), 1e-9);
    const double yaw = 10.0 * M_PI / 180.0 * u(rng);
    starts.push_back(P.T_gt * poseFromXYZRPY(dt.x(), dt.y(), dt.z(), 0, 0, yaw));
  }
  Registration reg(settings(m, 0, Backend::Cpu));
  reg.setTarget(P.target);
  int ok = 0;
  for (auto _ : st) {
    ok = 0;
    for (const auto& T0 : starts) {
      const auto r = reg.align(P.source, T0);
      const Pose3 d = P.T_gt.inverse() * r.T_target_source;
      ok += (d.translation().norm() < 0.05 && rotationAngle(d) * 180 / M_PI < 0.5) ? 1 : 0;
    }
  }
  st.counters["success_rate"] = double(ok) / trials;
  st.counters["trials"] = trials;
}

// ---- standalone GPU cases: 20k-point scan vs 100k-point target ---------------------------------
struct BigCase {
  PointCloud source, target;
  Pose3 T_gt = Pose3::Identity();
};
PointCloud syntheticSite(unsigned seed, std::size_t n) {
  // ground plane + box buildings + poles over 80 x 80 m, sampled uniformly by area
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  std::normal_distribution<float> nz(0.f, 0.01f);
  PointCloud c;
  struct Box {
    float x, y, w, d, h;
  };
  std::vector<Box> boxes;
  std::mt19937 lay(99);  // same layout for every seed
  std::uniform_real_distribution<float> ul(-35.f, 35.f), us(2.f, 8.f), uh(3.f, 12.f);
  for (int i = 0; i < 30; ++i) boxes.push_back({ul(lay), ul(lay), us(lay), us(lay), uh(lay)});
  for (std::size_t i = 0; i < n; ++i) {
    const float r = u(rng);
    Eigen::Vector3f p;
    if (r < 0.4f) {
      p = {80.f * u(rng) - 40.f, 80.f * u(rng) - 40.f, 0.f};
    } else {
      const Box& b = boxes[static_cast<std::size_t>(u(rng) * boxes.size()) % boxes.size()];
      const int face = static_cast<int>(u(rng) * 4) % 4;
      const float s = u(rng), z = u(rng) * b.h;
      if (face == 0) p = {b.x + s * b.w, b.y, z};
      else if (face == 1) p = {b.x + s * b.w, b.y + b.d, z};
      else if (face == 2) p = {b.x, b.y + s * b.d, z};
      else p = {b.x + b.w, b.y + s * b.d, z};
    }
    c.push_back(p + Eigen::Vector3f(nz(rng), nz(rng), nz(rng)));
  }
  return c;
}
const BigCase& bigCase() {
  static const BigCase b = [] {
    BigCase c;
    const char* ps = std::getenv("VDBLOC_BENCH_REG_SOURCE");
    const char* pt = std::getenv("VDBLOC_BENCH_REG_TARGET");
    if (ps && pt) {
      c.source = readPointCloud(ps);
      c.target = readPointCloud(pt);
      return c;
    }
    c.T_gt = poseFromXYZRPY(0.4, -0.3, 0.05, 0.01, -0.01, 0.05);
    c.target = syntheticSite(1, 100000);
    c.source = transformCloud(syntheticSite(2, 20000), c.T_gt.inverse());
    return c;
  }();
  return b;
}

void BM_RegGpu(benchmark::State& st, RegistrationMethod m, Backend b) {
  if (!backendOk(st, b)) return;
  const BigCase& C = bigCase();
  RegistrationSettings s = settings(m, 0, b);
  Registration reg(s);
  try {
    reg.setTarget(C.target);
    (void)reg.align(C.source);  // uploads the target (resident afterwards)
  } catch (const std::exception& e) {
    st.SkipWithError(e.what());
    return;
  }
  RegistrationResult r;
  std::vector<double> ms;  // per alignment: the targets are medians
  for (auto _ : st) {
    const auto t0 = std::chrono::steady_clock::now();
    r = reg.align(C.source);
    benchmark::DoNotOptimize(r.T_target_source);
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  std::sort(ms.begin(), ms.end());
  if (!ms.empty()) {
    st.counters["median_ms"] = ms[ms.size() / 2];
    st.counters["p90_ms"] = ms[std::min(ms.size() - 1, ms.size() * 9 / 10)];
  }
  setError(st, r.T_target_source, C.T_gt);
  st.counters["iters"] = r.iterations;
  st.counters["optimize_ms"] = r.milliseconds["optimize"];
  st.counters["report_ms"] = r.milliseconds["report"];
  st.counters["source_ms"] = r.milliseconds["source"];
  st.counters["linearize_ms"] = r.milliseconds["linearize"];  // device evaluations incl. launch + copy-back
  st.counters["src_pts"] = static_cast<double>(C.source.size());
  st.counters["tgt_pts"] = static_cast<double>(C.target.size());
}

// ---- one call of each device piece (same 20k / 100k case, pose = ground truth): per-evaluation
// latency including launch, device reduction, copy-back and sync
enum class GpuPiece { NdtEval, NdtReport, GicpEval, GicpGeo, SourceUpload, SourceCov };
void BM_RegGpuPiece(benchmark::State& st, GpuPiece piece, Backend b) {
  if (!backendOk(st, b)) return;
  const BigCase& C = bigCase();
  const bool ndt = piece == GpuPiece::NdtEval || piece == GpuPiece::NdtReport;
  const RegistrationSettings s = settings(ndt ? RegistrationMethod::Ndt : RegistrationMethod::Gicp, 0, b);
  std::vector<reg::NdtLevel> levels;
  std::vector<Eigen::Matrix3d> tcov;
  std::vector<Eigen::Vector3d> tn;
  if (ndt) {
    levels.push_back(reg::buildNdtLevel(C.target.points, s.ndt_resolution_m, std::max(3, s.ndt_min_points_per_voxel),
                                        s.ndt_covariance_min_eigen_ratio, s.ndt_outlier_ratio,
                                        static_cast<int>(s.ndt_neighbors)));
  } else {
    reg::KdTree tt;
    tt.build(C.target.points.data(), C.target.size());
    reg::estimateCovariances(C.target.points, tt, s.num_neighbors, s.gicp_plane_epsilon, &tcov, &tn);
  }
  std::shared_ptr<reg::GpuTarget> g;
  try {
    g = reg::makeGpuTarget(b, reg::GpuTargetData{&C.target.points, &levels, s.max_correspondence_distance_m,
                                                 tn.empty() ? nullptr : &tn, tcov.empty() ? nullptr : &tcov});
    g->setSource(C.source.points);
    if (!ndt && !g->computeSourceCovariances(s.num_neighbors, s.gicp_plane_epsilon)) {
      st.SkipWithError("no device covariances on this backend");
      return;
    }
  } catch (const std::exception& e) {
    st.SkipWithError(e.what());
    return;
  }
  const Pose3 T = C.T_gt;
  kern::LinearSystem<double> sys;
  Eigen::Matrix<double, 6, 6> H;
  if (!ndt) sys = g->icpLinearize(2, T, s.max_correspondence_distance_m, 0, 1.0);
  for (auto _ : st) {
    switch (piece) {
      case GpuPiece::NdtEval: sys = g->ndtLinearize(0, T, true); break;
      case GpuPiece::NdtReport: g->ndtReport(0, T, sys, H); break;
      case GpuPiece::GicpEval: sys = g->icpLinearize(2, T, s.max_correspondence_distance_m, 0, 1.0); break;
      case GpuPiece::GicpGeo: g->icpGeometricInformation(T, H); break;
      case GpuPiece::SourceUpload: g->setSource(C.source.points); break;
      case GpuPiece::SourceCov:
        g->setSource(C.source.points);
        g->computeSourceCovariances(s.num_neighbors, s.gicp_plane_epsilon);
        break;
    }
    benchmark::DoNotOptimize(sys.e);
    benchmark::DoNotOptimize(H(0, 0));
  }
  st.counters["inliers"] = static_cast<double>(sys.inliers);
}
}  // namespace

#define REG_CASE(name, which, m, b) \
  BENCHMARK_CAPTURE(BM_Registration_vdbloc, name, which, m, b)->Unit(benchmark::kMillisecond)->MinTime(0.5)
REG_CASE(kitti_icp_cpu, 0, RegistrationMethod::Icp, Backend::Cpu);
REG_CASE(kitti_icp_plane_cpu, 0, RegistrationMethod::IcpPlane, Backend::Cpu);
REG_CASE(kitti_gicp_cpu, 0, RegistrationMethod::Gicp, Backend::Cpu);
REG_CASE(kitti_ndt_cpu, 0, RegistrationMethod::Ndt, Backend::Cpu);
REG_CASE(kitti_icp_vulkan, 0, RegistrationMethod::Icp, Backend::Vulkan);
REG_CASE(kitti_gicp_vulkan, 0, RegistrationMethod::Gicp, Backend::Vulkan);
REG_CASE(kitti_ndt_vulkan, 0, RegistrationMethod::Ndt, Backend::Vulkan);
REG_CASE(kitti_gicp_cuda, 0, RegistrationMethod::Gicp, Backend::Cuda);
REG_CASE(kitti_ndt_cuda, 0, RegistrationMethod::Ndt, Backend::Cuda);
// one thread: CPU time comparable with PCL's single-threaded NDT/GICP on a shared machine
#define REG_CASE1(name, which, m)                                                                \
  BENCHMARK_CAPTURE(BM_Registration_vdbloc, name, which, m, Backend::Cpu, 1)                     \
      ->Unit(benchmark::kMillisecond)->MinTime(0.5)
REG_CASE1(kitti_icp_cpu_1thread, 0, RegistrationMethod::Icp);
REG_CASE1(kitti_icp_plane_cpu_1thread, 0, RegistrationMethod::IcpPlane);
REG_CASE1(kitti_gicp_cpu_1thread, 0, RegistrationMethod::Gicp);
REG_CASE1(kitti_ndt_cpu_1thread, 0, RegistrationMethod::Ndt);
REG_CASE1(room_gicp_cpu_1thread, 1, RegistrationMethod::Gicp);
// small_gicp's default convergence (1e-3 m, 0.1 deg), for the like-for-like ratio
BENCHMARK_CAPTURE(BM_Registration_vdbloc, kitti_gicp_cpu_1thread_eps1mm, 0, RegistrationMethod::Gicp, Backend::Cpu, 1, 1e-3)
    ->Unit(benchmark::kMillisecond)->MinTime(0.5);
BENCHMARK_CAPTURE(BM_Registration_vdbloc, kitti_gicp_cpu_eps1mm, 0, RegistrationMethod::Gicp, Backend::Cpu, 0, 1e-3)
    ->Unit(benchmark::kMillisecond)->MinTime(0.5);
REG_CASE1(room_ndt_cpu_1thread, 1, RegistrationMethod::Ndt);
REG_CASE(room_icp_cpu, 1, RegistrationMethod::Icp, Backend::Cpu);
REG_CASE(room_icp_plane_cpu, 1, RegistrationMethod::IcpPlane, Backend::Cpu);
REG_CASE(room_gicp_cpu, 1, RegistrationMethod::Gicp, Backend::Cpu);
REG_CASE(room_ndt_cpu, 1, RegistrationMethod::Ndt, Backend::Cpu);

#define PCL_CASE(name, which, m) \
  BENCHMARK_CAPTURE(BM_Registration_pcl, name, which, std::string(m))->Unit(benchmark::kMillisecond)->MinTime(1.0)
PCL_CASE(kitti_pcl_ndt, 0, "ndt");
PCL_CASE(kitti_pcl_gicp, 0, "gicp");
PCL_CASE(kitti_pcl_icp, 0, "icp");
PCL_CASE(kitti_pcl_icp_plane, 0, "icp-plane");
PCL_CASE(room_pcl_ndt, 1, "ndt");
PCL_CASE(room_pcl_gicp, 1, "gicp");

BENCHMARK_CAPTURE(BM_Registration_basin, icp, RegistrationMethod::Icp)->Arg(50)->Iterations(1)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Registration_basin, icp_plane, RegistrationMethod::IcpPlane)->Arg(50)->Iterations(1)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Registration_basin, gicp, RegistrationMethod::Gicp)->Arg(50)->Iterations(1)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Registration_basin, ndt, RegistrationMethod::Ndt)->Arg(50)->Iterations(1)->Unit(benchmark::kMillisecond);

BENCHMARK_CAPTURE(BM_RegGpu, ndt_20k_100k_cpu, RegistrationMethod::Ndt, Backend::Cpu)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_RegGpu, ndt_20k_100k_cuda, RegistrationMethod::Ndt, Backend::Cuda)->Unit(benchmark::kMillisecond)->MinTime(2.0);
BENCHMARK_CAPTURE(BM_RegGpu, ndt_20k_100k_vulkan, RegistrationMethod::Ndt, Backend::Vulkan)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_RegGpu, gicp_20k_100k_cpu, RegistrationMethod::Gicp, Backend::Cpu)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_RegGpu, gicp_20k_100k_cuda, RegistrationMethod::Gicp, Backend::Cuda)->Unit(benchmark::kMillisecond)->MinTime(2.0);
BENCHMARK_CAPTURE(BM_RegGpu, gicp_20k_100k_vulkan, RegistrationMethod::Gicp, Backend::Vulkan)->Unit(benchmark::kMillisecond);
#define GPU_PIECE(name, piece) \
  BENCHMARK_CAPTURE(BM_RegGpuPiece, name, GpuPiece::piece, Backend::Cuda)->Unit(benchmark::kMicrosecond)->MinTime(1.0)
GPU_PIECE(ndt_eval_cuda, NdtEval);
GPU_PIECE(ndt_report_cuda, NdtReport);
GPU_PIECE(gicp_eval_cuda, GicpEval);
GPU_PIECE(gicp_geo_cuda, GicpGeo);
GPU_PIECE(source_upload_cuda, SourceUpload);
GPU_PIECE(source_upload_cov_cuda, SourceCov);
