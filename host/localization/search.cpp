#include "localization/search.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "vdbloc/core/errors.hpp"
#include "vdbloc/raycast/virtual_scanner.hpp"

namespace vdbloc::search {

ScanRays sampleRays(const PointCloud& scan, std::size_t n) {
  ScanRays r;
  if (scan.empty() || n == 0) return r;
  const double stride = std::max(1.0, double(scan.size()) / double(n));
  for (double f = 0; f < double(scan.size()) && r.size() < n; f += stride) {
    const Eigen::Vector3f p = scan.point(std::size_t(f));
    const float d = p.norm();
    if (!(d > 1e-3f) || !std::isfinite(d)) continue;
    r.dirs.push_back(p / d);
    r.ranges.push_back(d);
  }
  return r;
}

namespace {
/// Candidates are counted before they are made: a tiny step (global_search_step_m: 1e-6) asked
/// for billions of poses and ended in std::bad_alloc, and a huge radius overflowed the int steps.
constexpr double kMaxCandidates = 1e6;
void checkCount(double positions, double yaws, const char* who) {
  const double n = positions * yaws;
  if (!(n <= kMaxCandidates))
    throw InvalidInput(std::string(who) + ": " + std::to_string(n) +
                       " candidate poses exceed the limit of 1e6 (raise the position or yaw step)");
}
bool fullCircle(const GridSpec& s) { return s.yaw_range_rad >= M_PI - 1e-9; }
/// Yaws of the full circle, or half the yaws of a range (one side of 0): a double, so that a tiny
/// step is counted before anything is made of it.
double yawSteps(const GridSpec& s) {
  return fullCircle(s) ? std::max(1.0, std::round(2 * M_PI / s.yaw_step_rad))
                       : std::floor(s.yaw_range_rad / s.yaw_step_rad + 1e-9);
}
double yawCount(const GridSpec& s) { return fullCircle(s) ? yawSteps(s) : 2 * yawSteps(s) + 1; }

/// The yaw offsets (after checkCount has bounded their number).
std::vector<double> yawOffsets(const GridSpec& s) {
  std::vector<double> y;
  const int n = int(yawSteps(s));
  if (fullCircle(s)) {
    for (int i = 0; i < n; ++i) y.push_back(-M_PI + (i + 0.5) * 2 * M_PI / n);
    return y;
  }
  for (int i = -n; i <= n; ++i) y.push_back(i * s.yaw_step_rad);
  return y;
}
}  // namespace

std::vector<Pose3> gridCandidates(const std::vector<Pose3>& centers, const GridSpec& s) {
  if (!(s.step_m > 0) || !(s.yaw_step_rad > 0)) throw InvalidInput("gridCandidates: steps must be positive");
  const double half = std::floor(s.radius_m / s.step_m + 1e-9);  // steps on each side of a centre
  checkCount(double(centers.size()) * (2 * half + 1) * (2 * half + 1), yawCount(s), "gridCandidates");
  std::vector<Pose3> out;
  const int n = int(half);
  const auto yaws = yawOffsets(s);
  for (const auto& c : centers)
    for (int i = -n; i <= n; ++i)
      for (int j = -n; j <= n; ++j) {
        const double dx = i * s.step_m, dy = j * s.step_m;
        if (dx * dx + dy * dy > s.radius_m * s.radius_m + 1e-9) continue;
        for (double y : yaws) {
          Pose3 T = c;
          T.linear() = Eigen::AngleAxisd(y, Eigen::Vector3d::UnitZ()).toRotationMatrix() * c.linear();
          T.translation() += Eigen::Vector3d(dx, dy, 0);
          out.push_back(T);
        }
      }
  return out;
}

std::vector<Pose3> boxCandidates(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, double z, const GridSpec& s) {
  if (!(s.step_m > 0) || !(s.yaw_step_rad > 0)) throw InvalidInput("boxCandidates: steps must be positive");
  std::vector<Pose3> out;
  GridSpec full = s;
  full.yaw_range_rad = M_PI;
  checkCount(std::max(0.0, std::ceil((hi.x() - lo.x()) / s.step_m)) * std::max(0.0, std::ceil((hi.y() - lo.y()) / s.step_m)),
             yawCount(full), "boxCandidates");
  const auto yaws = yawOffsets(full);
  for (double x = lo.x() + 0.5 * s.step_m; x < hi.x(); x += s.step_m)
    for (double y = lo.y() + 0.5 * s.step_m; y < hi.y(); y += s.step_m)
      for (double a : yaws) out.push_back(poseFromXYZRPY(x, y, z, 0, 0, a));
  return out;
}

std::optional<double> groundClearance(const VirtualScanner& scanner, const Pose3& T, double max_m) {
  const Eigen::Vector3d t = T.translation();
  const std::vector<Eigen::Vector4f> o{Eigen::Vector4f(float(t.x()), float(t.y()), float(t.z()), 1.f)};
  const std::vector<Eigen::Vector4f> d{Eigen::Vector4f(0.f, 0.f, -1.f, 0.f)};
  const auto res = scanner.castRays(o, d, 0.0f, float(max_m));
  if (res.hit.empty() || !res.hit[0]) return std::nullopt;
  return double(res.range_m[0]);
}

std::vector<Pose3> terrainCandidates(const VirtualScanner& scanner, const std::vector<Pose3>& cands, double clearance,
                                     double probe) {
  std::vector<Pose3> out;
  if (cands.empty()) return out;
  std::vector<std::size_t> first;  // first candidate of each run of equal positions (the yaws of one grid cell)
  for (std::size_t i = 0; i < cands.size(); ++i)
    if (i == 0 || (cands[i].translation() - cands[i - 1].translation()).squaredNorm() > 1e-12) first.push_back(i);
  std::vector<Eigen::Vector4f> o, d;
  o.reserve(first.size());
  d.reserve(first.size());
  for (std::size_t i : first) {
    const Eigen::Vector3d t = cands[i].translation();
    o.emplace_back(float(t.x()), float(t.y()), float(t.z() + probe), 1.f);
    d.emplace_back(0.f, 0.f, -1.f, 0.f);
  }
  const auto res = scanner.castRays(o, d, 0.0f, float(probe + clearance + 2.0));
  for (std::size_t g = 0; g < first.size(); ++g) {
    if (!res.hit[g]) continue;
    const double z0 = cands[first[g]].translation().z();
    const double z = z0 + probe - double(res.range_m[g]) + clearance;
    if (std::abs(z - z0) <= 0.1) continue;
    const std::size_t end = g + 1 < first.size() ? first[g + 1] : cands.size();
    for (std::size_t j = first[g]; j < end; ++j) {
      Pose3 T = cands[j];
      T.translation().z() = z;
      out.push_back(T);
    }
  }
  return out;
}

namespace {
double headingOf(const Pose3& T) {
  const Eigen::Vector3d x = T.rotation().col(0);
  return std::atan2(x.y(), x.x());
}
/// Surface heights below (p, p + h*heading, p - h*heading), probing from probe above p.z, for every
/// pose; NaN where a ray misses.
std::vector<Eigen::Vector3d> surfaceSamples(const VirtualScanner& scanner, const std::vector<Pose3>& poses, double probe, double h,
                                            double max_drop) {
  std::vector<Eigen::Vector4f> o, d;
  o.reserve(3 * poses.size());
  d.reserve(3 * poses.size());
  for (const auto& T : poses) {
    const Eigen::Vector3d t = T.translation();
    const double a = headingOf(T);
    const Eigen::Vector3d f(std::cos(a) * h, std::sin(a) * h, 0.0);
    for (const Eigen::Vector3d& q : {t, Eigen::Vector3d(t + f), Eigen::Vector3d(t - f)}) {
      o.emplace_back(float(q.x()), float(q.y()), float(q.z() + probe), 1.f);
      d.emplace_back(0.f, 0.f, -1.f, 0.f);
    }
  }
  const auto res = scanner.castRays(o, d, 0.0f, float(probe + max_drop));
  std::vector<Eigen::Vector3d> z(poses.size());
  for (std::size_t i = 0; i < poses.size(); ++i)
    for (int k = 0; k < 3; ++k) {
      const std::size_t r = 3 * i + std::size_t(k);
      z[i][k] = res.hit[r] ? poses[i].translation().z() + probe - double(res.range_m[r]) : std::nan("");
    }
  return z;
}
/// Pitch of the surface from heights (centre, front, back) half_base apart (front higher -> nose up
/// -> negative pitch); with one of front/back missing (a hole in the map: treads a survey from below
/// did not see), from the centre and the other one; nullopt when that fails too.
std::optional<double> slopePitch(const Eigen::Vector3d& z, double h) {
  const bool c = std::isfinite(z[0]), f = std::isfinite(z[1]), b = std::isfinite(z[2]);
  if (f && b) return std::atan2(z[2] - z[1], 2.0 * h);
  if (c && f) return std::atan2(z[0] - z[1], h);
  if (c && b) return std::atan2(z[2] - z[0], h);
  return std::nullopt;
}
}  // namespace

std::optional<double> surfacePitch(const VirtualScanner& scanner, const Pose3& T, double probe, double h) {
  return slopePitch(surfaceSamples(scanner, {T}, probe, h, probe + 5.0)[0], h);
}

std::vector<Pose3> slopeCandidates(const VirtualScanner& scanner, const std::vector<Pose3>& cands, double clearance, double probe,
                                   double mount_pitch, double h, double min_diff) {
  std::vector<Pose3> out;
  if (cands.empty()) return out;
  const auto z = surfaceSamples(scanner, cands, probe, h, probe + clearance + 2.0);
  for (std::size_t i = 0; i < cands.size(); ++i) {
    const auto slope = slopePitch(z[i], h);
    if (!slope || !std::isfinite(z[i][0])) continue;
    const double pitch = *slope + mount_pitch;
    const auto rpy = poseToXYZRPY(cands[i]);
    if (std::abs(pitch - rpy[4]) <= min_diff) continue;
    const Eigen::Vector3d t = cands[i].translation();
    out.push_back(poseFromXYZRPY(t.x(), t.y(), z[i][0] + clearance, 0.0, pitch, rpy[5]));
  }
  return out;
}

std::vector<double> scoreCandidates(const VirtualScanner& scanner, const ScanRays& rays, const std::vector<Pose3>& cands,
                                    double tol_m, float min_range_m, float max_range_m) {
  std::vector<double> scores(cands.size(), 0.0);
  const std::size_t m = rays.size();
  if (m == 0 || cands.empty()) return scores;
  // Chunks keep the ray buffers bounded (~32 MB) however many candidates there are.
  const std::size_t chunk = std::max<std::size_t>(1, (1u << 20) / m);
  std::vector<Eigen::Vector4f> o, d;
  for (std::size_t c0 = 0; c0 < cands.size(); c0 += chunk) {
    const std::size_t c1 = std::min(cands.size(), c0 + chunk);
    o.clear();
    d.clear();
    o.reserve((c1 - c0) * m);
    d.reserve((c1 - c0) * m);
    for (std::size_t c = c0; c < c1; ++c) {
      const Eigen::Matrix3f R = cands[c].rotation().cast<float>();
      const Eigen::Vector3f t = cands[c].translation().cast<float>();
      for (std::size_t i = 0; i < m; ++i) {
        o.emplace_back(t.x(), t.y(), t.z(), 1.f);
        const Eigen::Vector3f w = R * rays.dirs[i];
        d.emplace_back(w.x(), w.y(), w.z(), 0.f);
      }
    }
    const ScanResult res = scanner.castRays(o, d, min_range_m, max_range_m);
    for (std::size_t c = c0; c < c1; ++c) {
      std::size_t agree = 0;
      for (std::size_t i = 0; i < m; ++i) {
        const std::size_t k = (c - c0) * m + i;
        if (res.hit[k] && std::abs(res.range_m[k] - rays.ranges[i]) < tol_m) ++agree;
      }
      scores[c] = double(agree) / double(m);
    }
  }
  return scores;
}

std::vector<Scored> topK(const std::vector<Pose3>& cands, const std::vector<double>& scores, std::size_t k, double sep) {
  std::vector<std::size_t> idx(cands.size());
  std::iota(idx.begin(), idx.end(), 0);
  std::stable_sort(idx.begin(), idx.end(), [&](std::size_t a, std::size_t b) { return scores[a] > scores[b]; });
  std::vector<Scored> out;
  for (std::size_t i : idx) {
    if (out.size() >= k) break;
    bool near = false;
    for (const auto& o : out) {
      const Pose3 d = o.T.inverse() * cands[i];
      if (d.translation().norm() < sep && rotationAngle(d) < 5.0 * M_PI / 180.0) {
        near = true;
        break;
      }
    }
    if (!near) out.push_back({cands[i], scores[i]});
  }
  return out;
}

}  // namespace vdbloc::search
