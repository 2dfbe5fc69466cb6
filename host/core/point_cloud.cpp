#include "vdbloc/core/point_cloud.hpp"

#include <cmath>
#include <limits>
#include <string>

#include "vdbloc/core/errors.hpp"

namespace vdbloc {

void PointCloud::reserve(std::size_t n) {
  points.reserve(n);
  if (hasNormals()) normals.reserve(n);
  if (hasIntensity()) intensity.reserve(n);
  if (hasTimeOffset()) time_offset.reserve(n);
  if (hasRing()) ring.reserve(n);
}

void PointCloud::resize(std::size_t n) {
  points.resize(n, Eigen::Vector4f(0.f, 0.f, 0.f, 1.f));
  if (hasNormals()) normals.resize(n, Eigen::Vector4f::Zero());
  if (hasIntensity()) intensity.resize(n, 0.f);
  if (hasTimeOffset()) time_offset.resize(n, 0.f);
  if (hasRing()) ring.resize(n, 0);
}

void PointCloud::clear() {
  points.clear();
  normals.clear();
  intensity.clear();
  time_offset.clear();
  ring.clear();
}

namespace {
/// Attribute sizes: each present attribute has exactly one entry per point.
void checkAttributeSizes(const PointCloud& c) {
  const std::size_t n = c.size();
  auto check = [n](std::size_t m, const char* what) {
    if (m != 0 && m != n)
      throw InvalidInput(std::string("point cloud: attribute '") + what + "' has " + std::to_string(m) +
                         " entries for " + std::to_string(n) + " points");
  };
  check(c.normals.size(), "normal");
  check(c.intensity.size(), "intensity");
  check(c.time_offset.size(), "time_offset");
  check(c.ring.size(), "ring");
}
}  // namespace

void PointCloud::validate() const {
  const std::size_t n = size();
  checkAttributeSizes(*this);
  for (std::size_t i = 0; i < n; ++i) {
    if (points[i].w() != 1.0f)
      throw InvalidInput("point cloud: point " + std::to_string(i) + " has w != 1 (use push_back or set w = 1)");
  }
}

std::size_t PointCloud::firstNonFinite() const noexcept {
  for (std::size_t i = 0; i < points.size(); ++i) {
    const auto& p = points[i];
    if (!std::isfinite(p.x()) || !std::isfinite(p.y()) || !std::isfinite(p.z())) return i;
  }
  return points.size();
}

namespace {
template <typename Index>
PointCloud selectPoints(const PointCloud& in, const std::vector<Index>& idx) {
  checkAttributeSizes(in);  // a short attribute array would be read past its end
  PointCloud out;
  out.stamp = in.stamp;
  out.frame_id = in.frame_id;
  out.points.reserve(idx.size());
  for (const Index i : idx) out.points.push_back(in.points.at(std::size_t(i)));
  auto copy = [&](auto& dst, const auto& src) {
    dst.reserve(idx.size());
    for (const Index i : idx) dst.push_back(src[std::size_t(i)]);
  };
  if (in.hasNormals()) copy(out.normals, in.normals);
  if (in.hasIntensity()) copy(out.intensity, in.intensity);
  if (in.hasTimeOffset()) copy(out.time_offset, in.time_offset);
  if (in.hasRing()) copy(out.ring, in.ring);
  return out;
}
}  // namespace

PointCloud PointCloud::select(const std::vector<std::size_t>& idx) const { return selectPoints(*this, idx); }
PointCloud PointCloud::select(const std::vector<std::uint32_t>& idx) const { return selectPoints(*this, idx); }

void PointCloud::append(const PointCloud& o) {
  const bool was_empty = empty();
  auto merge = [&](auto& mine, const auto& theirs) {
    if (was_empty && !theirs.empty()) { mine = theirs; return; }
    if (!mine.empty() && !theirs.empty()) mine.insert(mine.end(), theirs.begin(), theirs.end());
    else mine.clear();
  };
  if (o.empty()) return;
  merge(normals, o.normals);
  merge(intensity, o.intensity);
  merge(time_offset, o.time_offset);
  merge(ring, o.ring);
  points.insert(points.end(), o.points.begin(), o.points.end());
  if (was_empty) { stamp = o.stamp; frame_id = o.frame_id; }
}

bool PointCloud::bounds(Eigen::Vector3f& mn, Eigen::Vector3f& mx) const {
  if (empty()) return false;
  mn = Eigen::Vector3f::Constant(std::numeric_limits<float>::infinity());
  mx = -mn;
  for (const auto& p : points) {
    mn = mn.cwiseMin(p.head<3>());
    mx = mx.cwiseMax(p.head<3>());
  }
  return true;
}

std::vector<std::string> PointCloud::fieldNames() const {
  std::vector<std::string> f{"x", "y", "z"};
  if (hasIntensity()) f.push_back("intensity");
  if (hasNormals()) { f.push_back("normal_x"); f.push_back("normal_y"); f.push_back("normal_z"); }
  if (hasTimeOffset()) f.push_back("time");
  if (hasRing()) f.push_back("ring");
  return f;
}

}  // namespace vdbloc
