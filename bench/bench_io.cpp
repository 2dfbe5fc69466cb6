// I/O and filter benchmarks on the real data (../shared/data), each next to its PCL 1.13 peer in
// the same run: PCD binary / binary_compressed and PLY reading, PCD writing, voxel downsampling.
#include <benchmark/benchmark.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/io/pcd_io.h>
#include <pcl/io/ply_io.h>
#include <pcl/point_types.h>

#include <tbb/global_control.h>

#include <filesystem>
#include <memory>
#include <string>

#include "bench_data.hpp"
#include "vdbloc/core/filters.hpp"
#include "vdbloc/io/point_cloud_io.hpp"

using namespace vdbloc;

namespace {
using vdbloc::bench::dataFile;
bool haveData(benchmark::State& st, const std::string& f) {
  if (std::filesystem::exists(f)) return true;
  st.SkipWithError(("missing " + f).c_str());
  return false;
}
std::string tmpFile(const char* name) {
  return (std::filesystem::temp_directory_path() / (std::string("vdbloc_bench_") + name)).string();
}
}  // namespace

static void BM_ReadCloud_vdbloc(benchmark::State& st, const char* rel) {
  const std::string f = dataFile(rel);
  if (!haveData(st, f)) return;
  std::size_t n = 0;
  for (auto _ : st) {
    PointCloud c = readPointCloud(f);
    n = c.size();
    benchmark::DoNotOptimize(c.points.data());
  }
  st.SetItemsProcessed(static_cast<std::int64_t>(st.iterations() * n));
}

static void BM_ReadCloud_pcl(benchmark::State& st, const char* rel) {
  const std::string f = dataFile(rel);
  if (!haveData(st, f)) return;
  std::size_t n = 0;
  const bool ply = f.size() > 4 && f.substr(f.size() - 4) == ".ply";
  for (auto _ : st) {
    pcl::PointCloud<pcl::PointXYZI> c;
    const int rc = ply ? pcl::io::loadPLYFile(f, c) : pcl::io::loadPCDFile(f, c);
    if (rc != 0) { st.SkipWithError("PCL failed to read"); return; }
    n = c.size();
    benchmark::DoNotOptimize(c.points.data());
  }
  st.SetItemsProcessed(static_cast<std::int64_t>(st.iterations() * n));
}

BENCHMARK_CAPTURE(BM_ReadCloud_vdbloc, pcd_binary_hdl_map, "hdl_map/map2.pcd")->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_ReadCloud_pcl, pcd_binary_hdl_map, "hdl_map/map2.pcd")->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_ReadCloud_vdbloc, pcd_compressed_room, "room_scans/room_scan1.pcd")->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_ReadCloud_pcl, pcd_compressed_room, "room_scans/room_scan1.pcd")->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_ReadCloud_vdbloc, ply_kitti, "kitti_pair/source.ply")->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_ReadCloud_pcl, ply_kitti, "kitti_pair/source.ply")->Unit(benchmark::kMillisecond);

static void BM_WritePcdCompressed_vdbloc(benchmark::State& st) {
  const std::string f = dataFile("hdl_map/map2.pcd");
  if (!haveData(st, f)) return;
  const PointCloud c = readPointCloud(f);
  WriteOptions w;
  w.encoding = CloudEncoding::BinaryCompressed;
  const std::string out = tmpFile("w_vdbloc.pcd");
  for (auto _ : st) writePointCloud(out, c, w);
  std::filesystem::remove(out);
  st.SetItemsProcessed(static_cast<std::int64_t>(st.iterations() * c.size()));
}
static void BM_WritePcdCompressed_pcl(benchmark::State& st) {
  const std::string f = dataFile("hdl_map/map2.pcd");
  if (!haveData(st, f)) return;
  pcl::PointCloud<pcl::PointXYZI> c;
  pcl::io::loadPCDFile(f, c);
  const std::string out = tmpFile("w_pcl.pcd");
  pcl::PCDWriter wr;
  for (auto _ : st) wr.writeBinaryCompressed(out, c);
  std::filesystem::remove(out);
  st.SetItemsProcessed(static_cast<std::int64_t>(st.iterations() * c.size()));
}
BENCHMARK(BM_WritePcdCompressed_vdbloc)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_WritePcdCompressed_pcl)->Unit(benchmark::kMillisecond);

// Voxel downsampling: (file, leaf in mm).
static void BM_Voxel_vdbloc(benchmark::State& st, const char* rel, int leaf_mm) {
  // range(0) = max TBB threads (0: all).
  std::unique_ptr<tbb::global_control> gc;
  if (st.range(0) > 0)
    gc = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism, st.range(0));
  const std::string f = dataFile(rel);
  if (!haveData(st, f)) return;
  const PointCloud c = readPointCloud(f);
  std::size_t n = 0;
  for (auto _ : st) {
    PointCloud d = voxelDownsample(c, leaf_mm * 1e-3);
    n = d.size();
    benchmark::DoNotOptimize(d.points.data());
  }
  st.counters["points_out"] = static_cast<double>(n);
  st.SetItemsProcessed(static_cast<std::int64_t>(st.iterations() * c.size()));
}
static void BM_Voxel_pcl(benchmark::State& st, const char* rel, int leaf_mm) {
  const std::string f = dataFile(rel);
  if (!haveData(st, f)) return;
  pcl::PointCloud<pcl::PointXYZI>::Ptr c(new pcl::PointCloud<pcl::PointXYZI>);
  const bool ply = f.size() > 4 && f.substr(f.size() - 4) == ".ply";
  if ((ply ? pcl::io::loadPLYFile(f, *c) : pcl::io::loadPCDFile(f, *c)) != 0) {
    st.SkipWithError("PCL failed to read");
    return;
  }
  const float l = static_cast<float>(leaf_mm * 1e-3);
  std::size_t n = 0;
  for (auto _ : st) {
    pcl::VoxelGrid<pcl::PointXYZI> vg;
    vg.setInputCloud(c);
    vg.setLeafSize(l, l, l);
    pcl::PointCloud<pcl::PointXYZI> d;
    vg.filter(d);
    n = d.size();
    benchmark::DoNotOptimize(d.points.data());
  }
  st.counters["points_out"] = static_cast<double>(n);
  st.SetItemsProcessed(static_cast<std::int64_t>(st.iterations() * c->size()));
}
BENCHMARK_CAPTURE(BM_Voxel_vdbloc, kitti_250mm, "kitti_pair/source.ply", 250)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Voxel_pcl, kitti_250mm, "kitti_pair/source.ply", 250)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Voxel_vdbloc, hdl_map_100mm, "hdl_map/map2.pcd", 100)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Voxel_pcl, hdl_map_100mm, "hdl_map/map2.pcd", 100)->Unit(benchmark::kMillisecond)->UseRealTime();
// scan_089 holds strays at -451 m: PCL's index overflows at 5 cm and it returns the input.
BENCHMARK_CAPTURE(BM_Voxel_vdbloc, balm089_50mm, "balm_seq/scan_089.pcd", 50)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Voxel_pcl, balm089_50mm, "balm_seq/scan_089.pcd", 50)->Unit(benchmark::kMillisecond)->UseRealTime();
