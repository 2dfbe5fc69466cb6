// PLY reader/writer (ascii, binary_little_endian, binary_big_endian), written here rather than
// using pcl::PLYReader: it validates counts against the file size before decoding, handles list
// properties and elements before/after "vertex", and never reads past the buffer.
#include <cstring>
#include <limits>

#include "cloud_decode.hpp"
#include "cloud_formats.hpp"

namespace vdbloc::io_detail {
namespace {

struct PlyProp {
  std::string name;
  char type = 'F';
  int size = 4;
  bool is_list = false;
  char count_type = 'U';
  int count_size = 1;
};
struct PlyElement {
  std::string name;
  std::uint64_t count = 0;
  std::vector<PlyProp> props;
  bool fixed() const {
    for (auto& p : props) if (p.is_list) return false;
    return true;
  }
  std::size_t stride() const {
    std::size_t s = 0;
    for (auto& p : props) s += static_cast<std::size_t>(p.size);
    return s;
  }
};
enum class PlyFormat { Ascii, Le, Be };
struct PlyHeader {
  PlyFormat format = PlyFormat::Ascii;
  std::string version;
  std::vector<PlyElement> elements;
  std::size_t data_offset = 0;
  int vertex = -1;
};

bool plyType(std::string_view t, char& type, int& size) {
  const std::string s = lower(std::string(t));
  if (s == "char" || s == "int8") { type = 'I'; size = 1; }
  else if (s == "uchar" || s == "uint8") { type = 'U'; size = 1; }
  else if (s == "short" || s == "int16") { type = 'I'; size = 2; }
  else if (s == "ushort" || s == "uint16") { type = 'U'; size = 2; }
  else if (s == "int" || s == "int32") { type = 'I'; size = 4; }
  else if (s == "uint" || s == "uint32") { type = 'U'; size = 4; }
  else if (s == "float" || s == "float32") { type = 'F'; size = 4; }
  else if (s == "double" || s == "float64") { type = 'F'; size = 8; }
  else return false;
  return true;
}

PlyHeader parseHeader(const std::string& path, const std::string& bytes) {
  PlyHeader h;
  LineReader lr{bytes};
  std::string_view line;
  if (!lr.next(line) || trim(line) != "ply") throw IoError(path, "not a PLY file (first line is not 'ply')");
  bool have_format = false, done = false;
  while (lr.next(line)) {
    if (lr.pos > (1u << 20)) break;
    const auto tok = splitWs(trim(line));
    if (tok.empty()) continue;
    const std::string key(tok[0]);
    const std::string ln = "header line " + std::to_string(lr.line_no) + ": ";
    if (key == "comment" || key == "obj_info") continue;
    if (key == "format") {
      if (tok.size() != 3) throw IoError(path, ln + "format needs an encoding and a version");
      if (tok[1] == "ascii") h.format = PlyFormat::Ascii;
      else if (tok[1] == "binary_little_endian") h.format = PlyFormat::Le;
      else if (tok[1] == "binary_big_endian") h.format = PlyFormat::Be;
      else throw IoError(path, ln + "unknown format '" + std::string(tok[1]) + "'");
      h.version = std::string(tok[2]);
      have_format = true;
    } else if (key == "element") {
      if (tok.size() != 3) throw IoError(path, ln + "element needs a name and a count");
      PlyElement e;
      e.name = std::string(tok[1]);
      if (!parseU64(tok[2], e.count)) throw IoError(path, ln + "element count '" + std::string(tok[2]) + "' is invalid");
      if (e.name == "vertex") {
        if (h.vertex >= 0) throw IoError(path, ln + "second 'vertex' element");
        h.vertex = static_cast<int>(h.elements.size());
      }
      h.elements.push_back(e);
    } else if (key == "property") {
      if (h.elements.empty()) throw IoError(path, ln + "property before any element");
      PlyProp p;
      if (tok.size() == 5 && tok[1] == "list") {
        p.is_list = true;
        if (!plyType(tok[2], p.count_type, p.count_size) || p.count_type == 'F')
          throw IoError(path, ln + "invalid list count type '" + std::string(tok[2]) + "'");
        if (!plyType(tok[3], p.type, p.size)) throw IoError(path, ln + "unknown type '" + std::string(tok[3]) + "'");
        p.name = std::string(tok[4]);
      } else if (tok.size() == 3) {
        if (!plyType(tok[1], p.type, p.size)) throw IoError(path, ln + "unknown type '" + std::string(tok[1]) + "'");
        p.name = std::string(tok[2]);
      } else {
        throw IoError(path, ln + "malformed property line");
      }
      h.elements.back().props.push_back(p);
    } else if (key == "end_header") {
      done = true;
      h.data_offset = std::min(lr.pos, bytes.size());
      break;
    } else {
      throw IoError(path, ln + "unknown keyword '" + key.substr(0, 32) + "'");
    }
  }
  if (!done) throw IoError(path, "no end_header line: truncated or corrupt header");
  if (!have_format) throw IoError(path, "header has no format line");
  if (h.vertex < 0) throw IoError(path, "no 'vertex' element");
  return h;
}

std::vector<CloudFieldInfo> vertexFields(const PlyElement& v) {
  std::vector<CloudFieldInfo> f;
  for (auto& p : v.props) f.push_back({p.name, p.type, p.size, p.is_list ? -1 : 1});
  return f;
}

}  // namespace

PointCloud readPly(const std::string& path, const std::string& bytes, const ReadOptions& o, CloudFileInfo& info,
                   bool header_only) {
  const PlyHeader h = parseHeader(path, bytes);
  const PlyElement& ve = h.elements[h.vertex];
  const auto fields = vertexFields(ve);
  info.format = CloudFormat::Ply;
  info.encoding = h.format == PlyFormat::Ascii ? CloudEncoding::Ascii
                  : h.format == PlyFormat::Le ? CloudEncoding::Binary : CloudEncoding::BinaryBigEndian;
  info.fields = fields;
  info.width = ve.count;
  info.height = 1;
  info.points_in_file = ve.count;
  info.version = h.version;
  info.file_bytes = bytes.size();
  for (auto& p : ve.props)
    if (p.is_list && roleOf(p.name) >= 0) throw IoError(path, "vertex property '" + p.name + "' is a list");
  const Roles r = mapRoles(path, fields);
  std::vector<int> prop_role(ve.props.size(), -1);
  for (int q = 0; q < kNumRoles; ++q)
    if (r.has(q) && (o.read_attributes || q <= kZ)) prop_role[r.idx[q]] = q;
  const std::size_t n = ve.count;
  if (n > (std::uint64_t(1) << 36)) throw IoError(path, "vertex count " + std::to_string(n) + " is implausibly large");
  PointCloud c;
  const std::string_view data = std::string_view(bytes).substr(h.data_offset);

  if (h.format == PlyFormat::Ascii) {
    // Each vertex line takes at least 2 characters per property: bound the count before allocating.
    if (!ve.props.empty() && n > (data.size() + 1) / (2 * ve.props.size()))
      throw IoError(path, "truncated: " + std::to_string(data.size()) + " bytes of ascii data cannot hold " +
                              std::to_string(n) + " vertices");
    LineReader lr{data};
    std::string_view line;
    for (std::size_t e = 0; e <= static_cast<std::size_t>(h.vertex); ++e) {
      const PlyElement& el = h.elements[e];
      const bool is_v = e == static_cast<std::size_t>(h.vertex);
      if (is_v && !header_only) allocate(c, n, r, o.read_attributes);
      for (std::uint64_t i = 0; i < el.count; ++i) {
        do {
          if (!lr.next(line))
            throw IoError(path, "truncated: element '" + el.name + "' has " + std::to_string(i) + " of " +
                                    std::to_string(el.count) + " lines");
        } while (trim(line).empty());
        const auto tok = splitWs(trim(line));
        std::size_t k = 0;
        for (std::size_t p = 0; p < el.props.size(); ++p) {
          const auto& pr = el.props[p];
          std::size_t m = 1;
          if (pr.is_list) {
            std::uint64_t cnt;
            if (k >= tok.size() || !parseU64(tok[k], cnt))
              throw IoError(path, "element '" + el.name + "' line " + std::to_string(i) + ": bad list count");
            ++k;
            m = cnt;
          }
          if (k + m > tok.size())
            throw IoError(path, "element '" + el.name + "' line " + std::to_string(i) + " has " +
                                    std::to_string(tok.size()) + " values, too few for its properties");
          if (is_v && !header_only && prop_role[p] >= 0) {
            double v;
            if (!parseFloat(tok[k], v))
              throw IoError(path, "vertex " + std::to_string(i) + ": '" + std::string(tok[k].substr(0, 32)) +
                                      "' is not a number");
            setRole(c, prop_role[p], i, v, r.time_ns);
          }
          k += m;
        }
        if (k != tok.size())
          throw IoError(path, "element '" + el.name + "' line " + std::to_string(i) + " has " +
                                  std::to_string(tok.size()) + " values, expected " + std::to_string(k));
      }
    }
  } else {
    const bool swap = h.format == PlyFormat::Be;
    const auto* base = reinterpret_cast<const unsigned char*>(data.data());
    const std::size_t avail = data.size();
    std::size_t pos = 0;
    for (std::size_t e = 0; e < h.elements.size(); ++e) {
      const PlyElement& el = h.elements[e];
      const bool is_v = e == static_cast<std::size_t>(h.vertex);
      if (el.fixed()) {
        const std::size_t stride = el.stride();
        if (stride != 0 && el.count > (avail - pos) / stride)
          throw IoError(path, "truncated: element '" + el.name + "' needs " + std::to_string(el.count * stride) +
                                  " bytes (" + std::to_string(el.count) + " x " + std::to_string(stride) +
                                  "), the file holds " + std::to_string(avail - pos) + " after the preceding data");
        if (is_v && !header_only) {
          allocate(c, n, r, o.read_attributes);
          std::size_t off = 0;
          for (std::size_t p = 0; p < el.props.size(); ++p) {
            const auto& pr = el.props[p];
            if (prop_role[p] >= 0) {
              const unsigned char* q = base + pos + off;
              const int role = prop_role[p];
              if (!swap && pr.type == 'F' && pr.size == 4 && role <= kZ) {
                for (std::size_t i = 0; i < n; ++i) std::memcpy(&c.points[i][role], q + i * stride, 4);
              } else if (!swap && pr.type == 'F' && pr.size == 4 && role == kIntensity) {
                for (std::size_t i = 0; i < n; ++i) std::memcpy(&c.intensity[i], q + i * stride, 4);
              } else {
                for (std::size_t i = 0; i < n; ++i)
                  setRole(c, role, i, readScalar(q + i * stride, pr.type, pr.size, swap), r.time_ns);
              }
            }
            off += static_cast<std::size_t>(pr.size);
          }
        }
        pos += el.count * stride;
      } else {
        if (is_v && !header_only) allocate(c, n, r, o.read_attributes);
        for (std::uint64_t i = 0; i < el.count; ++i) {
          for (std::size_t p = 0; p < el.props.size(); ++p) {
            const auto& pr = el.props[p];
            std::uint64_t m = 1;
            if (pr.is_list) {
              if (avail - pos < static_cast<std::size_t>(pr.count_size))
                throw IoError(path, "truncated inside element '" + el.name + "' record " + std::to_string(i));
              const double cnt = readScalar(base + pos, pr.count_type, pr.count_size, swap);
              if (!(cnt >= 0)) throw IoError(path, "element '" + el.name + "' record " + std::to_string(i) + ": negative list count");
              m = static_cast<std::uint64_t>(cnt);
              pos += static_cast<std::size_t>(pr.count_size);
            }
            if (m > (avail - pos) / static_cast<std::size_t>(pr.size))
              throw IoError(path, "truncated inside element '" + el.name + "' record " + std::to_string(i));
            if (is_v && !header_only && prop_role[p] >= 0)
              setRole(c, prop_role[p], i, readScalar(base + pos, pr.type, pr.size, swap), r.time_ns);
            pos += static_cast<std::size_t>(m * pr.size);
          }
        }
      }
    }
    // Every element was walked (lists sequentially), so the data size is known exactly; one
    // trailing newline some writers add is tolerated.
    std::size_t extra = avail - pos;
    while (extra > 0 && (base[pos + extra - 1] == '\n' || base[pos + extra - 1] == '\r') && avail - pos - extra < 2) --extra;
    if (extra != 0)
      throw IoError(path, std::to_string(extra) + " bytes after the last element (wrong element counts in the header?)");
  }
  if (!header_only) finishCloud(path, c, o, info);
  return c;
}

std::string encodePly(const std::string& path, const PointCloud& c, const WriteOptions& o) {
  const CloudEncoding enc = o.encoding == CloudEncoding::Default ? CloudEncoding::Binary : o.encoding;
  if (enc == CloudEncoding::BinaryCompressed) throw IoError(path, "PLY has no binary_compressed encoding");
  const bool attrs = o.write_attributes;
  const std::size_t n = c.size();
  std::string out = "ply\nformat ";
  out += enc == CloudEncoding::Ascii ? "ascii" : enc == CloudEncoding::Binary ? "binary_little_endian" : "binary_big_endian";
  out += " 1.0\ncomment written by vdbloc\nelement vertex " + std::to_string(n) +
         "\nproperty float x\nproperty float y\nproperty float z\n";
  const bool wi = attrs && c.hasIntensity(), wn = attrs && c.hasNormals(), wt = attrs && c.hasTimeOffset(),
             wr = attrs && c.hasRing();
  if (wi) out += "property float intensity\n";
  if (wn) out += "property float nx\nproperty float ny\nproperty float nz\n";
  if (wt) out += "property float time\n";
  if (wr) out += "property ushort ring\n";
  out += "end_header\n";
  if (enc == CloudEncoding::Ascii) {
    for (std::size_t i = 0; i < n; ++i) {
      auto put = [&](float v, bool first = false) { if (!first) out += ' '; appendNumber(out, v); };
      put(c.points[i].x(), true); put(c.points[i].y()); put(c.points[i].z());
      if (wi) put(c.intensity[i]);
      if (wn) { put(c.normals[i].x()); put(c.normals[i].y()); put(c.normals[i].z()); }
      if (wt) put(c.time_offset[i]);
      if (wr) { out += ' '; out += std::to_string(c.ring[i]); }
      out += '\n';
    }
    return out;
  }
  const bool swap = enc == CloudEncoding::BinaryBigEndian;
  auto putBytes = [&](const void* p, std::size_t s) {
    unsigned char b[8];
    std::memcpy(b, p, s);
    if (swap) std::reverse(b, b + s);
    out.append(reinterpret_cast<const char*>(b), s);
  };
  auto putF = [&](float v) { putBytes(&v, 4); };
  out.reserve(out.size() + n * 32);
  for (std::size_t i = 0; i < n; ++i) {
    putF(c.points[i].x()); putF(c.points[i].y()); putF(c.points[i].z());
    if (wi) putF(c.intensity[i]);
    if (wn) { putF(c.normals[i].x()); putF(c.normals[i].y()); putF(c.normals[i].z()); }
    if (wt) putF(c.time_offset[i]);
    if (wr) putBytes(&c.ring[i], 2);
  }
  return out;
}

}  // namespace vdbloc::io_detail
