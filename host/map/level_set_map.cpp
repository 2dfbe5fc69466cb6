// LevelSetMap: accessors, sampling, radius crop, and the map file (.nvdb container) with validation.
//
// File layout (little-endian), format version 1:
//   0  char[8]  magic "VDBLMAP\0"
//   8  u32      format version
//  12  u32      header JSON bytes (H)
//  16  u64      float grid bytes (G)
//  24  u64      index grid bytes (I)
//  32  u64      point count (N)
//  40  H bytes  JSON metadata (LevelSetMapInfo fields)
//      G bytes  NanoVDB FloatGrid (phi), I bytes NanoVDB Int32Grid (nearest point)
//      N * 16   points (x,y,z,1) float, N * 16 normals, N * 4 surfel radii
//  end u32      CRC-32 (zlib) of every byte before it
#include <tbb/parallel_for.h>
#include <zlib.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <type_traits>
#include <nlohmann/json.hpp>
#include <unistd.h>

#include "map/level_set_map_impl.hpp"
#include "io/io_util.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/io/atomic_file.hpp"
#include "vdbloc/map/kernels/level_set_math.hpp"

namespace vdbloc {

namespace {
constexpr char kMagic[8] = {'V', 'D', 'B', 'L', 'M', 'A', 'P', '\0'};
constexpr std::uint32_t kFormatVersion = 1;
constexpr std::size_t kFixedHeader = 40;

const LevelSetMapInfo& emptyInfo() {
  static const LevelSetMapInfo i{};
  return i;
}
const PointCloud& emptyCloud() {
  static const PointCloud c{};
  return c;
}
const std::vector<float>& emptyRadii() {
  static const std::vector<float> r;
  return r;
}

nlohmann::json infoToJson(const LevelSetMapInfo& i) {
  auto v3 = [](const Eigen::Vector3d& v) { return nlohmann::json::array({v.x(), v.y(), v.z()}); };
  return {{"format_version", i.format_version}, {"source", i.source}, {"created_utc", i.created_utc},
          {"voxel_m", i.voxel_m}, {"half_thickness_m", i.half_thickness_m}, {"band_m", i.band_m},
          {"surfel_radius_m", i.surfel_radius_m}, {"median_surfel_radius_m", i.median_surfel_radius_m},
          {"normal_neighbors", i.normal_neighbors}, {"point_count", i.point_count},
          {"active_voxels", i.active_voxels}, {"grid_bytes", i.grid_bytes}, {"index_grid_bytes", i.index_grid_bytes},
          {"points_min", v3(i.points_min)}, {"points_max", v3(i.points_max)}, {"grid_min", v3(i.grid_min)},
          {"grid_max", v3(i.grid_max)}, {"build_ms", i.build_ms}};
}

LevelSetMapInfo infoFromJson(const nlohmann::json& j) {
  LevelSetMapInfo i;
  auto v3 = [](const nlohmann::json& a) { return Eigen::Vector3d(a.at(0).get<double>(), a.at(1).get<double>(), a.at(2).get<double>()); };
  i.format_version = j.at("format_version").get<int>();
  i.source = j.at("source").get<std::string>();
  i.created_utc = j.at("created_utc").get<std::string>();
  i.voxel_m = j.at("voxel_m").get<double>();
  i.half_thickness_m = j.at("half_thickness_m").get<double>();
  i.band_m = j.at("band_m").get<double>();
  i.surfel_radius_m = j.at("surfel_radius_m").get<double>();
  i.median_surfel_radius_m = j.at("median_surfel_radius_m").get<double>();
  i.normal_neighbors = j.at("normal_neighbors").get<int>();
  i.point_count = j.at("point_count").get<std::uint64_t>();
  i.active_voxels = j.at("active_voxels").get<std::uint64_t>();
  i.grid_bytes = j.at("grid_bytes").get<std::uint64_t>();
  i.index_grid_bytes = j.at("index_grid_bytes").get<std::uint64_t>();
  i.points_min = v3(j.at("points_min"));
  i.points_max = v3(j.at("points_max"));
  i.grid_min = v3(j.at("grid_min"));
  i.grid_max = v3(j.at("grid_max"));
  i.build_ms = j.at("build_ms").get<double>();
  return i;
}

template <typename T>
void put(std::string& out, const T& v) {
  out.append(reinterpret_cast<const char*>(&v), sizeof(T));
}
template <typename T>
T get(const std::vector<char>& in, std::size_t off) {
  T v;
  std::memcpy(&v, in.data() + off, sizeof(T));
  return v;
}

std::uint32_t crc(const char* data, std::size_t n) {
  uLong c = crc32(0L, Z_NULL, 0);
  while (n > 0) {
    const uInt m = uInt(std::min<std::size_t>(n, 1u << 30));
    c = crc32(c, reinterpret_cast<const Bytef*>(data), m);
    data += m;
    n -= m;
  }
  return std::uint32_t(c);
}

/// Checks a NanoVDB buffer of the expected type; returns the problem or "".
template <typename BuildT>
std::string checkGrid(const nanovdb::GridHandle<nanovdb::HostBuffer>& h, std::size_t bytes, const char* what, double voxel) {
  const auto* meta = h.gridMetaData();
  if (bytes < sizeof(nanovdb::GridData) || !meta || !meta->isValid())
    return std::string(what) + ": not a NanoVDB grid (bad magic)";
  // One grid per section: a corrupt count or index made GridHandle::grid() walk past the buffer,
  // and toStr() indexes a table with the type.
  const auto* gd = reinterpret_cast<const nanovdb::GridData*>(h.data());
  if (gd->mGridCount != 1 || gd->mGridIndex != 0 || gd->mGridSize != bytes)
    return std::string(what) + ": corrupt NanoVDB grid header (grid count, index or size)";
  if (!(meta->gridType() < nanovdb::GridType::End)) return std::string(what) + ": corrupt NanoVDB grid type";
  const auto* g = h.template grid<BuildT>();
  if (!g) return std::string(what) + ": unexpected NanoVDB grid type " + nanovdb::toStr(meta->gridType());
  if (g->gridSize() != bytes) return std::string(what) + ": NanoVDB grid size " + std::to_string(g->gridSize()) +
                                     " does not match its section (" + std::to_string(bytes) + " bytes)";
  const auto vs = g->voxelSize();
  if (std::abs(vs[0] - vs[1]) + std::abs(vs[0] - vs[2]) > 1e-12 || std::abs(vs[0] - voxel) > 1e-9 * std::max(1.0, voxel))
    return std::string(what) + ": voxel size differs from the metadata";
  const nanovdb::Vec3d o = g->indexToWorld(nanovdb::Vec3d(0.0));
  if (std::abs(o[0]) + std::abs(o[1]) + std::abs(o[2]) > 1e-9) return std::string(what) + ": grid origin is not at 0";
  return "";
}

/// Every link in the tree stays inside the grid's buffer: the node arrays the tree header announces,
/// the root's tile table, and each child link, which must point at a node of the next level's
/// array. The file checksum catches accidental damage; this catches a file whose checksum was
/// recomputed over a corrupt grid, which the raycast's node-array walks would read out of bounds.
/// Addresses are compared as integers: no pointer is formed from an unchecked offset.
template <typename BuildT>
std::string checkGridLinks(const nanovdb::NanoGrid<BuildT>& g, std::size_t bytes, const char* what) {
  using TreeT = nanovdb::NanoTree<BuildT>;
  using RootT = nanovdb::NanoRoot<BuildT>;
  using UpperT = nanovdb::NanoUpper<BuildT>;
  using LowerT = nanovdb::NanoLower<BuildT>;
  using LeafT = nanovdb::NanoLeaf<BuildT>;
  using Tile = typename RootT::DataType::Tile;
  const std::uintptr_t base = reinterpret_cast<std::uintptr_t>(&g), end = base + bytes;
  auto inside = [&](std::uintptr_t p, std::uint64_t n) { return p >= base && p <= end && n <= end - p; };
  const std::string bad = std::string(what) + ": corrupt NanoVDB tree (";
  const std::uintptr_t tree = reinterpret_cast<std::uintptr_t>(&g.tree());
  if (!inside(tree, sizeof(TreeT))) return bad + "tree outside the grid)";
  const auto& td = *reinterpret_cast<const typename TreeT::DataType*>(tree);
  struct Arr {
    std::uintptr_t first;
    std::uint64_t count, size;
    bool holds(std::uintptr_t p) const { return p >= first && p - first < count * size && (p - first) % size == 0; }
  };
  const Arr arr[3] = {{tree + td.mNodeOffset[0], td.mNodeCount[0], sizeof(LeafT)},
                      {tree + td.mNodeOffset[1], td.mNodeCount[1], sizeof(LowerT)},
                      {tree + td.mNodeOffset[2], td.mNodeCount[2], sizeof(UpperT)}};
  for (int l = 0; l < 3; ++l)
    if (arr[l].count > 0 && (arr[l].count > bytes / arr[l].size || !inside(arr[l].first, arr[l].count * arr[l].size)))
      return bad + "level-" + std::to_string(l) + " node array outside the grid)";
  const std::uintptr_t root = tree + td.mNodeOffset[3];
  if (!inside(root, sizeof(RootT))) return bad + "root outside the grid)";
  const auto& rd = *reinterpret_cast<const typename RootT::DataType*>(root);
  if (rd.mTableSize > bytes / sizeof(Tile) || !inside(root, sizeof(RootT) + std::uint64_t(rd.mTableSize) * sizeof(Tile)))
    return bad + "root tile table outside the grid)";
  const auto* tiles = reinterpret_cast<const Tile*>(root + sizeof(RootT));
  for (std::uint32_t i = 0; i < rd.mTableSize; ++i)
    if (tiles[i].child != 0 && !arr[2].holds(root + std::uintptr_t(tiles[i].child))) return bad + "root child link)";
  auto checkChildren = [&](const Arr& nodes, const Arr& children, auto* tag) -> bool {
    using NodeT = std::remove_pointer_t<decltype(tag)>;
    for (std::uint64_t k = 0; k < nodes.count; ++k) {
      const std::uintptr_t node = nodes.first + k * nodes.size;
      const auto& d = *reinterpret_cast<const typename NodeT::DataType*>(node);
      for (auto it = d.mChildMask.beginOn(); it; ++it)
        if (!children.holds(node + std::uintptr_t(d.mTable[*it].child))) return false;
    }
    return true;
  };
  if (!checkChildren(arr[2], arr[1], static_cast<const UpperT*>(nullptr))) return bad + "upper-node child link)";
  if (!checkChildren(arr[1], arr[0], static_cast<const LowerT*>(nullptr))) return bad + "lower-node child link)";
  return "";
}

}  // namespace

LevelSetMap::LevelSetMap() = default;
LevelSetMap::LevelSetMap(std::shared_ptr<const Impl> impl) : impl_(std::move(impl)) {}

LevelSetMap LevelSetMap::build(const PointCloud& map_points, const LevelSetBuildSettings& settings) {
  const auto t0 = std::chrono::steady_clock::now();
  if (map_points.empty()) throw InvalidInput("LevelSetMap::build: the map cloud is empty");
  auto impl = detail::buildImpl(map_points, settings);
  impl->info.format_version = int(kFormatVersion);
  impl->info.build_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return LevelSetMap(std::move(impl));
}

bool LevelSetMap::empty() const noexcept { return !impl_ || !impl_->floatGrid() || impl_->info.active_voxels == 0; }
const LevelSetMapInfo& LevelSetMap::info() const noexcept { return impl_ ? impl_->info : emptyInfo(); }
double LevelSetMap::voxelSize() const noexcept { return info().voxel_m; }
double LevelSetMap::halfThickness() const noexcept { return info().half_thickness_m; }
double LevelSetMap::bandWidth() const noexcept { return info().band_m; }
const void* LevelSetMap::gridData() const noexcept { return impl_ ? impl_->grid.data() : nullptr; }
std::size_t LevelSetMap::gridBytes() const noexcept { return impl_ ? impl_->grid.size() : 0; }
const void* LevelSetMap::indexGridData() const noexcept { return impl_ ? impl_->index_grid.data() : nullptr; }
std::size_t LevelSetMap::indexGridBytes() const noexcept { return impl_ ? impl_->index_grid.size() : 0; }
const PointCloud& LevelSetMap::points() const noexcept { return impl_ ? impl_->points : emptyCloud(); }
const std::vector<float>& LevelSetMap::surfelRadii() const noexcept { return impl_ ? impl_->radii : emptyRadii(); }

float LevelSetMap::sampleDistance(const Eigen::Vector3f& p, Eigen::Vector3f* gradient) const {
  if (empty() || !p.allFinite()) {
    if (gradient) gradient->setZero();
    return float(bandWidth() + halfThickness());
  }
  const auto* g = impl_->floatGrid();
  auto acc = g->getAccessor();
  const float inv = float(1.0 / voxelSize());
  nanovdb::Vec3f gi;
  const float phi = kern::sampleTrilinear(acc, nanovdb::Vec3f(p.x() * inv, p.y() * inv, p.z() * inv), gradient ? &gi : nullptr);
  if (gradient) *gradient = Eigen::Vector3f(gi[0], gi[1], gi[2]) * inv;
  return phi + float(halfThickness());
}

void LevelSetMap::sampleDistances(const Eigen::Vector4f* p, std::size_t n, float* distance, Eigen::Vector4f* gradient) const {
  if (empty()) {
    for (std::size_t i = 0; i < n; ++i) {
      distance[i] = float(bandWidth() + halfThickness());
      if (gradient) gradient[i].setZero();
    }
    return;
  }
  // As sampleDistance() per point, with one accessor per chunk: neighbouring points (scans come
  // voxel- or ring-ordered) reuse its cached nodes instead of descending from the root each time.
  const auto* grid = impl_->floatGrid();
  const float inv = float(1.0 / voxelSize());
  const float w = float(halfThickness());
  const float far = float(bandWidth() + halfThickness());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1024), [&](const tbb::blocked_range<std::size_t>& r) {
    auto acc = grid->getAccessor();
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      const Eigen::Vector3f q = p[i].head<3>();
      if (!q.allFinite()) {
        distance[i] = far;
        if (gradient) gradient[i].setZero();
        continue;
      }
      nanovdb::Vec3f gi;
      distance[i] = kern::sampleTrilinear(acc, nanovdb::Vec3f(q.x() * inv, q.y() * inv, q.z() * inv), gradient ? &gi : nullptr) + w;
      if (gradient) gradient[i] = Eigen::Vector4f(gi[0] * inv, gi[1] * inv, gi[2] * inv, 0.f);
    }
  });
}

bool LevelSetMap::inBand(const Eigen::Vector3f& p) const {
  if (empty() || !p.allFinite()) return false;
  const float inv = float(1.0 / voxelSize());
  const nanovdb::Coord ijk = nanovdb::RoundDown<nanovdb::Coord>(nanovdb::Vec3f(p.x() * inv + 0.5f, p.y() * inv + 0.5f, p.z() * inv + 0.5f));
  return impl_->floatGrid()->getAccessor().isActive(ijk);
}

std::int64_t LevelSetMap::nearestPoint(const Eigen::Vector3f& p) const {
  if (empty() || !p.allFinite()) return -1;
  const float inv = float(1.0 / voxelSize());
  const nanovdb::Coord ijk = nanovdb::RoundDown<nanovdb::Coord>(nanovdb::Vec3f(p.x() * inv + 0.5f, p.y() * inv + 0.5f, p.z() * inv + 0.5f));
  return impl_->intGrid()->getAccessor().getValue(ijk);
}

std::vector<std::uint32_t> LevelSetMap::radiusCrop(const Eigen::Vector3f& c, float radius_m) const {
  std::vector<std::uint32_t> out;
  if (!impl_ || !c.allFinite() || !(radius_m >= 0.f)) return out;
  const auto& P = impl_->points.points;
  const float r2 = radius_m * radius_m;
  const std::size_t blocks = (P.size() + 8191) / 8192;
  std::vector<std::vector<std::uint32_t>> parts(blocks);
  tbb::parallel_for(std::size_t(0), blocks, [&](std::size_t b) {
    const std::size_t e = std::min(P.size(), (b + 1) * 8192);
    for (std::size_t i = b * 8192; i < e; ++i)
      if ((P[i].head<3>() - c).squaredNorm() <= r2) parts[b].push_back(std::uint32_t(i));
  });
  for (auto& p : parts) out.insert(out.end(), p.begin(), p.end());
  return out;
}

void LevelSetMap::save(const std::string& path) const {
  if (!impl_) throw IoError(path, "cannot save an empty (default-constructed) map");
  const Impl& m = *impl_;
  const std::string js = infoToJson(m.info).dump();
  const std::size_t N = m.points.size();
  std::string out;
  out.reserve(kFixedHeader + js.size() + m.grid.size() + m.index_grid.size() + N * 36 + 4);
  out.append(kMagic, 8);
  put(out, kFormatVersion);
  put(out, std::uint32_t(js.size()));
  put(out, std::uint64_t(m.grid.size()));
  put(out, std::uint64_t(m.index_grid.size()));
  put(out, std::uint64_t(N));
  out += js;
  out.append(reinterpret_cast<const char*>(m.grid.data()), m.grid.size());
  out.append(reinterpret_cast<const char*>(m.index_grid.data()), m.index_grid.size());
  out.append(reinterpret_cast<const char*>(m.points.points.data()), N * 16);
  out.append(reinterpret_cast<const char*>(m.points.normals.data()), N * 16);
  out.append(reinterpret_cast<const char*>(m.radii.data()), N * 4);
  put(out, crc(out.data(), out.size()));

  writeFileAtomic(path, out);
}

LevelSetMap LevelSetMap::load(const std::string& path) {
  // A folder opens like a file here, and its bogus size allocated without bound (std::bad_alloc).
  io_detail::rejectDirectory(path, "a map file");
  std::ifstream f(path, std::ios::binary | std::ios::ate);
  if (!f) throw IoError(path, "cannot open map file");
  const std::streamoff sz = f.tellg();
  if (sz < 0) throw IoError(path, "cannot read map file");
  std::vector<char> in(static_cast<std::size_t>(sz));
  f.seekg(0);
  if (!in.empty() && !f.read(in.data(), sz)) throw IoError(path, "read failed");
  if (in.size() < kFixedHeader + 4) throw IoError(path, "too short for a vdbloc map (" + std::to_string(in.size()) + " bytes)");
  if (std::memcmp(in.data(), kMagic, 8) != 0) {
    if (in.size() >= 8 && get<std::uint64_t>(in, 0) == NANOVDB_MAGIC_NUMBER)
      throw IoError(path, "a plain NanoVDB file, not a vdbloc map (build one with `vdbloc map build`)");
    throw IoError(path, "not a vdbloc map file (bad magic)");
  }
  const auto version = get<std::uint32_t>(in, 8);
  if (version != kFormatVersion)
    throw IoError(path, "unsupported map format version " + std::to_string(version) + " (this build reads " +
                            std::to_string(kFormatVersion) + ")");
  const std::uint64_t H = get<std::uint32_t>(in, 12), G = get<std::uint64_t>(in, 16), I = get<std::uint64_t>(in, 24),
                      N = get<std::uint64_t>(in, 32);
  if (N > (std::uint64_t(1) << 31) || G > (std::uint64_t(1) << 40) || I > (std::uint64_t(1) << 40))
    throw IoError(path, "implausible section sizes (corrupt header)");
  const std::uint64_t expect = kFixedHeader + H + G + I + N * 36 + 4;
  if (expect != in.size())
    throw IoError(path, (in.size() < expect ? "truncated: " : "trailing bytes: ") + std::to_string(in.size()) +
                            " bytes, the header describes " + std::to_string(expect));
  const std::uint32_t stored = get<std::uint32_t>(in, in.size() - 4);
  if (crc(in.data(), in.size() - 4) != stored) throw IoError(path, "checksum mismatch (the file is corrupt)");

  auto impl = std::make_shared<Impl>();
  try {
    impl->info = infoFromJson(nlohmann::json::parse(in.begin() + kFixedHeader, in.begin() + std::ptrdiff_t(kFixedHeader + H)));
  } catch (const std::exception& e) {
    throw IoError(path, std::string("bad metadata: ") + e.what());
  }
  if (impl->info.point_count != N || impl->info.grid_bytes != G || impl->info.index_grid_bytes != I)
    throw IoError(path, "metadata disagrees with the section sizes");
  if (!(impl->info.voxel_m > 0.0)) throw IoError(path, "metadata: voxel_m must be > 0");
  std::size_t off = kFixedHeader + H;
  auto grid = [&](std::uint64_t bytes) {
    nanovdb::HostBuffer b = nanovdb::HostBuffer::create(bytes);
    std::memcpy(b.data(), in.data() + off, bytes);
    off += bytes;
    return nanovdb::GridHandle<nanovdb::HostBuffer>(std::move(b));
  };
  impl->grid = grid(G);
  impl->index_grid = grid(I);
  std::string why = checkGrid<float>(impl->grid, G, "distance grid", impl->info.voxel_m);
  if (why.empty()) why = checkGrid<int32_t>(impl->index_grid, I, "index grid", impl->info.voxel_m);
  if (why.empty()) why = checkGridLinks(*impl->floatGrid(), G, "distance grid");
  if (why.empty()) why = checkGridLinks(*impl->index_grid.grid<int32_t>(), I, "index grid");
  if (why.empty() && impl->floatGrid()->gridClass() != nanovdb::GridClass::LevelSet) why = "distance grid: not a level set";
  if (!why.empty()) throw IoError(path, why);
  PointCloud& P = impl->points;
  P.points.resize(N);
  P.normals.resize(N);
  impl->radii.resize(N);
  std::memcpy(static_cast<void*>(P.points.data()), in.data() + off, N * 16);
  off += N * 16;
  std::memcpy(static_cast<void*>(P.normals.data()), in.data() + off, N * 16);
  off += N * 16;
  std::memcpy(impl->radii.data(), in.data() + off, N * 4);
  P.frame_id = "map";
  detail::fillGridInfo(*impl);
  if (impl->info.active_voxels == 0 && N > 0) throw IoError(path, "distance grid has no active voxels");
  return LevelSetMap(std::move(impl));
}

}  // namespace vdbloc
