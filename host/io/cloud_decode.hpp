// Internal: mapping of file fields to PointCloud attributes and scalar decoding (host/io only).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "io_util.hpp"
#include "vdbloc/core/point_cloud.hpp"
#include "vdbloc/io/point_cloud_io.hpp"

namespace vdbloc::io_detail {

enum Role { kX, kY, kZ, kIntensity, kNx, kNy, kNz, kRing, kTime, kNumRoles };

/// Which attribute a field name maps to, or -1.
inline int roleOf(const std::string& name_in) {
  const std::string n = lower(name_in);
  if (n == "x") return kX;
  if (n == "y") return kY;
  if (n == "z") return kZ;
  if (n == "intensity" || n == "scalar_intensity" || n == "i" || n == "reflectance") return kIntensity;
  if (n == "normal_x" || n == "nx") return kNx;
  if (n == "normal_y" || n == "ny") return kNy;
  if (n == "normal_z" || n == "nz") return kNz;
  if (n == "ring") return kRing;
  if (n == "time" || n == "t") return kTime;
  return -1;
}

/// Field index (into the file's field list) of each role, -1 when absent.
struct Roles {
  int idx[kNumRoles];
  bool time_ns = false;  ///< integer time field: nanoseconds
  Roles() { std::fill(idx, idx + kNumRoles, -1); }
  bool has(int r) const { return idx[r] >= 0; }
  bool hasNormals() const { return has(kNx) && has(kNy) && has(kNz); }
};

/// Maps fields to roles; the first field of a role wins. Throws IoError without x, y, z or with a
/// multi-element x/y/z.
inline Roles mapRoles(const std::string& path, const std::vector<CloudFieldInfo>& fields) {
  Roles r;
  for (std::size_t f = 0; f < fields.size(); ++f) {
    const int role = roleOf(fields[f].name);
    if (role >= 0 && r.idx[role] < 0) r.idx[role] = static_cast<int>(f);
  }
  for (int c : {kX, kY, kZ}) {
    if (r.idx[c] < 0) throw IoError(path, std::string("no '") + "xyz"[c] + "' field");
    if (fields[r.idx[c]].count != 1)
      throw IoError(path, std::string("field '") + "xyz"[c] + "' has COUNT " + std::to_string(fields[r.idx[c]].count) +
                              " (expected 1)");
  }
  if (r.has(kTime)) r.time_ns = fields[r.idx[kTime]].type != 'F';
  // Partial normals are ignored rather than half-filled.
  if (!r.hasNormals()) r.idx[kNx] = r.idx[kNy] = r.idx[kNz] = -1;
  return r;
}

/// Allocates the cloud's attributes for the roles present.
inline void allocate(PointCloud& c, std::size_t n, const Roles& r, bool attrs) {
  c.points.assign(n, Eigen::Vector4f(0.f, 0.f, 0.f, 1.f));
  if (!attrs) return;
  if (r.has(kIntensity)) c.intensity.assign(n, 0.f);
  if (r.hasNormals()) c.normals.assign(n, Eigen::Vector4f::Zero());
  if (r.has(kRing)) c.ring.assign(n, 0);
  if (r.has(kTime)) c.time_offset.assign(n, 0.f);
}

/// double -> float without the undefined behaviour of out-of-range conversions: beyond the float
/// range gives +-inf (then caught by the non-finite policy), NaN stays NaN.
inline float toFloat(double v) {
  constexpr double kMax = static_cast<double>(std::numeric_limits<float>::max());
  if (v > kMax) return std::numeric_limits<float>::infinity();
  if (v < -kMax) return -std::numeric_limits<float>::infinity();
  return static_cast<float>(v);
}

inline void setRole(PointCloud& c, int role, std::size_t i, double v, bool time_ns) {
  switch (role) {
    case kX: c.points[i].x() = toFloat(v); break;
    case kY: c.points[i].y() = toFloat(v); break;
    case kZ: c.points[i].z() = toFloat(v); break;
    case kIntensity: c.intensity[i] = toFloat(v); break;
    case kNx: c.normals[i].x() = toFloat(v); break;
    case kNy: c.normals[i].y() = toFloat(v); break;
    case kNz: c.normals[i].z() = toFloat(v); break;
    case kRing: c.ring[i] = (std::isfinite(v) && v >= 0 && v <= 65535) ? static_cast<std::uint16_t>(v) : 0; break;
    case kTime: c.time_offset[i] = toFloat(time_ns ? v * 1e-9 : v); break;
    default: break;
  }
}

/// Decodes one scalar of the given PCD-style type/size (little-endian unless swap).
inline double readScalar(const unsigned char* p, char type, int size, bool swap) {
  unsigned char b[8];
  std::memcpy(b, p, static_cast<std::size_t>(size));
  if (swap) std::reverse(b, b + size);
  switch (type) {
    case 'F':
      if (size == 4) { float f; std::memcpy(&f, b, 4); return f; }
      { double d; std::memcpy(&d, b, 8); return d; }
    case 'I':
      switch (size) {
        case 1: { std::int8_t v; std::memcpy(&v, b, 1); return v; }
        case 2: { std::int16_t v; std::memcpy(&v, b, 2); return v; }
        case 4: { std::int32_t v; std::memcpy(&v, b, 4); return v; }
        default: { std::int64_t v; std::memcpy(&v, b, 8); return static_cast<double>(v); }
      }
    default:
      switch (size) {
        case 1: return b[0];
        case 2: { std::uint16_t v; std::memcpy(&v, b, 2); return v; }
        case 4: { std::uint32_t v; std::memcpy(&v, b, 4); return v; }
        default: { std::uint64_t v; std::memcpy(&v, b, 8); return static_cast<double>(v); }
      }
  }
}

inline bool validTypeSize(char type, int size) {
  if (type == 'F') return size == 4 || size == 8;
  if (type == 'I' || type == 'U') return size == 1 || size == 2 || size == 4 || size == 8;
  return false;
}

/// Applies the NaN and empty policies after decoding. Throws IoError naming the file.
inline void finishCloud(const std::string& path, PointCloud& c, const ReadOptions& o, CloudFileInfo& info) {
  if (o.non_finite != NonFinitePolicy::Keep) {
    const std::size_t bad = c.firstNonFinite();
    if (bad < c.size()) {
      if (o.non_finite == NonFinitePolicy::Error) {
        const auto& p = c.points[bad];
        std::string v;
        appendNumber(v, p.x()); v += ", "; appendNumber(v, p.y()); v += ", "; appendNumber(v, p.z());
        throw IoError(path, "point " + std::to_string(bad) + " is not finite (" + v +
                                "); read with NonFinitePolicy::Drop (CLI: --drop-non-finite) to drop such points");
      }
      std::vector<std::size_t> keep;
      keep.reserve(c.size());
      for (std::size_t i = 0; i < c.size(); ++i) {
        const auto& p = c.points[i];
        if (std::isfinite(p.x()) && std::isfinite(p.y()) && std::isfinite(p.z())) keep.push_back(i);
      }
      info.dropped_non_finite = c.size() - keep.size();
      c = c.select(keep);
    }
  }
  if (c.empty() && !o.allow_empty)
    throw IoError(path, info.points_in_file == 0 ? std::string("point cloud is empty (0 points)")
                                                 : "no finite points (all " + std::to_string(info.points_in_file) +
                                                       " are NaN/Inf)");
}

}  // namespace vdbloc::io_detail
