// Tri-state occupancy grids (map_server PGM + YAML), exact EDT, likelihood field, grid raycast.
#include "vdbloc/twod/occupancy_grid.hpp"

#include <tbb/parallel_for.h>
#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

#include "io/io_util.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/twod/kernels/amcl_math.hpp"

namespace fs = std::filesystem;

namespace vdbloc::twod {

const char* toString(CellClass c) {
  switch (c) {
    case CellClass::Free: return "free";
    case CellClass::Occupied: return "occupied";
    case CellClass::SemiOccupied: return "semi-occupied";
    default: return "unknown";
  }
}

OccupancyGrid::OccupancyGrid(int width, int height, double resolution_m, double origin_x_m, double origin_y_m,
                             CellClass fill)
    : width_(width), height_(height), resolution_(resolution_m), origin_x_(origin_x_m), origin_y_(origin_y_m) {
  if (width <= 0 || height <= 0) throw InvalidInput("OccupancyGrid: size must be positive");
  if (!(resolution_m > 0.0) || !(resolution_m <= 1e3)) throw InvalidInput("OccupancyGrid: resolution must be in (0, 1000] m");
  if (!(std::abs(origin_x_m) <= 1e9) || !(std::abs(origin_y_m) <= 1e9))
    throw InvalidInput("OccupancyGrid: origin must be finite and within 1e9 m");
  cells_.assign(static_cast<std::size_t>(width) * static_cast<std::size_t>(height), static_cast<std::uint8_t>(fill));
}

void OccupancyGrid::worldToCell(double x, double y, int& ix, int& iy) const noexcept {
  ix = static_cast<int>(std::floor((x - origin_x_) / resolution_));
  iy = static_cast<int>(std::floor((y - origin_y_) / resolution_));
}
void OccupancyGrid::cellToWorld(int ix, int iy, double& x, double& y) const noexcept {
  x = origin_x_ + (ix + 0.5) * resolution_;
  y = origin_y_ + (iy + 0.5) * resolution_;
}
CellClass OccupancyGrid::classAt(double x, double y) const noexcept {
  int ix, iy;
  worldToCell(x, y, ix, iy);
  return atSafe(ix, iy);
}
std::size_t OccupancyGrid::count(CellClass c) const {
  std::size_t n = 0;
  for (auto v : cells_) n += (v == static_cast<std::uint8_t>(c));
  return n;
}

float OccupancyGrid::castRay(double x, double y, double angle, double max_range_m, bool semi_blocks) const noexcept {
  CellClass hit;
  return castRay(x, y, angle, max_range_m, semi_blocks, hit);
}

float OccupancyGrid::castRay(double x, double y, double angle, double max_range_m, bool semi_blocks,
                             CellClass& hit) const noexcept {
  std::uint8_t h = kern::kFree;
  const double r = kern::gridRayMarch<double>(cells_.data(), width_, height_, resolution_, origin_x_, origin_y_, x, y,
                                              angle, max_range_m, semi_blocks, &h);
  hit = static_cast<CellClass>(h);
  return static_cast<float>(r);
}

// ------------------------------------------------------------------------------------------ PGM
namespace {

struct Pgm {
  int w = 0, h = 0, maxval = 0;
  std::vector<int> px;  // row-major, row 0 = top
};

Pgm readPgm(const std::string& path) {
  io_detail::rejectDirectory(path, "a PGM image");
  std::ifstream f(path, std::ios::binary);
  if (!f) throw IoError(path, "cannot open PGM image");
  std::string data((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  std::size_t pos = 0;
  auto skipWsComments = [&] {
    while (pos < data.size()) {
      if (std::isspace(static_cast<unsigned char>(data[pos]))) {
        ++pos;
      } else if (data[pos] == '#') {
        while (pos < data.size() && data[pos] != '\n') ++pos;
      } else {
        break;
      }
    }
  };
  auto readInt = [&](const char* what) {
    skipWsComments();
    if (pos >= data.size() || !std::isdigit(static_cast<unsigned char>(data[pos])))
      throw IoError(path, std::string("malformed PGM header: expected ") + what);
    long v = 0;
    while (pos < data.size() && std::isdigit(static_cast<unsigned char>(data[pos]))) {
      v = v * 10 + (data[pos++] - '0');
      if (v > 1000000000L) throw IoError(path, std::string("PGM ") + what + " too large");
    }
    return static_cast<int>(v);
  };
  if (data.size() < 2 || data[0] != 'P' || (data[1] != '5' && data[1] != '2'))
    throw IoError(path, "not a PGM image (magic P5 or P2 expected)");
  const bool binary = data[1] == '5';
  pos = 2;
  Pgm p;
  p.w = readInt("width");
  p.h = readInt("height");
  p.maxval = readInt("maxval");
  if (p.w <= 0 || p.h <= 0) throw IoError(path, "PGM size must be positive");
  if (p.maxval <= 0 || p.maxval > 65535) throw IoError(path, "PGM maxval must be in 1..65535");
  if (static_cast<long long>(p.w) * p.h > 400000000LL) throw IoError(path, "PGM too large");
  const std::size_t n = static_cast<std::size_t>(p.w) * static_cast<std::size_t>(p.h);
  p.px.resize(n);
  if (binary) {
    if (pos >= data.size() || !std::isspace(static_cast<unsigned char>(data[pos])))
      throw IoError(path, "malformed PGM header: no whitespace after maxval");
    ++pos;
    const std::size_t bpp = p.maxval > 255 ? 2 : 1;
    if (data.size() - pos < n * bpp)
      throw IoError(path, "truncated PGM: " + std::to_string(data.size() - pos) + " data bytes, expected " +
                              std::to_string(n * bpp));
    const auto* d = reinterpret_cast<const unsigned char*>(data.data() + pos);
    for (std::size_t i = 0; i < n; ++i) p.px[i] = bpp == 1 ? d[i] : (d[2 * i] << 8) | d[2 * i + 1];
  } else {
    for (std::size_t i = 0; i < n; ++i) {
      skipWsComments();
      if (pos >= data.size()) throw IoError(path, "truncated PGM (P2): " + std::to_string(i) + " of " + std::to_string(n) + " pixels");
      p.px[i] = readInt("pixel value");
    }
  }
  for (int v : p.px)
    if (v > p.maxval) throw IoError(path, "PGM pixel value " + std::to_string(v) + " exceeds maxval");
  return p;
}

std::string tmpName(const std::string& path) { return path + ".tmp" + std::to_string(::getpid()); }

void commit(const std::string& tmp, const std::string& path) {
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) {
    fs::remove(tmp, ec);
    throw IoError(path, "rename failed: " + ec.message());
  }
}

void writeFile(const std::string& path, const std::string& bytes) {
  const auto tmp = tmpName(path);
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f) throw IoError(path, "cannot open for writing");
    f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    f.flush();
    if (!f) {
      std::error_code ec;
      fs::remove(tmp, ec);
      throw IoError(path, "write failed");
    }
  }
  commit(tmp, path);
}

double getDouble(const YAML::Node& y, const char* key, const std::string& path) {
  if (!y[key]) throw IoError(path, std::string("missing key '") + key + "'");
  try {
    const double v = y[key].as<double>();
    if (!std::isfinite(v)) throw IoError(path, std::string("key '") + key + "' is not finite");
    return v;
  } catch (const YAML::Exception&) {
    throw IoError(path, std::string("key '") + key + "' is not a number");
  }
}

}  // namespace

OccupancyGrid OccupancyGrid::load(const std::string& yaml_path) {
  YAML::Node y;
  try {
    y = YAML::LoadFile(yaml_path);
  } catch (const YAML::BadFile&) {
    throw IoError(yaml_path, "cannot open map YAML");
  } catch (const std::exception& e) {
    throw IoError(yaml_path, std::string("cannot parse map YAML: ") + e.what());
  }
  if (!y.IsMap()) throw IoError(yaml_path, "map YAML must be a mapping");
  static const char* known[] = {"image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode",
                                "semi_occupied_image", "semi_occupied_band"};
  for (const auto& kv : y) {
    const auto k = kv.first.as<std::string>();
    bool ok = false;
    for (auto* n : known) ok |= (k == n);
    if (!ok) throw IoError(yaml_path, "unknown key '" + k + "'");
  }
  if (!y["image"]) throw IoError(yaml_path, "missing key 'image'");
  const auto image = y["image"].as<std::string>();
  const double res = getDouble(y, "resolution", yaml_path);
  // resolution: 1e30 passed, and the particles sampled on its cells overflowed integer bins.
  if (!(res > 0.0) || !(res <= 1e3)) throw IoError(yaml_path, "resolution must be in (0, 1000] m");
  if (!y["origin"] || !y["origin"].IsSequence() || y["origin"].size() != 3)
    throw IoError(yaml_path, "origin must be a list [x, y, yaw]");
  double org[3];
  for (int i = 0; i < 3; ++i) {
    try {
      org[i] = y["origin"][i].as<double>();
    } catch (const YAML::Exception&) {
      throw IoError(yaml_path, "origin entries must be numbers");
    }
    if (!std::isfinite(org[i])) throw IoError(yaml_path, "origin must be finite");
    if (i < 2 && !(std::abs(org[i]) <= 1e9)) throw IoError(yaml_path, "origin must be within 1e9 m");
  }
  int negate = 0;
  if (y["negate"]) {
    try {
      negate = y["negate"].as<int>();
    } catch (const YAML::Exception&) {
      throw IoError(yaml_path, "negate must be 0 or 1");
    }
    if (negate != 0 && negate != 1) throw IoError(yaml_path, "negate must be 0 or 1");
  }
  const double occ_t = getDouble(y, "occupied_thresh", yaml_path);
  const double free_t = getDouble(y, "free_thresh", yaml_path);
  if (occ_t < 0 || occ_t > 1 || free_t < 0 || free_t > 1) throw IoError(yaml_path, "thresholds must be in [0, 1]");
  if (!(free_t < occ_t)) throw IoError(yaml_path, "free_thresh must be below occupied_thresh");
  if (y["mode"]) {
    const auto m = y["mode"].as<std::string>();
    if (m != "trinary") throw IoError(yaml_path, "mode '" + m + "' not supported (only trinary)");
  }
  bool band = false;
  double band_lo = 0, band_hi = 0;
  if (y["semi_occupied_band"]) {
    const auto b = y["semi_occupied_band"];
    if (!b.IsSequence() || b.size() != 2) throw IoError(yaml_path, "semi_occupied_band must be [lo, hi]");
    band_lo = b[0].as<double>();
    band_hi = b[1].as<double>();
    if (!(band_lo <= band_hi) || band_lo < free_t || band_hi > occ_t)
      throw IoError(yaml_path, "semi_occupied_band must satisfy free_thresh <= lo <= hi <= occupied_thresh");
    band = true;
  }
  const fs::path dir = fs::path(yaml_path).parent_path();
  auto resolve = [&](const std::string& p) { return fs::path(p).is_absolute() ? p : (dir / p).string(); };
  const Pgm pgm = readPgm(resolve(image));
  OccupancyGrid g(pgm.w, pgm.h, res, org[0], org[1], CellClass::Unknown);
  g.origin_yaw_ = org[2];
  for (int r = 0; r < pgm.h; ++r) {
    const int iy = pgm.h - 1 - r;
    for (int c = 0; c < pgm.w; ++c) {
      const int v = pgm.px[static_cast<std::size_t>(r) * pgm.w + c];
      const double p = negate ? static_cast<double>(v) / pgm.maxval : static_cast<double>(pgm.maxval - v) / pgm.maxval;
      CellClass cls = CellClass::Unknown;
      if (p > occ_t) cls = CellClass::Occupied;
      else if (p < free_t) cls = CellClass::Free;
      else if (band && p >= band_lo && p <= band_hi) cls = CellClass::SemiOccupied;
      g.set(c, iy, cls);
    }
  }
  if (y["semi_occupied_image"]) {
    const auto mpath = resolve(y["semi_occupied_image"].as<std::string>());
    const Pgm m = readPgm(mpath);
    if (m.w != pgm.w || m.h != pgm.h)
      throw IoError(mpath, "semi_occupied_image size " + std::to_string(m.w) + "x" + std::to_string(m.h) +
                               " differs from the map image " + std::to_string(pgm.w) + "x" + std::to_string(pgm.h));
    for (int r = 0; r < m.h; ++r)
      for (int c = 0; c < m.w; ++c)
        if (m.px[static_cast<std::size_t>(r) * m.w + c] * 2 > m.maxval) g.set(c, m.h - 1 - r, CellClass::SemiOccupied);
  }
  g.setSource(yaml_path);
  return g;
}

void OccupancyGrid::save(const std::string& yaml_path) const {
  if (cells_.empty()) throw InvalidInput("OccupancyGrid::save: empty grid");
  const fs::path yp(yaml_path);
  const fs::path pgm_path = fs::path(yaml_path).replace_extension(".pgm");
  std::string bytes = "P5\n" + std::to_string(width_) + " " + std::to_string(height_) + "\n255\n";
  const std::size_t hdr = bytes.size();
  bytes.resize(hdr + cells_.size());
  for (int r = 0; r < height_; ++r) {
    const int iy = height_ - 1 - r;
    for (int c = 0; c < width_; ++c) {
      unsigned char v = 205;
      switch (at(c, iy)) {
        case CellClass::Free: v = 254; break;
        case CellClass::Occupied: v = 0; break;
        case CellClass::SemiOccupied: v = 128; break;
        default: v = 205;
      }
      bytes[hdr + static_cast<std::size_t>(r) * width_ + c] = static_cast<char>(v);
    }
  }
  std::ostringstream y;
  y.precision(10);
  y << "image: " << pgm_path.filename().string() << "\n"
    << "resolution: " << resolution_ << "\n"
    << "origin: [" << origin_x_ << ", " << origin_y_ << ", " << origin_yaw_ << "]\n"
    << "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    << "semi_occupied_band: [0.45, 0.55]\n";
  writeFile(pgm_path.string(), bytes);
  writeFile(yaml_path, y.str());
}

// ------------------------------------------------------------------------------------------ EDT
namespace {
// 1D squared distance transform of f (Felzenszwalb & Huttenlocher 2012, Algorithm 1) into d.
// "No seed" is a large finite value (kBig) so the parabola intersections stay finite.
constexpr float kBig = 1e20f;
void edt1d(const float* f, int n, float* d, int* v, float* z) {
  const float inf = std::numeric_limits<float>::infinity();
  int k = 0;
  v[0] = 0;
  z[0] = -inf;
  z[1] = inf;
  for (int q = 1; q < n; ++q) {
    float s;
    while (true) {
      const int p = v[k];
      s = ((f[q] + static_cast<float>(q) * static_cast<float>(q)) - (f[p] + static_cast<float>(p) * static_cast<float>(p))) /
          (2.f * static_cast<float>(q - p));
      if (s <= z[k] && k > 0) {
        --k;
        continue;
      }
      break;
    }
    if (s <= z[k]) {  // k == 0: q's parabola dominates from -inf
      v[0] = q;
      z[1] = inf;
      continue;
    }
    ++k;
    v[k] = q;
    z[k] = s;
    z[k + 1] = inf;
  }
  k = 0;
  for (int q = 0; q < n; ++q) {
    while (z[k + 1] < static_cast<float>(q)) ++k;
    const float dq = static_cast<float>(q - v[k]);
    d[q] = dq * dq + f[v[k]];
  }
}
}  // namespace

std::vector<float> squaredDistanceTransform(const std::vector<std::uint8_t>& seed, int width, int height) {
  if (width <= 0 || height <= 0 || seed.size() != static_cast<std::size_t>(width) * static_cast<std::size_t>(height))
    throw InvalidInput("squaredDistanceTransform: seed size does not match width x height");
  const float inf = std::numeric_limits<float>::infinity();
  std::vector<float> g(seed.size());
  for (std::size_t i = 0; i < seed.size(); ++i) g[i] = seed[i] ? 0.f : kBig;
  // columns
  tbb::parallel_for(0, width, [&](int x) {
    std::vector<float> f(height), d(height), z(height + 1);
    std::vector<int> v(height);
    for (int y = 0; y < height; ++y) f[y] = g[static_cast<std::size_t>(y) * width + x];
    edt1d(f.data(), height, d.data(), v.data(), z.data());
    for (int y = 0; y < height; ++y) g[static_cast<std::size_t>(y) * width + x] = d[y];
  });
  // rows
  tbb::parallel_for(0, height, [&](int y) {
    std::vector<float> f(width), d(width), z(width + 1);
    std::vector<int> v(width);
    float* row = g.data() + static_cast<std::size_t>(y) * width;
    std::copy(row, row + width, f.begin());
    edt1d(f.data(), width, d.data(), v.data(), z.data());
    std::copy(d.begin(), d.end(), row);
  });
  for (auto& v : g)
    if (v >= 0.5f * kBig) v = inf;
  return g;
}

LikelihoodField::LikelihoodField(const OccupancyGrid& map, double max_dist_m)
    : width_(map.width()), height_(map.height()), resolution_(map.resolution()), inv_res_(1.0 / map.resolution()),
      origin_x_(map.originX()), origin_y_(map.originY()), max_dist_(static_cast<float>(max_dist_m)) {
  if (map.cells().empty()) throw InvalidInput("LikelihoodField: empty map");
  if (!(max_dist_m > 0)) throw InvalidInput("LikelihoodField: max distance must be > 0");
  auto build = [&](CellClass c, std::vector<float>& out) {
    std::vector<std::uint8_t> seed(map.cells().size());
    for (std::size_t i = 0; i < seed.size(); ++i) seed[i] = map.cells()[i] == static_cast<std::uint8_t>(c);
    out = squaredDistanceTransform(seed, width_, height_);
    const float r = static_cast<float>(resolution_);
    for (auto& v : out) v = std::min(max_dist_, std::sqrt(v) * r);
  };
  build(CellClass::Occupied, occ_dist_);
  build(CellClass::SemiOccupied, semi_dist_);
}

}  // namespace vdbloc::twod
