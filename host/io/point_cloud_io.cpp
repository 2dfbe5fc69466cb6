// readPointCloud / writePointCloud dispatch, KITTI .bin and text (.csv .xyz .txt) formats.
#include "vdbloc/io/point_cloud_io.hpp"

#include <cstring>

#include "cloud_decode.hpp"
#include "cloud_formats.hpp"
#include "vdbloc/io/atomic_file.hpp"

namespace vdbloc {

const char* toString(CloudFormat f) noexcept {
  switch (f) {
    case CloudFormat::Pcd: return "pcd";
    case CloudFormat::Ply: return "ply";
    case CloudFormat::KittiBin: return "kitti_bin";
    case CloudFormat::Text: return "text";
    default: return "auto";
  }
}

const char* toString(CloudEncoding e) noexcept {
  switch (e) {
    case CloudEncoding::Ascii: return "ascii";
    case CloudEncoding::Binary: return "binary";
    case CloudEncoding::BinaryCompressed: return "binary_compressed";
    case CloudEncoding::BinaryBigEndian: return "binary_big_endian";
    default: return "default";
  }
}

CloudFormat cloudFormatFromPath(const std::string& path) noexcept {
  const std::string e = io_detail::lowerExtension(path);
  if (e == ".pcd") return CloudFormat::Pcd;
  if (e == ".ply") return CloudFormat::Ply;
  if (e == ".bin") return CloudFormat::KittiBin;
  if (e == ".csv" || e == ".xyz" || e == ".txt" || e == ".xyzi") return CloudFormat::Text;
  return CloudFormat::Auto;
}

namespace io_detail {

PointCloud readKittiBin(const std::string& path, const std::string& bytes, const ReadOptions& o, CloudFileInfo& info,
                        bool header_only) {
  info.format = CloudFormat::KittiBin;
  info.encoding = CloudEncoding::Binary;
  info.fields = {{"x", 'F', 4, 1}, {"y", 'F', 4, 1}, {"z", 'F', 4, 1}, {"intensity", 'F', 4, 1}};
  info.file_bytes = bytes.size();
  if (bytes.size() % 16 != 0)
    throw IoError(path, "size " + std::to_string(bytes.size()) +
                            " bytes is not a multiple of 16 (KITTI .bin holds float32 x y z i per point): truncated?");
  const std::size_t n = bytes.size() / 16;
  info.width = info.points_in_file = n;
  PointCloud c;
  if (header_only) return c;
  c.points.resize(n);
  if (o.read_attributes) c.intensity.resize(n);
  const char* p = bytes.data();
  for (std::size_t i = 0; i < n; ++i) {
    float v[4];
    std::memcpy(v, p + 16 * i, 16);
    c.points[i] = Eigen::Vector4f(v[0], v[1], v[2], 1.f);
    if (o.read_attributes) c.intensity[i] = v[3];
  }
  finishCloud(path, c, o, info);
  return c;
}

PointCloud readTextCloud(const std::string& path, const std::string& bytes, const ReadOptions& o, CloudFileInfo& info,
                         bool header_only) {
  info.format = CloudFormat::Text;
  info.encoding = CloudEncoding::Ascii;
  info.file_bytes = bytes.size();
  LineReader lr{bytes};
  std::string_view line;
  // The separator is decided by the first data (or header) line: ',' if it has one, else whitespace.
  int sep = -1;  // -1 undecided, 0 whitespace, 1 comma
  std::vector<int> col_role;
  std::size_t ncols = 0;
  bool have_layout = false;
  Roles r;
  PointCloud c;
  std::vector<std::string_view> tok;
  auto split = [&](std::string_view t) { return sep == 1 ? splitOn(t, ',') : splitWs(t); };
  std::size_t npts = 0;
  while (lr.next(line)) {
    const auto t = trim(line);
    if (t.empty() || t.front() == '#' || (t.size() > 1 && t[0] == '/' && t[1] == '/')) continue;
    if (sep < 0) sep = t.find(',') != std::string_view::npos ? 1 : 0;
    tok = split(t);
    const std::string where = "line " + std::to_string(lr.line_no) + ": ";
    if (!have_layout) {
      bool numeric = true;
      for (auto k : tok) { double d; if (!parseFloat(k, d)) { numeric = false; break; } }
      ncols = tok.size();
      std::vector<CloudFieldInfo> fields;
      if (!numeric) {  // header line naming the columns
        for (auto k : tok) fields.push_back({std::string(k), 'F', 4, 1});
      } else {
        if (ncols != 3 && ncols != 4)
          throw IoError(path, where + std::to_string(ncols) +
                                  " columns and no header line: without a header only 'x y z' or 'x y z intensity' "
                                  "are accepted; add a header naming the columns (x,y,z,intensity,nx,ny,nz,time,ring)");
        fields = {{"x", 'F', 4, 1}, {"y", 'F', 4, 1}, {"z", 'F', 4, 1}};
        if (ncols == 4) fields.push_back({"intensity", 'F', 4, 1});
      }
      r = mapRoles(path, fields);
      r.time_ns = false;
      col_role.assign(ncols, -1);
      for (int q = 0; q < kNumRoles; ++q)
        if (r.has(q) && (o.read_attributes || q <= kZ)) col_role[r.idx[q]] = q;
      info.fields = fields;
      have_layout = true;
      if (!header_only) allocate(c, 0, r, o.read_attributes);
      if (!numeric) continue;
    }
    if (tok.size() != ncols)
      throw IoError(path, where + std::to_string(tok.size()) + " values, expected " + std::to_string(ncols) +
                              (lr.pos >= bytes.size() ? " (truncated?)" : ""));
    if (!header_only) {
      c.points.emplace_back(0.f, 0.f, 0.f, 1.f);
      if (o.read_attributes && r.has(kIntensity)) c.intensity.push_back(0.f);
      if (o.read_attributes && r.hasNormals()) c.normals.emplace_back(Eigen::Vector4f::Zero());
      if (o.read_attributes && r.has(kRing)) c.ring.push_back(0);
      if (o.read_attributes && r.has(kTime)) c.time_offset.push_back(0.f);
    }
    for (std::size_t k = 0; k < ncols; ++k) {
      double v;
      if (!parseFloat(tok[k], v))
        throw IoError(path, where + "'" + std::string(tok[k].substr(0, 32)) + "' is not a number");
      if (!header_only && col_role[k] >= 0) setRole(c, col_role[k], npts, v, false);
    }
    ++npts;
  }
  if (!have_layout) info.fields = {{"x", 'F', 4, 1}, {"y", 'F', 4, 1}, {"z", 'F', 4, 1}};
  info.width = info.points_in_file = npts;
  if (header_only) return c;
  finishCloud(path, c, o, info);
  return c;
}

std::string encodeKittiBin(const std::string&, const PointCloud& c, const WriteOptions& o) {
  std::string out(c.size() * 16, '\0');
  for (std::size_t i = 0; i < c.size(); ++i) {
    const float v[4] = {c.points[i].x(), c.points[i].y(), c.points[i].z(),
                        o.write_attributes && c.hasIntensity() ? c.intensity[i] : 0.f};
    std::memcpy(out.data() + 16 * i, v, 16);
  }
  return out;
}

std::string encodeTextCloud(const std::string&, const PointCloud& c, const WriteOptions& o, bool csv) {
  const bool at = o.write_attributes;
  const bool wi = at && c.hasIntensity(), wn = at && c.hasNormals(), wt = at && c.hasTimeOffset(),
             wr = at && c.hasRing();
  const char s = csv ? ',' : ' ';
  // .csv always has a header; .xyz/.txt only when there is more than x y z [intensity], so that
  // plain files stay plain and every attribute still round-trips.
  std::string out;
  if (csv || wn || wt || wr) {
    std::vector<const char*> names{"x", "y", "z"};
    if (wi) names.push_back("intensity");
    if (wn) { names.push_back("nx"); names.push_back("ny"); names.push_back("nz"); }
    if (wt) names.push_back("time");
    if (wr) names.push_back("ring");
    for (std::size_t k = 0; k < names.size(); ++k) { if (k) out += s; out += names[k]; }
    out += '\n';
  }
  out.reserve(out.size() + c.size() * 48);
  auto put = [&](float v) { out += s; appendNumber(out, v); };
  for (std::size_t i = 0; i < c.size(); ++i) {
    appendNumber(out, c.points[i].x());
    put(c.points[i].y());
    put(c.points[i].z());
    if (wi) put(c.intensity[i]);
    if (wn) { put(c.normals[i].x()); put(c.normals[i].y()); put(c.normals[i].z()); }
    if (wt) put(c.time_offset[i]);
    if (wr) { out += s; out += std::to_string(c.ring[i]); }
    out += '\n';
  }
  return out;
}

namespace {
CloudFormat resolveFormat(const std::string& path, CloudFormat f) {
  if (f != CloudFormat::Auto) return f;
  f = cloudFormatFromPath(path);
  if (f == CloudFormat::Auto)
    throw IoError(path, "unknown point-cloud extension '" + lowerExtension(path) +
                            "' (known: .pcd .ply .bin .csv .xyz .txt)");
  return f;
}

PointCloud readAny(const std::string& path, const ReadOptions& o, CloudFileInfo& info, bool header_only) {
  const CloudFormat f = resolveFormat(path, o.format);
  const std::string bytes = readFileBytes(path);
  switch (f) {
    case CloudFormat::Pcd: return readPcd(path, bytes, o, info, header_only);
    case CloudFormat::Ply: return readPly(path, bytes, o, info, header_only);
    case CloudFormat::KittiBin: return readKittiBin(path, bytes, o, info, header_only);
    default: return readTextCloud(path, bytes, o, info, header_only);
  }
}
}  // namespace
}  // namespace io_detail

PointCloud readPointCloud(const std::string& path, const ReadOptions& options, CloudFileInfo* info) {
  CloudFileInfo local;
  PointCloud c = io_detail::readAny(path, options, local, false);
  if (info) *info = std::move(local);
  return c;
}

CloudFileInfo inspectPointCloud(const std::string& path, CloudFormat format) {
  ReadOptions o;
  o.format = format;
  CloudFileInfo info;
  io_detail::readAny(path, o, info, true);
  return info;
}

void writePointCloud(const std::string& path, const PointCloud& cloud, const WriteOptions& o) {
  const CloudFormat f = io_detail::resolveFormat(path, o.format);
  cloud.validate();
  if (cloud.empty() && !o.allow_empty) throw InvalidInput(path + ": refusing to write an empty point cloud (allow_empty)");
  if (!o.allow_non_finite) {
    const std::size_t bad = cloud.firstNonFinite();
    if (bad < cloud.size())
      throw InvalidInput(path + ": point " + std::to_string(bad) + " is not finite (allow_non_finite to write it)");
  }
  std::string bytes;
  switch (f) {
    case CloudFormat::Pcd: bytes = io_detail::encodePcd(path, cloud, o); break;
    case CloudFormat::Ply: bytes = io_detail::encodePly(path, cloud, o); break;
    case CloudFormat::KittiBin:
      if (o.encoding != CloudEncoding::Default && o.encoding != CloudEncoding::Binary)
        throw IoError(path, std::string("KITTI .bin has no '") + toString(o.encoding) + "' encoding");
      bytes = io_detail::encodeKittiBin(path, cloud, o);
      break;
    default:
      if (o.encoding != CloudEncoding::Default && o.encoding != CloudEncoding::Ascii)
        throw IoError(path, std::string("text clouds have no '") + toString(o.encoding) + "' encoding");
      bytes = io_detail::encodeTextCloud(path, cloud, o, io_detail::lowerExtension(path) == ".csv");
  }
  writeFileAtomic(path, bytes);
}

}  // namespace vdbloc
