#include "vdbloc/mapping/octomap_io.hpp"

#include <cmath>
#include <fstream>
#include <sstream>
#include <vector>

#include "io/io_util.hpp"
#include "vdbloc/core/errors.hpp"

namespace vdbloc {
namespace {

constexpr int kTreeDepth = 16;
constexpr int kTreeMaxVal = 32768;

struct Reader {
  const std::string& path;
  const std::vector<unsigned char>& buf;
  std::size_t pos;
  bool expand;
  double res;
  PointCloud* out;
  OctomapInfo* info;
  std::size_t max_points = 200u * 1000u * 1000u;

  void leaf(int kx, int ky, int kz, int size) {
    ++info->occupied_leaves;
    if (!expand || size == 1) {
      const double h = 0.5 * size;
      out->push_back(Eigen::Vector3f(static_cast<float>((kx + h - kTreeMaxVal) * res),
                                     static_cast<float>((ky + h - kTreeMaxVal) * res),
                                     static_cast<float>((kz + h - kTreeMaxVal) * res)));
      return;
    }
    const std::size_t n = static_cast<std::size_t>(size) * size * size;
    if (out->size() + n > max_points) throw IoError(path, "expanded map would exceed 200 M points");
    for (int z = 0; z < size; ++z)
      for (int y = 0; y < size; ++y)
        for (int x = 0; x < size; ++x)
          out->push_back(Eigen::Vector3f(static_cast<float>((kx + x + 0.5 - kTreeMaxVal) * res),
                                         static_cast<float>((ky + y + 0.5 - kTreeMaxVal) * res),
                                         static_cast<float>((kz + z + 0.5 - kTreeMaxVal) * res)));
  }

  // Node covering keys [k, k + size) per axis, at depth `depth`.
  void node(int kx, int ky, int kz, int size, int depth) {
    if (pos + 2 > buf.size()) throw IoError(path, "truncated OcTree data stream at byte " + std::to_string(pos));
    if (depth >= kTreeDepth) throw IoError(path, "malformed OcTree stream: inner node below depth 16");
    const unsigned bits[2] = {buf[pos], buf[pos + 1]};
    pos += 2;
    ++info->nodes_read;
    int code[8];
    for (int i = 0; i < 8; ++i) {
      const unsigned b = bits[i / 4] >> (2 * (i % 4));
      code[i] = static_cast<int>(b & 3u);
    }
    const int half = size / 2;
    for (int i = 0; i < 8; ++i) {
      const int cx = kx + ((i & 1) ? half : 0), cy = ky + ((i & 2) ? half : 0), cz = kz + ((i & 4) ? half : 0);
      if (code[i] == 1) {
        ++info->free_leaves;
        ++info->nodes_read;
      } else if (code[i] == 2) {
        ++info->nodes_read;
        leaf(cx, cy, cz, half);
      }
    }
    for (int i = 0; i < 8; ++i)
      if (code[i] == 3) {
        const int cx = kx + ((i & 1) ? half : 0), cy = ky + ((i & 2) ? half : 0), cz = kz + ((i & 4) ? half : 0);
        node(cx, cy, cz, half, depth + 1);
      }
  }
};

}  // namespace

PointCloud readOctomapBinary(const std::string& path, bool expand_pruned, OctomapInfo* info_out) {
  io_detail::rejectDirectory(path, "an OctoMap file");
  std::ifstream f(path, std::ios::binary);
  if (!f) throw IoError(path, "cannot open");
  std::string line;
  if (!std::getline(f, line)) throw IoError(path, "empty file");
  if (line.rfind("# Octomap OcTree binary file", 0) != 0)
    throw IoError(path, "not a binary OctoMap (first line must be '# Octomap OcTree binary file')");
  OctomapInfo info;
  std::string id;
  bool have_res = false, have_size = false;
  while (true) {
    if (!std::getline(f, line)) throw IoError(path, "header ended before the 'data' line");
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ls(line);
    std::string key;
    ls >> key;
    if (key == "data") break;
    if (key == "id") {
      ls >> id;
    } else if (key == "size") {
      if (!(ls >> info.header_size)) throw IoError(path, "bad 'size' line: " + line);
      have_size = true;
    } else if (key == "res") {
      if (!(ls >> info.resolution_m) || !(info.resolution_m > 0) || !std::isfinite(info.resolution_m))
        throw IoError(path, "bad 'res' line: " + line);
      have_res = true;
    } else {
      throw IoError(path, "unknown header key '" + key + "'");
    }
  }
  if (id != "OcTree") throw IoError(path, "unsupported tree id '" + id + "' (only OcTree)");
  if (!have_res || !have_size) throw IoError(path, "header lacks 'res' or 'size'");
  std::vector<unsigned char> buf((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  PointCloud cloud;
  cloud.frame_id = "map";
  if (info.header_size > 0) {
    Reader r{path, buf, 0, expand_pruned, info.resolution_m, &cloud, &info};
    r.node(0, 0, 0, 2 * kTreeMaxVal, 0);
    if (info.nodes_read + 1 != info.header_size && info.nodes_read != info.header_size)
      throw IoError(path, "node count " + std::to_string(info.nodes_read) + " differs from header size " +
                              std::to_string(info.header_size));
  }
  if (info_out) *info_out = info;
  return cloud;
}

}  // namespace vdbloc

#include "vdbloc/io/point_cloud_io.hpp"

namespace vdbloc {
PointCloud readMapCloud(const std::string& path) {
  auto ends = [&](const std::string& e) {
    return path.size() >= e.size() &&
           std::equal(e.rbegin(), e.rend(), path.rbegin(), [](char a, char b) { return std::tolower(a) == std::tolower(b); });
  };
  if (ends(".bt")) return readOctomapBinary(path, true);
  ReadOptions o;
  o.non_finite = NonFinitePolicy::Drop;
  o.read_attributes = false;
  return readPointCloud(path, o);
}
}  // namespace vdbloc
