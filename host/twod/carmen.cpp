// CARMEN log reader, Radish relations and relation scoring.
#include "vdbloc/twod/carmen.hpp"

#include <bzlib.h>
#include <zlib.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <numeric>
#include <sstream>
#include <unordered_map>

#include "io/io_util.hpp"
#include "vdbloc/core/errors.hpp"

namespace vdbloc::twod {

namespace {

bool endsWith(const std::string& s, const std::string& suf) {
  return s.size() >= suf.size() && s.compare(s.size() - suf.size(), suf.size(), suf) == 0;
}

std::string readRaw(const std::string& path) {
  io_detail::rejectDirectory(path, "a log file");
  std::ifstream f(path, std::ios::binary);
  if (!f) throw IoError(path, "cannot open");
  std::string s((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  if (f.bad()) throw IoError(path, "read failed");
  return s;
}

std::string bunzip(const std::string& in, const std::string& path) {
  bz_stream st;
  std::memset(&st, 0, sizeof(st));
  if (BZ2_bzDecompressInit(&st, 0, 0) != BZ_OK) throw IoError(path, "bzip2 init failed");
  std::string out;
  std::vector<char> buf(1 << 20);
  st.next_in = const_cast<char*>(in.data());
  st.avail_in = static_cast<unsigned>(in.size());
  int rc = BZ_OK;
  while (true) {
    st.next_out = buf.data();
    st.avail_out = static_cast<unsigned>(buf.size());
    rc = BZ2_bzDecompress(&st);
    out.append(buf.data(), buf.size() - st.avail_out);
    if (rc == BZ_STREAM_END) {
      // concatenated streams (pbzip2): restart on the remaining input
      if (st.avail_in > 0) {
        char* next = st.next_in;
        unsigned avail = st.avail_in;
        BZ2_bzDecompressEnd(&st);
        std::memset(&st, 0, sizeof(st));
        if (BZ2_bzDecompressInit(&st, 0, 0) != BZ_OK) throw IoError(path, "bzip2 init failed");
        st.next_in = next;
        st.avail_in = avail;
        continue;
      }
      break;
    }
    if (rc != BZ_OK) {
      BZ2_bzDecompressEnd(&st);
      throw IoError(path, "corrupt bzip2 data (code " + std::to_string(rc) + ")");
    }
    if (st.avail_in == 0 && st.avail_out != 0) {
      BZ2_bzDecompressEnd(&st);
      throw IoError(path, "truncated bzip2 data");
    }
  }
  BZ2_bzDecompressEnd(&st);
  return out;
}

std::string gunzip(const std::string& in, const std::string& path) {
  z_stream st;
  std::memset(&st, 0, sizeof(st));
  if (inflateInit2(&st, 15 + 32) != Z_OK) throw IoError(path, "zlib init failed");
  std::string out;
  std::vector<unsigned char> buf(1 << 20);
  st.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(in.data()));
  st.avail_in = static_cast<uInt>(in.size());
  while (true) {
    st.next_out = buf.data();
    st.avail_out = static_cast<uInt>(buf.size());
    const int rc = inflate(&st, Z_NO_FLUSH);
    out.append(reinterpret_cast<char*>(buf.data()), buf.size() - st.avail_out);
    if (rc == Z_STREAM_END) {
      if (st.avail_in > 0) {  // concatenated gzip members
        inflateReset(&st);
        continue;
      }
      break;
    }
    if (rc != Z_OK && rc != Z_BUF_ERROR) {
      inflateEnd(&st);
      throw IoError(path, "corrupt gzip data (" + std::string(st.msg ? st.msg : "zlib error") + ")");
    }
    if (st.avail_in == 0 && st.avail_out != 0) {
      inflateEnd(&st);
      throw IoError(path, "truncated gzip data");
    }
  }
  inflateEnd(&st);
  return out;
}

// Tokenizer over one line.
struct Tokens {
  std::vector<const char*> tok;
  std::vector<std::size_t> len;
  void split(const char* b, const char* e) {
    tok.clear();
    len.clear();
    const char* p = b;
    while (p < e) {
      while (p < e && (*p == ' ' || *p == '\t' || *p == '\r')) ++p;
      if (p >= e) break;
      const char* s = p;
      while (p < e && *p != ' ' && *p != '\t' && *p != '\r') ++p;
      tok.push_back(s);
      len.push_back(static_cast<std::size_t>(p - s));
    }
  }
  std::size_t size() const { return tok.size(); }
  std::string str(std::size_t i) const { return std::string(tok[i], len[i]); }
};

struct LineError {
  std::string what;
};

double num(const Tokens& t, std::size_t i, const char* what) {
  if (i >= t.size()) throw LineError{std::string("missing field '") + what + "'"};
  char buf[64];
  const std::size_t n = std::min<std::size_t>(t.len[i], sizeof(buf) - 1);
  std::memcpy(buf, t.tok[i], n);
  buf[n] = 0;
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(buf, &end);
  if (end != buf + n || n == 0) throw LineError{std::string("field '") + what + "' is not a number: '" + t.str(i) + "'"};
  if (!std::isfinite(v)) throw LineError{std::string("field '") + what + "' is not finite"};
  return v;
}

/// A position [m]: finite and within 1e9 m. A pose of 1e300 m passed as finite and the AMCL's
/// cell and KLD-bin indices (floor(x / bin) as integers) then overflowed.
double coord(const Tokens& t, std::size_t i, const char* what) {
  const double v = num(t, i, what);
  if (!(std::abs(v) <= 1e9)) throw LineError{std::string("field '") + what + "' is beyond 1e9 m: " + t.str(i)};
  return v;
}

int count(const Tokens& t, std::size_t i, const char* what, int maxv) {
  const double v = num(t, i, what);
  if (v < 0 || v > maxv || v != std::floor(v)) throw LineError{std::string("bad count '") + what + "': " + t.str(i)};
  return static_cast<int>(v);
}

void readRanges(const Tokens& t, std::size_t& i, int n, std::vector<float>& out) {
  if (t.size() < i + static_cast<std::size_t>(n)) throw LineError{"fewer range readings than announced (" + std::to_string(n) + ")"};
  out.resize(static_cast<std::size_t>(n));
  for (int k = 0; k < n; ++k) {
    const double r = num(t, i++, "range");
    if (r < 0) throw LineError{"negative range " + std::to_string(r)};
    out[static_cast<std::size_t>(k)] = static_cast<float>(r);
  }
}

void readStamps(const Tokens& t, std::size_t i, double& ipc, double& logger) {
  // ipc_timestamp hostname logger_timestamp must be exactly the last 3 fields
  if (t.size() != i + 3) throw LineError{"expected 'ipc_timestamp hostname logger_timestamp' after " + std::to_string(i) +
                                         " fields, line has " + std::to_string(t.size())};
  ipc = num(t, i, "ipc_timestamp");
  logger = num(t, i + 2, "logger_timestamp");
}

}  // namespace

std::string readMaybeCompressed(const std::string& path) {
  const std::string raw = readRaw(path);
  if (endsWith(path, ".bz2")) return bunzip(raw, path);
  if (endsWith(path, ".gz")) return gunzip(raw, path);
  return raw;
}

CarmenLog parseCarmenText(const std::string& text, const std::string& name, const CarmenOptions& opt) {
  CarmenLog log;
  log.path = name;
  Tokens t;
  std::size_t line = 0;
  const char* p = text.data();
  const char* end = p + text.size();
  while (p < end) {
    const char* e = static_cast<const char*>(std::memchr(p, '\n', static_cast<std::size_t>(end - p)));
    if (!e) e = end;
    ++line;
    t.split(p, e);
    p = e + 1;
    if (t.size() == 0 || t.tok[0][0] == '#') continue;
    const std::string type = t.str(0);
    try {
      if (type == "FLASER" || type == "RLASER") {
        LaserScan2D s;
        s.type = type;
        s.line = line;
        std::size_t i = 1;
        const int n = count(t, i++, "num_readings", 100000);
        if (n == 0) throw LineError{"scan with 0 readings"};
        readRanges(t, i, n, s.ranges);
        s.laser_pose = {coord(t, i, "x"), coord(t, i + 1, "y"), normalizeAngle(num(t, i + 2, "theta"))};
        s.odom = {coord(t, i + 3, "odom_x"), coord(t, i + 4, "odom_y"), normalizeAngle(num(t, i + 5, "odom_theta"))};
        s.has_pose = true;
        readStamps(t, i + 6, s.stamp, s.logger_stamp);
        s.angle_min_rad = -opt.flaser_fov_rad / 2.0;
        s.angle_increment_rad = opt.flaser_fov_rad / (opt.flaser_increment_over_n || n == 1 ? n : n - 1);
        log.scans.push_back(std::move(s));
      } else if (type == "ROBOTLASER1" || type.rfind("RAWLASER", 0) == 0) {
        const bool robot = type == "ROBOTLASER1";
        if (!robot && !(type.size() == 9 && type[8] >= '1' && type[8] <= '4')) {
          ++log.skipped_types[type];
          continue;
        }
        LaserScan2D s;
        s.type = type;
        s.line = line;
        std::size_t i = 1;
        num(t, i++, "laser_type");
        s.angle_min_rad = num(t, i++, "start_angle");
        const double fov = num(t, i++, "field_of_view");
        const double res = num(t, i++, "angular_resolution");
        s.max_range_m = num(t, i++, "maximum_range");
        num(t, i++, "accuracy");
        num(t, i++, "remission_mode");
        const int n = count(t, i++, "num_readings", 100000);
        if (n == 0) throw LineError{"scan with 0 readings"};
        readRanges(t, i, n, s.ranges);
        const int m = count(t, i++, "num_remissions", 100000);
        if (t.size() < i + static_cast<std::size_t>(m)) throw LineError{"fewer remissions than announced"};
        i += static_cast<std::size_t>(m);
        s.angle_increment_rad = res > 0 ? res : (n > 1 ? fov / (n - 1) : 0.0);
        if (robot) {
          s.laser_pose = {coord(t, i, "laser_x"), coord(t, i + 1, "laser_y"), normalizeAngle(num(t, i + 2, "laser_theta"))};
          s.odom = {coord(t, i + 3, "robot_x"), coord(t, i + 4, "robot_y"), normalizeAngle(num(t, i + 5, "robot_theta"))};
          s.has_pose = true;
          i += 11;  // + tv rv forward_safety side_safety turn_axis
        }
        readStamps(t, i, s.stamp, s.logger_stamp);
        log.scans.push_back(std::move(s));
      } else if (type == "ODOM") {
        OdometryMsg o;
        o.line = line;
        o.pose = {coord(t, 1, "x"), coord(t, 2, "y"), normalizeAngle(num(t, 3, "theta"))};
        o.tv = num(t, 4, "tv");
        o.rv = num(t, 5, "rv");
        num(t, 6, "accel");
        double lg;
        readStamps(t, 7, o.stamp, lg);
        log.odometry.push_back(o);
      } else if (type == "PARAM") {
        if (t.size() >= 3) log.params[t.str(1)] = t.str(2);
      } else {
        ++log.skipped_types[type];
      }
    } catch (const LineError& le) {
      if (opt.strict) throw IoError(name, "line " + std::to_string(line) + ": " + type + ": " + le.what);
      ++log.malformed_lines;
    }
  }
  return log;
}

CarmenLog readCarmenLog(const std::string& path, const CarmenOptions& opt) {
  return parseCarmenText(readMaybeCompressed(path), path, opt);
}

std::vector<Relation> readRelations(const std::string& path) {
  io_detail::rejectDirectory(path, "a relations file");
  std::ifstream f(path);
  if (!f) throw IoError(path, "cannot open relations file");
  std::vector<Relation> out;
  std::string l;
  std::size_t line = 0;
  Tokens t;
  while (std::getline(f, l)) {
    ++line;
    t.split(l.data(), l.data() + l.size());
    if (t.size() == 0 || t.tok[0][0] == '#') continue;
    try {
      if (t.size() != 8) throw LineError{"expected 8 fields (t_i t_j x y z roll pitch yaw), got " + std::to_string(t.size())};
      Relation r;
      r.t_i = num(t, 0, "t_i");
      r.t_j = num(t, 1, "t_j");
      r.delta = {num(t, 2, "x"), num(t, 3, "y"), normalizeAngle(num(t, 7, "yaw"))};
      out.push_back(r);
    } catch (const LineError& le) {
      throw IoError(path, "line " + std::to_string(line) + ": " + le.what);
    }
  }
  if (out.empty()) throw IoError(path, "no relations");
  return out;
}

Pose2 poseAt(const std::vector<StampedPose2>& traj, double t, bool& ok, double tol) {
  ok = false;
  if (traj.empty()) return {};
  if (t < traj.front().stamp - tol || t > traj.back().stamp + tol) return {};
  ok = true;
  auto it = std::lower_bound(traj.begin(), traj.end(), t, [](const StampedPose2& a, double v) { return a.stamp < v; });
  if (it == traj.begin()) return traj.front().pose;
  if (it == traj.end()) return traj.back().pose;
  const auto& b = *it;
  const auto& a = *(it - 1);
  const double dt = b.stamp - a.stamp;
  const double s = dt > 0 ? (t - a.stamp) / dt : 0.0;
  return interpolate(a.pose, b.pose, s);
}

RelationErrors summarize(std::vector<double> tr, std::vector<double> rot) {
  RelationErrors e;
  e.n = tr.size();
  auto ms = [](const std::vector<double>& v, double& mean, double& sd, double& mx) {
    mean = sd = mx = 0;
    if (v.empty()) return;
    mean = std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
    for (double x : v) {
      sd += (x - mean) * (x - mean);
      mx = std::max(mx, x);
    }
    sd = std::sqrt(sd / static_cast<double>(v.size()));
  };
  ms(tr, e.trans_mean_m, e.trans_std_m, e.trans_max_m);
  ms(rot, e.rot_mean_deg, e.rot_std_deg, e.rot_max_deg);
  e.trans_m = std::move(tr);
  e.rot_deg = std::move(rot);
  return e;
}

RelationErrors scoreRelations(const std::vector<StampedPose2>& est, const std::vector<Relation>& rel) {
  std::vector<double> tr, rot;
  std::size_t skipped = 0;
  for (const auto& r : rel) {
    bool ok_i, ok_j;
    const Pose2 a = poseAt(est, r.t_i, ok_i), b = poseAt(est, r.t_j, ok_j);
    if (!ok_i || !ok_j) {
      ++skipped;
      continue;
    }
    const Pose2 d_est = between(a, b);
    const Pose2 e = between(r.delta, d_est);
    tr.push_back(std::hypot(e.x, e.y));
    rot.push_back(std::abs(normalizeAngle(e.theta)) * 180.0 / M_PI);
  }
  auto out = summarize(std::move(tr), std::move(rot));
  out.skipped = skipped;
  return out;
}

std::vector<int> matchScansByRanges(const CarmenLog& full, const CarmenLog& subset) {
  auto key = [](const LaserScan2D& s) {
    std::uint64_t h = 1469598103934665603ULL ^ s.ranges.size();
    for (float r : s.ranges) {
      h ^= static_cast<std::uint64_t>(std::llround(r * 100.0));
      h *= 1099511628211ULL;
    }
    return h;
  };
  std::unordered_map<std::uint64_t, std::vector<int>> idx;
  for (std::size_t i = 0; i < full.scans.size(); ++i) idx[key(full.scans[i])].push_back(static_cast<int>(i));
  std::vector<int> out(subset.scans.size(), -1);
  int last = -1;
  for (std::size_t k = 0; k < subset.scans.size(); ++k) {
    auto it = idx.find(key(subset.scans[k]));
    if (it == idx.end()) continue;
    for (int i : it->second) {
      if (i <= last) continue;
      const auto& a = full.scans[static_cast<std::size_t>(i)].ranges;
      const auto& b = subset.scans[k].ranges;
      bool same = a.size() == b.size();
      for (std::size_t j = 0; same && j < a.size(); ++j) same = std::llround(a[j] * 100.0) == std::llround(b[j] * 100.0);
      if (same) {
        out[k] = i;
        last = i;
        break;
      }
    }
  }
  return out;
}

std::vector<Relation> relationsFromReference(const CarmenLog& full, const CarmenLog& ref, const std::vector<int>& match,
                                             int step) {
  if (match.size() != ref.scans.size()) throw InvalidInput("relationsFromReference: match size differs from the reference");
  if (step < 1) throw InvalidInput("relationsFromReference: step must be >= 1");
  std::vector<std::size_t> ok;
  for (std::size_t k = 0; k < match.size(); ++k)
    if (match[k] >= 0) ok.push_back(k);
  std::vector<Relation> out;
  for (std::size_t a = 0; a + static_cast<std::size_t>(step) < ok.size(); ++a) {
    const auto i = ok[a], j = ok[a + static_cast<std::size_t>(step)];
    Relation r;
    r.t_i = full.scans[static_cast<std::size_t>(match[i])].stamp;
    r.t_j = full.scans[static_cast<std::size_t>(match[j])].stamp;
    r.delta = between(ref.scans[i].laser_pose, ref.scans[j].laser_pose);
    out.push_back(r);
  }
  return out;
}

RelationErrors referenceRelationErrors(const std::vector<StampedPose2>& est, const CarmenLog& ref,
                                       const std::vector<int>& match, int from) {
  std::vector<double> tr, rot;
  int prev_k = -1;
  for (std::size_t k = 0; k < match.size() && k < ref.scans.size(); ++k) {
    const int j = match[k];
    if (j < 0 || static_cast<std::size_t>(j) >= est.size()) continue;
    if (prev_k >= 0) {
      const int i = match[static_cast<std::size_t>(prev_k)];
      if (i >= from) {
        const Pose2 d_gt = between(ref.scans[static_cast<std::size_t>(prev_k)].laser_pose, ref.scans[k].laser_pose);
        const Pose2 d_est = between(est[static_cast<std::size_t>(i)].pose, est[static_cast<std::size_t>(j)].pose);
        const Pose2 e = between(d_gt, d_est);
        tr.push_back(std::hypot(e.x, e.y));
        rot.push_back(std::abs(e.theta) * 180.0 / M_PI);
      }
    }
    prev_k = static_cast<int>(k);
  }
  return summarize(std::move(tr), std::move(rot));
}

RelationErrors absoluteErrors(const std::vector<StampedPose2>& est, const CarmenLog& ref, const std::vector<int>& match,
                              int from) {
  std::vector<double> tr, rot;
  for (std::size_t k = 0; k < match.size() && k < ref.scans.size(); ++k) {
    const int i = match[k];
    if (i < from || i < 0 || static_cast<std::size_t>(i) >= est.size()) continue;
    const Pose2 e = between(ref.scans[k].laser_pose, est[static_cast<std::size_t>(i)].pose);
    tr.push_back(std::hypot(e.x, e.y));
    rot.push_back(std::abs(e.theta) * 180.0 / M_PI);
  }
  return summarize(std::move(tr), std::move(rot));
}

}  // namespace vdbloc::twod
