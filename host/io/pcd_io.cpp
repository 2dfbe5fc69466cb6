// PCD reader/writer (ascii, binary, binary_compressed). The header is parsed and validated here;
// LZF (de)compression is PCL's (pcl/io/lzf.h), whose decoder checks every back-reference and
// output bound, and is only called after the compressed/uncompressed sizes were checked against
// the header and the file size. See docs/io.md for why the rest is not pcl::PCDReader.
#include <pcl/io/lzf.h>

#include <cstring>
#include <limits>

#include "cloud_decode.hpp"
#include "cloud_formats.hpp"

namespace vdbloc::io_detail {
namespace {

enum class PcdData { Ascii, Binary, Compressed };

struct PcdHeader {
  std::vector<CloudFieldInfo> fields;
  std::uint64_t width = 0, height = 1, points = 0;
  PcdData data = PcdData::Binary;
  std::size_t data_offset = 0;
  std::size_t record_bytes = 0;        // bytes per point
  std::vector<std::size_t> offsets;    // byte offset of each field in a record
  std::string version;
};

std::uint64_t parseCount(const std::string& path, std::size_t line, std::string_view key, std::string_view tok) {
  std::uint64_t v = 0;
  if (!parseU64(tok, v))
    throw IoError(path, "header line " + std::to_string(line) + ": " + std::string(key) + " '" + std::string(tok) +
                            "' is not a non-negative integer");
  return v;
}

PcdHeader parseHeader(const std::string& path, const std::string& bytes) {
  PcdHeader h;
  LineReader lr{bytes};
  std::string_view line;
  bool have_fields = false, have_size = false, have_type = false, have_count = false, have_width = false,
       have_height = false, have_points = false, have_data = false;
  std::vector<std::string_view> sizes, types, counts;
  constexpr std::size_t kMaxHeader = 1 << 20;
  while (lr.next(line)) {
    if (lr.pos > kMaxHeader + 1 && !have_data)
      throw IoError(path, "no DATA line in the first 1 MiB: not a PCD file or a corrupt header");
    const std::string_view t = trim(line);
    if (t.empty() || t.front() == '#') continue;
    const auto tok = splitWs(t);
    const std::string key = lower(std::string(tok[0]));
    const std::size_t ln = lr.line_no;
    const std::vector<std::string_view> args(tok.begin() + 1, tok.end());
    auto one = [&]() -> std::string_view {
      if (args.size() != 1)
        throw IoError(path, "header line " + std::to_string(ln) + ": " + key + " needs exactly one value");
      return args[0];
    };
    if (key == "version") {
      h.version = args.empty() ? "" : std::string(args[0]);
    } else if (key == "fields" || key == "columns") {
      if (args.empty()) throw IoError(path, "header line " + std::to_string(ln) + ": FIELDS is empty");
      for (auto a : args) h.fields.push_back({std::string(a), 'F', 4, 1});
      have_fields = true;
    } else if (key == "size") { sizes = args; have_size = true;
    } else if (key == "type") { types = args; have_type = true;
    } else if (key == "count") { counts = args; have_count = true;
    } else if (key == "width") { h.width = parseCount(path, ln, "WIDTH", one()); have_width = true;
    } else if (key == "height") { h.height = parseCount(path, ln, "HEIGHT", one()); have_height = true;
    } else if (key == "points") { h.points = parseCount(path, ln, "POINTS", one()); have_points = true;
    } else if (key == "viewpoint") {
      if (args.size() != 7) throw IoError(path, "header line " + std::to_string(ln) + ": VIEWPOINT needs 7 numbers");
      for (auto a : args) { double d; if (!parseFloat(a, d)) throw IoError(path, "header line " + std::to_string(ln) + ": bad VIEWPOINT value '" + std::string(a) + "'"); }
    } else if (key == "data") {
      const std::string d = lower(std::string(one()));
      if (d == "ascii") h.data = PcdData::Ascii;
      else if (d == "binary") h.data = PcdData::Binary;
      else if (d == "binary_compressed") h.data = PcdData::Compressed;
      else throw IoError(path, "header line " + std::to_string(ln) + ": unknown DATA encoding '" + d + "'");
      have_data = true;
      h.data_offset = std::min(lr.pos, bytes.size());
      break;
    } else {
      std::string shown(tok[0].substr(0, 32));
      for (char& c : shown) if (static_cast<unsigned char>(c) < 32 || static_cast<unsigned char>(c) > 126) c = '?';
      throw IoError(path, "header line " + std::to_string(ln) + ": unknown keyword '" + shown +
                              "' (not a PCD file, or a corrupt header)");
    }
  }
  if (!have_data) throw IoError(path, "no DATA line: truncated or not a PCD file");
  if (!have_fields) throw IoError(path, "header has no FIELDS line");
  if (!have_size) throw IoError(path, "header has no SIZE line");
  if (!have_type) throw IoError(path, "header has no TYPE line");
  if (!have_width) throw IoError(path, "header has no WIDTH line");
  const std::size_t nf = h.fields.size();
  auto checkLen = [&](const std::vector<std::string_view>& v, const char* what) {
    if (v.size() != nf)
      throw IoError(path, std::string("header: ") + what + " has " + std::to_string(v.size()) + " entries for " +
                              std::to_string(nf) + " FIELDS");
  };
  checkLen(sizes, "SIZE");
  checkLen(types, "TYPE");
  if (have_count) checkLen(counts, "COUNT");
  std::size_t off = 0;
  for (std::size_t f = 0; f < nf; ++f) {
    auto& fi = h.fields[f];
    std::uint64_t s = 0, c = 1;
    if (!parseU64(sizes[f], s) || s > 8)
      throw IoError(path, "header: SIZE '" + std::string(sizes[f]) + "' of field '" + fi.name + "' is invalid");
    if (types[f].size() != 1)
      throw IoError(path, "header: TYPE '" + std::string(types[f]) + "' of field '" + fi.name + "' is invalid");
    fi.type = static_cast<char>(std::toupper(static_cast<unsigned char>(types[f][0])));
    fi.size = static_cast<int>(s);
    if (!validTypeSize(fi.type, fi.size))
      throw IoError(path, "header: field '" + fi.name + "' has TYPE " + std::string(1, fi.type) + " with SIZE " +
                              std::to_string(s) + " (valid: F 4/8, I/U 1/2/4/8)");
    if (have_count && (!parseU64(counts[f], c) || c == 0 || c > (1u << 20)))
      throw IoError(path, "header: COUNT '" + std::string(counts[f]) + "' of field '" + fi.name + "' is invalid");
    fi.count = static_cast<int>(c);
    h.offsets.push_back(off);
    off += s * c;
  }
  h.record_bytes = off;
  if (!have_height) h.height = 1;
  if (h.height != 0 && h.width > std::numeric_limits<std::uint64_t>::max() / h.height)
    throw IoError(path, "header: WIDTH * HEIGHT overflows");
  const std::uint64_t wh = h.width * h.height;
  if (!have_points) h.points = wh;
  if (h.points != wh)
    throw IoError(path, "header: POINTS " + std::to_string(h.points) + " != WIDTH * HEIGHT = " +
                            std::to_string(h.width) + " * " + std::to_string(h.height));
  if (h.record_bytes != 0 && h.points > (std::uint64_t(1) << 40) / h.record_bytes)
    throw IoError(path, "header: POINTS " + std::to_string(h.points) + " is implausibly large");
  return h;
}

void fillInfo(const PcdHeader& h, const std::string& bytes, CloudFileInfo& info) {
  info.format = CloudFormat::Pcd;
  info.encoding = h.data == PcdData::Ascii ? CloudEncoding::Ascii
                  : h.data == PcdData::Binary ? CloudEncoding::Binary : CloudEncoding::BinaryCompressed;
  info.fields = h.fields;
  info.width = h.width;
  info.height = h.height;
  info.points_in_file = h.points;
  info.version = h.version;
  info.file_bytes = bytes.size();
}

// Decodes binary records: AoS (binary) or SoA (binary_compressed, field-major).
void decodeBinary(PointCloud& c, const PcdHeader& h, const Roles& r, const unsigned char* data, bool soa, bool attrs) {
  const std::size_t n = h.points;
  for (int role = 0; role < kNumRoles; ++role) {
    if (!r.has(role) || (!attrs && role > kZ)) continue;
    const auto& f = h.fields[r.idx[role]];
    const std::size_t elem = static_cast<std::size_t>(f.size) * f.count;
    const unsigned char* base = soa ? data + n * h.offsets[r.idx[role]] : data + h.offsets[r.idx[role]];
    const std::size_t step = soa ? elem : h.record_bytes;
    if (f.type == 'F' && f.size == 4 && role <= kZ) {
      for (std::size_t i = 0; i < n; ++i) {
        float v;
        std::memcpy(&v, base + i * step, 4);
        c.points[i][role] = v;
      }
    } else if (f.type == 'F' && f.size == 4 && role == kIntensity) {
      for (std::size_t i = 0; i < n; ++i) std::memcpy(&c.intensity[i], base + i * step, 4);
    } else {
      for (std::size_t i = 0; i < n; ++i) setRole(c, role, i, readScalar(base + i * step, f.type, f.size, false), r.time_ns);
    }
  }
}

}  // namespace

PointCloud readPcd(const std::string& path, const std::string& bytes, const ReadOptions& o, CloudFileInfo& info,
                   bool header_only) {
  const PcdHeader h = parseHeader(path, bytes);
  fillInfo(h, bytes, info);
  const Roles r = mapRoles(path, h.fields);
  const std::size_t n = h.points;
  const std::size_t avail = bytes.size() - h.data_offset;
  const auto* data = reinterpret_cast<const unsigned char*>(bytes.data()) + h.data_offset;
  const std::uint64_t expected = static_cast<std::uint64_t>(n) * h.record_bytes;
  PointCloud c;
  if (h.data == PcdData::Binary) {
    if (avail < expected)
      throw IoError(path, "truncated: binary data has " + std::to_string(avail) + " bytes, the header's " +
                              std::to_string(n) + " points of " + std::to_string(h.record_bytes) + " bytes need " +
                              std::to_string(expected));
    if (avail > expected)
      throw IoError(path, std::to_string(avail - expected) + " bytes after the data of the header's " +
                              std::to_string(n) + " points (wrong WIDTH/HEIGHT/POINTS in the header?)");
    if (header_only) return c;
    allocate(c, n, r, o.read_attributes);
    decodeBinary(c, h, r, data, false, o.read_attributes);
  } else if (h.data == PcdData::Compressed) {
    if (avail < 8) throw IoError(path, "truncated: binary_compressed data lacks its 8-byte size header");
    std::uint32_t csize = 0, usize = 0;
    std::memcpy(&csize, data, 4);
    std::memcpy(&usize, data + 4, 4);
    if (usize != expected)
      throw IoError(path, "binary_compressed: uncompressed size " + std::to_string(usize) + " != " +
                              std::to_string(expected) + " bytes for the header's " + std::to_string(n) +
                              " points of " + std::to_string(h.record_bytes) + " bytes (wrong header counts?)");
    if (csize > avail - 8)
      throw IoError(path, "truncated: binary_compressed data declares " + std::to_string(csize) +
                              " compressed bytes, the file holds " + std::to_string(avail - 8));
    if (expected > 0 && csize == 0) throw IoError(path, "binary_compressed: compressed size is 0 for a non-empty cloud");
    // LZF expands at most 264 bytes per 3-byte back-reference: a larger claim is corrupt (and
    // would allocate gigabytes from a small file).
    if (expected > 100ull * csize + 64)
      throw IoError(path, "binary_compressed: " + std::to_string(csize) + " compressed bytes cannot hold " +
                              std::to_string(expected) + " bytes (LZF ratio is at most ~88:1): corrupt header");
    if (header_only) return c;
    std::vector<unsigned char> raw(static_cast<std::size_t>(expected));
    if (expected > 0) {
      const unsigned int got = pcl::lzfDecompress(data + 8, csize, raw.data(), static_cast<unsigned int>(expected));
      if (got != expected)
        throw IoError(path, "binary_compressed: LZF data is corrupt (decoded " + std::to_string(got) + " of " +
                                std::to_string(expected) + " bytes)");
    }
    allocate(c, n, r, o.read_attributes);
    decodeBinary(c, h, r, raw.data(), true, o.read_attributes);
  } else {
    // ASCII: one point per non-empty line, COUNT-summed values per line.
    std::size_t per_line = 0;
    std::vector<int> col_role;
    for (std::size_t f = 0; f < h.fields.size(); ++f) {
      for (int k = 0; k < h.fields[f].count; ++k) {
        int role = -1;
        for (int q = 0; q < kNumRoles; ++q)
          if (r.idx[q] == static_cast<int>(f) && k == 0) role = q;
        if (!o.read_attributes && role > kZ) role = -1;
        col_role.push_back(role);
        ++per_line;
      }
    }
    // Each value takes at least 2 characters ("0 "): bound the count before allocating.
    if (per_line > 0 && n > (avail + 1) / (2 * per_line))
      throw IoError(path, "truncated: " + std::to_string(avail) + " bytes of ascii data cannot hold the header's " +
                              std::to_string(n) + " points");
    if (!header_only) allocate(c, n, r, o.read_attributes);
    LineReader lr{std::string_view(bytes).substr(h.data_offset)};
    std::string_view line;
    std::size_t i = 0;
    std::vector<std::string_view> tok;
    while (lr.next(line)) {
      const auto t = trim(line);
      if (t.empty()) continue;
      if (i >= n)
        throw IoError(path, "more data lines than the header's " + std::to_string(n) +
                                " points (wrong WIDTH/HEIGHT/POINTS in the header?)");
      tok = splitWs(t);
      if (tok.size() != per_line)
        throw IoError(path, "data line for point " + std::to_string(i) + " has " + std::to_string(tok.size()) +
                                " values, the header declares " + std::to_string(per_line) +
                                (i + 1 == n || lr.pos >= lr.buf.size() ? " (truncated?)" : ""));
      if (!header_only) {
        for (std::size_t k = 0; k < per_line; ++k) {
          double v;
          if (!parseFloat(tok[k], v))
            throw IoError(path, "data line for point " + std::to_string(i) + ": '" + std::string(tok[k].substr(0, 32)) +
                                    "' is not a number");
          if (col_role[k] >= 0) setRole(c, col_role[k], i, v, r.time_ns);
        }
      }
      ++i;
    }
    if (i < n)
      throw IoError(path, "truncated: " + std::to_string(i) + " data lines for the header's " + std::to_string(n) +
                              " points");
    if (header_only) return c;
  }
  if (!header_only) finishCloud(path, c, o, info);
  return c;
}

std::string encodePcd(const std::string& path, const PointCloud& c, const WriteOptions& o) {
  const bool attrs = o.write_attributes;
  struct F { const char* name; char type; int size; };
  std::vector<F> fields{{"x", 'F', 4}, {"y", 'F', 4}, {"z", 'F', 4}};
  if (attrs && c.hasIntensity()) fields.push_back({"intensity", 'F', 4});
  if (attrs && c.hasNormals()) {
    fields.push_back({"normal_x", 'F', 4});
    fields.push_back({"normal_y", 'F', 4});
    fields.push_back({"normal_z", 'F', 4});
  }
  if (attrs && c.hasTimeOffset()) fields.push_back({"time", 'F', 4});
  if (attrs && c.hasRing()) fields.push_back({"ring", 'U', 2});
  // Values of field f of point i.
  auto value = [&](std::size_t f, std::size_t i) -> float {
    const std::string n = fields[f].name;
    if (f < 3) return c.points[i][static_cast<int>(f)];
    if (n == "intensity") return c.intensity[i];
    if (n == "normal_x") return c.normals[i].x();
    if (n == "normal_y") return c.normals[i].y();
    if (n == "normal_z") return c.normals[i].z();
    if (n == "time") return c.time_offset[i];
    return 0.f;
  };
  CloudEncoding enc = o.encoding == CloudEncoding::Default ? CloudEncoding::Binary : o.encoding;
  if (enc == CloudEncoding::BinaryBigEndian) throw IoError(path, "PCD has no big-endian encoding");
  const std::size_t n = c.size();
  std::string out = "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS";
  for (auto& f : fields) { out += ' '; out += f.name; }
  out += "\nSIZE";
  for (auto& f : fields) out += ' ' + std::to_string(f.size);
  out += "\nTYPE";
  for (auto& f : fields) { out += ' '; out += f.type; }
  out += "\nCOUNT";
  for (std::size_t k = 0; k < fields.size(); ++k) out += " 1";
  out += "\nWIDTH " + std::to_string(n) + "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " + std::to_string(n) + "\nDATA ";
  out += enc == CloudEncoding::Ascii ? "ascii\n" : enc == CloudEncoding::Binary ? "binary\n" : "binary_compressed\n";
  std::size_t rec = 0;
  std::vector<std::size_t> offs;
  for (auto& f : fields) { offs.push_back(rec); rec += static_cast<std::size_t>(f.size); }
  if (enc == CloudEncoding::Ascii) {
    out.reserve(out.size() + n * fields.size() * 12);
    for (std::size_t i = 0; i < n; ++i) {
      for (std::size_t f = 0; f < fields.size(); ++f) {
        if (f) out += ' ';
        if (fields[f].type == 'U') out += std::to_string(c.ring[i]);
        else appendNumber(out, value(f, i));
      }
      out += '\n';
    }
    return out;
  }
  const bool soa = enc == CloudEncoding::BinaryCompressed;
  std::vector<unsigned char> raw(n * rec);
  for (std::size_t f = 0; f < fields.size(); ++f) {
    unsigned char* base = soa ? raw.data() + n * offs[f] : raw.data() + offs[f];
    const std::size_t step = soa ? static_cast<std::size_t>(fields[f].size) : rec;
    for (std::size_t i = 0; i < n; ++i) {
      if (fields[f].type == 'U') std::memcpy(base + i * step, &c.ring[i], 2);
      else { const float v = value(f, i); std::memcpy(base + i * step, &v, 4); }
    }
  }
  if (!soa) {
    out.append(reinterpret_cast<const char*>(raw.data()), raw.size());
    return out;
  }
  if (raw.size() > std::numeric_limits<std::uint32_t>::max() / 2)
    throw IoError(path, "cloud too large for PCD binary_compressed (32-bit sizes); use binary");
  std::vector<unsigned char> comp(raw.size() + raw.size() / 16 + 64);
  std::uint32_t csize = 0;
  if (!raw.empty()) {
    csize = pcl::lzfCompress(raw.data(), static_cast<unsigned int>(raw.size()), comp.data(),
                             static_cast<unsigned int>(comp.size()));
    if (csize == 0) throw IoError(path, "LZF compression failed");
  }
  const std::uint32_t usize = static_cast<std::uint32_t>(raw.size());
  out.append(reinterpret_cast<const char*>(&csize), 4);
  out.append(reinterpret_cast<const char*>(&usize), 4);
  out.append(reinterpret_cast<const char*>(comp.data()), csize);
  return out;
}

}  // namespace vdbloc::io_detail
