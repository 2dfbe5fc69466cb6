// Fusion and mapping: GPS particle filter, cloud metrics (ours vs PCL KdTreeFLANN), Hough planes of a
// 1M-point map, voxel-map accumulation (vs PCL VoxelGrid on the same points), depth to cloud.
// Threads: the TBB parts use 2 threads (the dev VM has 2 cores).
#include <benchmark/benchmark.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>

#include <filesystem>

#include "bench_data.hpp"
#include "vdbloc/core/transform.hpp"
#include "vdbloc/eval/cloud_metrics.hpp"
#include "vdbloc/fusion/depth_camera.hpp"
#include "vdbloc/fusion/gps_pf.hpp"
#include "vdbloc/io/point_cloud_io.hpp"
#include "vdbloc/io/trajectory_io.hpp"
#include "vdbloc/mapping/hough_planes.hpp"
#include "vdbloc/mapping/voxel_map.hpp"

using namespace vdbloc;

namespace {
using vdbloc::bench::dataFile;
bool haveData(benchmark::State& st, const std::string& rel) {
  if (std::filesystem::exists(dataFile(rel))) return true;
  st.SkipWithError(("data missing: " + dataFile(rel)).c_str());
  return false;
}
pcl::PointCloud<pcl::PointXYZ>::Ptr toPcl(const PointCloud& c) {
  pcl::PointCloud<pcl::PointXYZ>::Ptr p(new pcl::PointCloud<pcl::PointXYZ>);
  p->resize(c.size());
  for (std::size_t i = 0; i < c.size(); ++i) (*p)[i] = pcl::PointXYZ(c.points[i].x(), c.points[i].y(), c.points[i].z());
  return p;
}
}  // namespace

static void BM_GpsPf_Drive900s(benchmark::State& st) {
  gps::GpsSimSettings sim;
  const gps::GpsSimData d = gps::simulateGpsDrive(sim);
  gps::GpsPfSettings pf;
  pf.num_particles = static_cast<int>(st.range(0));
  for (auto _ : st) {
    auto r = gps::runGpsPfExperiment(d, pf);
    benchmark::DoNotOptimize(r.pf_best_path.rmse_m);
  }
  st.SetItemsProcessed(st.iterations() * static_cast<long>(d.odometry.size()));  // filter steps
}
BENCHMARK(BM_GpsPf_Drive900s)->Arg(100)->Arg(400)->Arg(1600)->Unit(benchmark::kMillisecond)->Iterations(2);

// Overlap ratio + mean deviation of kitti_pair source vs target (69k vs 69k points), 1 thread.
static void BM_CloudMetrics_Vdbloc(benchmark::State& st) {
  if (!haveData(st, "kitti_pair/source.ply")) return;
  const PointCloud a = readPointCloud(dataFile("kitti_pair/source.ply")), b = readPointCloud(dataFile("kitti_pair/target.ply"));
  CloudMetricsSettings s;
  s.overlap_radius_m = 0.2;
  s.num_threads = 1;
  for (auto _ : st) {
    const CloudMetrics m = compareClouds(a, b, s);
    st.counters["overlap"] = m.overlap_ratio;
    st.counters["mean_dev_m"] = m.mean_deviation_m;
  }
  st.SetItemsProcessed(st.iterations() * static_cast<long>(a.size()));
}
BENCHMARK(BM_CloudMetrics_Vdbloc)->Unit(benchmark::kMillisecond)->Iterations(5);

static void BM_CloudMetrics_PclKdTreeFlann(benchmark::State& st) {
  if (!haveData(st, "kitti_pair/source.ply")) return;
  const auto a = toPcl(readPointCloud(dataFile("kitti_pair/source.ply"))), b = toPcl(readPointCloud(dataFile("kitti_pair/target.ply")));
  for (auto _ : st) {
    pcl::KdTreeFLANN<pcl::PointXYZ> tree;  // build included, as in compareClouds
    tree.setInputCloud(b);
    std::vector<int> idx(1);
    std::vector<float> d2(1);
    std::size_t in = 0;
    double sum = 0;
    for (const auto& p : a->points) {
      tree.nearestKSearch(p, 1, idx, d2);
      const double d = std::sqrt(d2[0]);
      sum += d;
      in += d <= 0.2;
    }
    st.counters["overlap"] = static_cast<double>(in) / static_cast<double>(a->size());
    st.counters["mean_dev_m"] = sum / static_cast<double>(a->size());
  }
  st.SetItemsProcessed(st.iterations() * static_cast<long>(a->size()));
}
BENCHMARK(BM_CloudMetrics_PclKdTreeFlann)->Unit(benchmark::kMillisecond)->Iterations(5);

// Plane extraction of a ~1M-point synthetic building (2 threads), and of the accumulated balm map.
static void BM_HoughPlanes_Synthetic1M(benchmark::State& st) {
  PlaneSceneSettings ps;
  ps.point_spacing_m = 0.027;  // ~1.0M points
  std::vector<PlaneRectangle> truth;
  const PointCloud c = makePlaneScene(ps, truth);
  HoughPlaneSettings s;
  s.num_threads = 2;
  for (auto _ : st) {
    const PlaneMap m = extractPlanes(c, s);
    st.counters["points"] = static_cast<double>(c.size());
    st.counters["patches"] = static_cast<double>(m.patches.size());
    st.counters["recall"] = evaluatePlanes(m, truth).recall;
  }
}
BENCHMARK(BM_HoughPlanes_Synthetic1M)->Unit(benchmark::kMillisecond)->Iterations(2);

static PointCloud balmMap(std::size_t count, double voxel) {
  AccumulateOptions o;
  o.count = count;
  o.map.voxel_m = voxel;
  return accumulateScans(dataFile("balm_seq"), dataFile("balm_seq/poses.txt"), o).toCloud();
}

static void BM_HoughPlanes_BalmMap(benchmark::State& st) {
  if (!haveData(st, "balm_seq/poses.txt")) return;
  const PointCloud c = balmMap(0, 0.1);  // all 90 scans: ~1.08M points
  HoughPlaneSettings s;
  s.num_threads = 2;
  for (auto _ : st) {
    const PlaneMap m = extractPlanes(c, s);
    st.counters["points"] = static_cast<double>(c.size());
    st.counters["patches"] = static_cast<double>(m.patches.size());
  }
}
BENCHMARK(BM_HoughPlanes_BalmMap)->Unit(benchmark::kMillisecond)->Iterations(1);

// Accumulating 10 balm scans into a 0.1 m voxel map vs transforming + concatenating them and running
// PCL VoxelGrid (0.1 m leaf) once (a centroid per voxel instead of up to 4 real points).
static void BM_VoxelMap_Balm10(benchmark::State& st) {
  if (!haveData(st, "balm_seq/poses.txt")) return;
  for (auto _ : st) {
    const PointCloud c = balmMap(10, 0.1);
    st.counters["points"] = static_cast<double>(c.size());
  }
}
BENCHMARK(BM_VoxelMap_Balm10)->Unit(benchmark::kMillisecond)->Iterations(3);

static void BM_PclVoxelGrid_Balm10(benchmark::State& st) {
  if (!haveData(st, "balm_seq/poses.txt")) return;
  const Trajectory poses = readTrajectory(dataFile("balm_seq/poses.txt"));
  for (auto _ : st) {
    pcl::PointCloud<pcl::PointXYZ>::Ptr all(new pcl::PointCloud<pcl::PointXYZ>);
    ReadOptions ro;
    ro.non_finite = NonFinitePolicy::Drop;
    for (int i = 0; i < 10; ++i) {
      char name[64];
      std::snprintf(name, sizeof(name), "balm_seq/scan_%03d.pcd", i);
      PointCloud sc = readPointCloud(dataFile(name), ro);
      PointCloud kept;  // the same range filter as the voxel map (PCL VoxelGrid overflows on stray far points)
      for (std::size_t k = 0; k < sc.size(); ++k) {
        const float r = sc.point(k).norm();
        if (r >= 0.5f && r <= 80.f) kept.push_back(sc.point(k));
      }
      *all += *toPcl(transformCloud(kept, poses[static_cast<std::size_t>(i)].T));
    }
    pcl::VoxelGrid<pcl::PointXYZ> vg;
    vg.setInputCloud(all);
    vg.setLeafSize(0.1f, 0.1f, 0.1f);
    pcl::PointCloud<pcl::PointXYZ> out;
    vg.filter(out);
    st.counters["points"] = static_cast<double>(out.size());
  }
}
BENCHMARK(BM_PclVoxelGrid_Balm10)->Unit(benchmark::kMillisecond)->Iterations(3);

static void BM_DepthToCloud_Tum(benchmark::State& st) {
  if (!haveData(st, "rgbd/TUM_depth.png")) return;
  const DepthImage img = readDepthPng(dataFile("rgbd/TUM_depth.png"));
  const CameraIntrinsics K = CameraIntrinsics::tumFreiburg1();
  for (auto _ : st) {
    const PointCloud c = depthToCloud(img, K);
    benchmark::DoNotOptimize(c.data());
  }
  st.SetItemsProcessed(st.iterations() * 640 * 480);
}
BENCHMARK(BM_DepthToCloud_Tum)->Unit(benchmark::kMillisecond);
