#include "vdbloc/mapping/hough_planes.hpp"

#include <Eigen/Eigenvalues>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <limits>
#include <numeric>
#include <random>
#include <sstream>
#include <unordered_map>

#include "mapping/voxel_hash.hpp"
#include "vdbloc/core/errors.hpp"
#include "vdbloc/io/atomic_file.hpp"

namespace vdbloc {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

using Clock = std::chrono::steady_clock;
double msSince(Clock::time_point t) { return std::chrono::duration<double, std::milli>(Clock::now() - t).count(); }

void checkSettings(const HoughPlaneSettings& s) {
  auto bad = [](const std::string& w) { throw InvalidInput("HoughPlaneSettings: " + w); };
  if (!(s.voxel_m >= 0) || !std::isfinite(s.voxel_m)) bad("voxel_m must be >= 0");
  if (!(s.section_size_m > 0) || !std::isfinite(s.section_size_m)) bad("section_size_m must be > 0");
  if (!(s.section_overlap >= 0 && s.section_overlap <= 0.75)) bad("section_overlap must be in [0, 0.75]");
  if (!(s.angle_step_deg >= 0.5 && s.angle_step_deg <= 30)) bad("angle_step_deg must be in [0.5, 30]");
  if (!(s.distance_step_m > 0)) bad("distance_step_m must be > 0");
  if (s.section_size_m / s.distance_step_m > 20000) bad("section_size_m / distance_step_m is too large");
  if (s.max_votes_per_section < 10 || s.max_votes_per_section > 60000) bad("max_votes_per_section must be in [10, 60000]");
  if (s.min_points < 3) bad("min_points must be >= 3");
  if (!(s.inlier_distance_m > 0)) bad("inlier_distance_m must be > 0");
  if (s.max_planes_per_section < 1) bad("max_planes_per_section must be >= 1");
  if (!(s.merge_angle_deg >= 0) || !(s.merge_distance_m >= 0)) bad("merge thresholds must be >= 0");
  if (!(s.patch_cell_m > 0)) bad("patch_cell_m must be > 0");
  if (!(s.simplify_m >= 0)) bad("simplify_m must be >= 0");
}

/// Upper-hemisphere convention: z > 0, or z == 0 and y > 0, or z == y == 0 and x > 0.
void canonical(Eigen::Vector3d& n, double& d) {
  const bool flip = n.z() < 0 || (n.z() == 0 && (n.y() < 0 || (n.y() == 0 && n.x() < 0)));
  if (flip) {
    n = -n;
    d = -d;
  }
}

struct Fit {
  Eigen::Vector3d n = Eigen::Vector3d::UnitZ();
  double d = 0;
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  bool ok = false;
};

template <typename Idx, typename Get>
Fit fitPlane(const std::vector<Idx>& idx, Get&& get) {
  Fit f;
  if (idx.size() < 3) return f;
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (auto i : idx) c += get(i);
  c /= static_cast<double>(idx.size());
  Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
  for (auto i : idx) {
    const Eigen::Vector3d q = get(i) - c;
    C += q * q.transpose();
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(C);
  if (es.info() != Eigen::Success) return f;
  f.n = es.eigenvectors().col(0).normalized();
  f.centroid = c;
  f.d = f.n.dot(c);
  canonical(f.n, f.d);
  f.ok = f.n.allFinite();
  return f;
}

/// Snaps a normal to horizontal / vertical; false if it is neither within the tolerance.
bool snapOrientation(Eigen::Vector3d& n, double tol_rad) {
  if (std::abs(n.z()) >= std::cos(tol_rad)) {
    n = Eigen::Vector3d(0, 0, n.z() > 0 ? 1 : -1);
    return true;
  }
  if (std::abs(n.z()) <= std::sin(tol_rad)) {
    n.z() = 0;
    n.normalize();
    return true;
  }
  return false;
}

struct Accumulator {
  std::vector<float> nx, ny, nz;  // cell normals (SoA)
  std::size_t cells() const { return nx.size(); }
};

Accumulator makeBall(double step_rad, PlaneOrientation o) {
  Accumulator a;
  auto add = [&](double th, double ph) {
    a.nx.push_back(static_cast<float>(std::sin(th) * std::cos(ph)));
    a.ny.push_back(static_cast<float>(std::sin(th) * std::sin(ph)));
    a.nz.push_back(static_cast<float>(std::cos(th)));
  };
  const int nth = std::max(1, static_cast<int>(std::lround(0.5 * kPi / step_rad)));
  for (int i = 0; i <= nth; ++i) {
    const double th = 0.5 * kPi * i / nth;
    if (o == PlaneOrientation::VerticalHorizontal && i != 0 && i != nth) continue;
    if (i == 0) {
      add(0.0, 0.0);
      continue;
    }
    const int nph = std::max(1, static_cast<int>(std::lround(2.0 * kPi * std::sin(th) / step_rad)));
    for (int j = 0; j < nph; ++j) {
      const double ph = 2.0 * kPi * j / nph;
      if (i == nth && ph >= kPi - 1e-9) continue;  // equator: phi and phi + pi are the same plane
      add(th, ph);
    }
  }
  return a;
}

struct SectionPlane {
  Eigen::Vector3d n;
  double d;
  Eigen::Vector3d centroid;
  std::vector<std::uint32_t> inliers;  // indices into the voxel points
  std::size_t section;
};

struct Section {
  detail::VoxelKey key;
  std::vector<std::uint32_t> pts;
};

std::vector<SectionPlane> processSection(const Section& sec, std::size_t sec_id, const std::vector<Eigen::Vector3f>& P,
                                         const Eigen::Vector3d& center, const Accumulator& ball,
                                         const HoughPlaneSettings& s) {
  std::vector<SectionPlane> out;
  const std::size_t n = sec.pts.size();
  const double R = 0.5 * std::sqrt(3.0) * s.section_size_m;
  const double inv_dd = 1.0 / s.distance_step_m;
  const int nd = static_cast<int>(std::ceil(2.0 * R * inv_dd)) + 1;
  std::vector<Eigen::Vector3f> q(n);
  for (std::size_t i = 0; i < n; ++i) q[i] = (P[sec.pts[i]].cast<double>() - center).cast<float>();
  // vote sample
  std::vector<std::uint32_t> sample(n);
  std::iota(sample.begin(), sample.end(), 0u);
  const std::size_t ns = std::min<std::size_t>(n, static_cast<std::size_t>(s.max_votes_per_section));
  if (ns < n) {
    std::mt19937_64 rng(s.seed ^ (0x9E3779B97F4A7C15ull * (sec_id + 1)));
    for (std::size_t i = 0; i < ns; ++i) {
      std::uniform_int_distribution<std::size_t> u(i, n - 1);
      std::swap(sample[i], sample[u(rng)]);
    }
    sample.resize(ns);
  }
  std::vector<float> sx(ns), sy(ns), sz(ns);
  for (std::size_t i = 0; i < ns; ++i) {
    sx[i] = q[sample[i]].x();
    sy[i] = q[sample[i]].y();
    sz[i] = q[sample[i]].z();
  }
  const std::size_t cells = ball.cells();
  std::vector<std::uint16_t> acc(cells * static_cast<std::size_t>(nd), 0);
  const float fR = static_cast<float>(R), finv = static_cast<float>(inv_dd);
  // cell-major voting: one accumulator row stays in L1 while all samples vote into it
  // bins are computed in a vectorisable loop, then scattered
  std::vector<std::uint32_t> bins(ns);
  const std::uint32_t last = static_cast<std::uint32_t>(nd - 1);
  auto binRow = [&](std::size_t c, const std::size_t* which, std::size_t count) {
    const float ax = ball.nx[c] * finv, ay = ball.ny[c] * finv, az = ball.nz[c] * finv, off = fR * finv;
    if (which) {
      for (std::size_t k = 0; k < count; ++k) {
        const std::size_t i = which[k];
        // |n . q| <= R inside a section; the unsigned min guards rounding (a negative int wraps high)
        bins[k] = std::min(static_cast<std::uint32_t>(static_cast<int>(ax * sx[i] + ay * sy[i] + az * sz[i] + off)), last);
      }
    } else {
      for (std::size_t i = 0; i < count; ++i)
        bins[i] = std::min(static_cast<std::uint32_t>(static_cast<int>(ax * sx[i] + ay * sy[i] + az * sz[i] + off)), last);
    }
  };
  for (std::size_t c = 0; c < cells; ++c) {
    std::uint16_t* row = acc.data() + c * static_cast<std::size_t>(nd);
    binRow(c, nullptr, ns);
    for (std::size_t i = 0; i < ns; ++i) ++row[bins[i]];
  }
  // peak threshold: a plane of min_points inliers gets about min_points * ns / n votes, spread
  // over about two d bins
  const double thr = std::max(6.0, 0.5 * s.min_points * static_cast<double>(ns) / static_cast<double>(n));
  std::vector<char> used(n, 0), sample_alive(ns, 1);
  std::vector<std::uint32_t> local_of_sample(ns);
  for (std::size_t i = 0; i < ns; ++i) local_of_sample[i] = sample[i];
  const double inl = s.inlier_distance_m;
  const double tol0 = 1.5 * s.distance_step_m;
  auto getq = [&](std::uint32_t i) { return q[i].cast<double>(); };
  // Lazy peak search: rowmax[c] is an upper bound of row c's maximum (votes only ever decrease);
  // the top bound is re-evaluated until it is exact, which is then the global maximum.
  const std::size_t und = static_cast<std::size_t>(nd);
  std::vector<std::uint16_t> rowmax(cells);
  for (std::size_t c = 0; c < cells; ++c) rowmax[c] = *std::max_element(acc.begin() + static_cast<std::ptrdiff_t>(c * und),
                                                                       acc.begin() + static_cast<std::ptrdiff_t>((c + 1) * und));
  auto findPeak = [&]() -> std::size_t {
    while (true) {
      const std::size_t c = static_cast<std::size_t>(std::max_element(rowmax.begin(), rowmax.end()) - rowmax.begin());
      const auto row = acc.begin() + static_cast<std::ptrdiff_t>(c * und);
      const auto m = std::max_element(row, row + nd);
      if (*m == rowmax[c]) return static_cast<std::size_t>(m - acc.begin());
      rowmax[c] = *m;
    }
  };
  int attempts = 0;
  while (static_cast<int>(out.size()) < s.max_planes_per_section && attempts < 4 * s.max_planes_per_section) {
    ++attempts;
    const std::size_t flat = findPeak();
    const auto it = acc.begin() + static_cast<std::ptrdiff_t>(flat);
    if (*it < thr) break;
    const std::size_t c = flat / und;
    const int b = static_cast<int>(flat % und);
    Eigen::Vector3d nrm(ball.nx[c], ball.ny[c], ball.nz[c]);
    double d = (b + 0.5) * s.distance_step_m - R;
    std::vector<std::uint32_t> in;
    Fit f;
    bool ok = true;
    for (double tol : {tol0, std::max(2.0 * inl, 0.5 * tol0), inl}) {
      in.clear();
      for (std::uint32_t i = 0; i < n; ++i)
        if (!used[i] && std::abs(nrm.dot(getq(i)) - d) <= tol) in.push_back(i);
      if (in.size() < static_cast<std::size_t>(s.min_points)) {
        ok = false;
        break;
      }
      f = fitPlane(in, getq);
      if (!f.ok) {
        ok = false;
        break;
      }
      nrm = f.n;
      d = f.d;
    }
    if (ok && s.orientation == PlaneOrientation::VerticalHorizontal) {
      ok = snapOrientation(nrm, s.orientation_tolerance_deg * kDeg);
      if (ok) {
        d = nrm.dot(f.centroid);
        canonical(nrm, d);
      }
    }
    if (ok) {
      in.clear();
      for (std::uint32_t i = 0; i < n; ++i)
        if (!used[i] && std::abs(nrm.dot(getq(i)) - d) <= inl) in.push_back(i);
      ok = in.size() >= static_cast<std::size_t>(s.min_points);
    }
    if (!ok) {
      *it = 0;  // suppress this cell and look at the next peak
      continue;
    }
    for (auto i : in) used[i] = 1;
    std::vector<std::size_t> gone;
    for (std::size_t k = 0; k < ns; ++k)
      if (sample_alive[k] && used[local_of_sample[k]]) {
        sample_alive[k] = 0;
        gone.push_back(k);
      }
    // cell-major de-voting (one accumulator row at a time, like the voting)
    for (std::size_t cc = 0; cc < cells; ++cc) {
      std::uint16_t* row = acc.data() + cc * und;
      binRow(cc, gone.data(), gone.size());
      for (std::size_t k = 0; k < gone.size(); ++k) --row[bins[k]];
    }
    SectionPlane sp;
    sp.n = nrm;
    sp.d = d + nrm.dot(center);
    Eigen::Vector3d cen = Eigen::Vector3d::Zero();
    sp.inliers.reserve(in.size());
    for (auto i : in) {
      sp.inliers.push_back(sec.pts[i]);
      cen += P[sec.pts[i]].cast<double>();
    }
    sp.centroid = cen / static_cast<double>(in.size());
    sp.section = sec_id;
    out.push_back(std::move(sp));
  }
  return out;
}

// ---- 2D polygon helpers ---------------------------------------------------------------------
using V2 = Eigen::Vector2d;

double cross2(const V2& o, const V2& a, const V2& b) { return (a - o).x() * (b - o).y() - (a - o).y() * (b - o).x(); }

std::vector<V2> convexHull(std::vector<V2> p) {
  std::sort(p.begin(), p.end(), [](const V2& a, const V2& b) { return a.x() < b.x() || (a.x() == b.x() && a.y() < b.y()); });
  p.erase(std::unique(p.begin(), p.end()), p.end());
  if (p.size() < 3) return p;
  std::vector<V2> h(2 * p.size());
  std::size_t k = 0;
  for (std::size_t i = 0; i < p.size(); ++i) {
    while (k >= 2 && cross2(h[k - 2], h[k - 1], p[i]) <= 0) --k;
    h[k++] = p[i];
  }
  for (std::size_t i = p.size() - 1, t = k + 1; i > 0; --i) {
    while (k >= t && cross2(h[k - 2], h[k - 1], p[i - 1]) <= 0) --k;
    h[k++] = p[i - 1];
  }
  h.resize(k - 1);
  return h;  // counter-clockwise
}

double signedArea(const std::vector<V2>& p) {
  double a = 0;
  for (std::size_t i = 0; i < p.size(); ++i) {
    const V2& u = p[i];
    const V2& v = p[(i + 1) % p.size()];
    a += u.x() * v.y() - v.x() * u.y();
  }
  return 0.5 * a;
}

double segDist(const V2& p, const V2& a, const V2& b) {
  const V2 ab = b - a;
  const double l2 = ab.squaredNorm();
  const double t = l2 > 0 ? std::clamp((p - a).dot(ab) / l2, 0.0, 1.0) : 0.0;
  return (a + t * ab - p).norm();
}

void dpRec(const std::vector<V2>& p, std::size_t i, std::size_t j, double eps, std::vector<char>& keep) {
  if (j <= i + 1) return;
  double best = -1;
  std::size_t bi = i;
  for (std::size_t k = i + 1; k < j; ++k) {
    const double dd = segDist(p[k], p[i], p[j]);
    if (dd > best) {
      best = dd;
      bi = k;
    }
  }
  if (best > eps) {
    keep[bi] = 1;
    dpRec(p, i, bi, eps, keep);
    dpRec(p, bi, j, eps, keep);
  }
}

std::vector<V2> simplifyClosed(const std::vector<V2>& p, double eps) {
  if (p.size() < 4 || eps <= 0) return p;
  std::size_t far = 0;
  double fd = -1;
  for (std::size_t i = 1; i < p.size(); ++i)
    if ((p[i] - p[0]).norm() > fd) {
      fd = (p[i] - p[0]).norm();
      far = i;
    }
  std::vector<V2> q(p.begin(), p.end());
  q.push_back(p[0]);
  std::vector<char> keep(q.size(), 0);
  keep[0] = keep[far] = keep[q.size() - 1] = 1;
  dpRec(q, 0, far, eps, keep);
  dpRec(q, far, q.size() - 1, eps, keep);
  std::vector<V2> out;
  for (std::size_t i = 0; i + 1 < q.size(); ++i)
    if (keep[i]) out.push_back(q[i]);
  return out;
}

bool pointInTri(const V2& p, const V2& a, const V2& b, const V2& c) {
  return cross2(a, b, p) >= 0 && cross2(b, c, p) >= 0 && cross2(c, a, p) >= 0;
}

/// Ear clipping of a simple counter-clockwise polygon; false if it is not simple.
bool earClip(const std::vector<V2>& p, std::vector<std::array<std::uint32_t, 3>>& tris) {
  tris.clear();
  std::vector<std::uint32_t> v(p.size());
  std::iota(v.begin(), v.end(), 0u);
  std::size_t guard = 0;
  while (v.size() > 3) {
    bool found = false;
    for (std::size_t i = 0; i < v.size(); ++i) {
      const std::uint32_t a = v[(i + v.size() - 1) % v.size()], b = v[i], c = v[(i + 1) % v.size()];
      const double cr = cross2(p[a], p[b], p[c]);
      if (cr <= 1e-12) continue;
      bool empty = true;
      for (std::uint32_t k : v) {
        if (k == a || k == b || k == c) continue;
        if (pointInTri(p[k], p[a], p[b], p[c])) {
          empty = false;
          break;
        }
      }
      if (!empty) continue;
      tris.push_back({a, b, c});
      v.erase(v.begin() + static_cast<std::ptrdiff_t>(i));
      found = true;
      break;
    }
    if (!found || ++guard > 4 * p.size()) return false;
  }
  if (v.size() == 3) tris.push_back({v[0], v[1], v[2]});
  return true;
}

/// Outer boundary (counter-clockwise, grid-corner coordinates) of an 8-connected cell set.
std::vector<V2> traceOuter(const std::vector<char>& mask, int W, int H) {
  struct E {
    int x0, y0, x1, y1;
  };
  std::vector<E> edges;
  auto at = [&](int x, int y) { return x >= 0 && y >= 0 && x < W && y < H && mask[static_cast<std::size_t>(y) * W + x]; };
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      if (!at(x, y)) continue;
      if (!at(x, y - 1)) edges.push_back({x, y, x + 1, y});
      if (!at(x + 1, y)) edges.push_back({x + 1, y, x + 1, y + 1});
      if (!at(x, y + 1)) edges.push_back({x + 1, y + 1, x, y + 1});
      if (!at(x - 1, y)) edges.push_back({x, y + 1, x, y});
    }
  std::unordered_multimap<long long, std::size_t> from;
  auto vid = [&](int x, int y) { return static_cast<long long>(y) * (W + 1) + x; };
  for (std::size_t i = 0; i < edges.size(); ++i) from.emplace(vid(edges[i].x0, edges[i].y0), i);
  std::vector<char> done(edges.size(), 0);
  std::vector<V2> best;
  double best_area = 0;
  for (std::size_t s0 = 0; s0 < edges.size(); ++s0) {
    if (done[s0]) continue;
    std::vector<V2> loop;
    std::size_t e = s0;
    while (!done[e]) {
      done[e] = 1;
      loop.emplace_back(edges[e].x0, edges[e].y0);
      const int dx = edges[e].x1 - edges[e].x0, dy = edges[e].y1 - edges[e].y0;
      auto range = from.equal_range(vid(edges[e].x1, edges[e].y1));
      std::size_t next = e;
      int best_turn = 3;
      for (auto it = range.first; it != range.second; ++it) {
        if (done[it->second]) continue;
        const E& c = edges[it->second];
        const int cx = c.x1 - c.x0, cy = c.y1 - c.y0;
        const int cr = dx * cy - dy * cx;  // < 0 right turn, 0 straight, > 0 left
        if (cr < best_turn) {
          best_turn = cr;
          next = it->second;
        }
      }
      if (next == e) break;
      e = next;
    }
    const double a = signedArea(loop);
    if (a > best_area) {
      best_area = a;
      best = std::move(loop);
    }
  }
  // drop collinear vertices
  std::vector<V2> out;
  for (std::size_t i = 0; i < best.size(); ++i) {
    const V2& a = best[(i + best.size() - 1) % best.size()];
    const V2& c = best[(i + 1) % best.size()];
    if (std::abs(cross2(a, best[i], c)) > 1e-9) out.push_back(best[i]);
  }
  return out;
}

struct MergedPlane {
  Eigen::Vector3d n;
  double d;
  Eigen::Vector3d centroid;
  double weight;
  std::vector<std::uint32_t> inliers;
};

void makePatches(const MergedPlane& mp, int plane_id, const std::vector<Eigen::Vector3f>& P, const HoughPlaneSettings& s,
                 std::vector<PlanarPatch>& out, std::vector<std::uint32_t>& covered) {
  const Eigen::Vector3d n = mp.n;
  Eigen::Vector3d u = std::abs(n.z()) < 0.9 ? Eigen::Vector3d::UnitZ().cross(n) : Eigen::Vector3d::UnitX().cross(n);
  u.normalize();
  const Eigen::Vector3d v = n.cross(u);
  const Eigen::Vector3d o = mp.centroid - (n.dot(mp.centroid) - mp.d) * n;  // on the plane
  const std::size_t m = mp.inliers.size();
  std::vector<V2> uv(m);
  V2 lo(1e300, 1e300), hi(-1e300, -1e300);
  for (std::size_t i = 0; i < m; ++i) {
    const Eigen::Vector3d q = P[mp.inliers[i]].cast<double>() - o;
    uv[i] = V2(q.dot(u), q.dot(v));
    lo = lo.cwiseMin(uv[i]);
    hi = hi.cwiseMax(uv[i]);
  }
  const double cell = s.patch_cell_m;
  // one cell of margin so that the closing below and the contour never touch the border
  lo -= V2(cell, cell);
  const int W = static_cast<int>(std::floor((hi.x() - lo.x()) / cell)) + 2;
  const int H = static_cast<int>(std::floor((hi.y() - lo.y()) / cell)) + 2;
  if (static_cast<double>(W) * H > 5e7) return;  // absurdly spread plane: skip rather than exhaust memory
  std::vector<std::uint32_t> count(static_cast<std::size_t>(W) * H, 0);
  std::vector<std::int32_t> cell_of(m);
  for (std::size_t i = 0; i < m; ++i) {
    const int x = static_cast<int>((uv[i].x() - lo.x()) / cell), y = static_cast<int>((uv[i].y() - lo.y()) / cell);
    cell_of[i] = y * W + x;
    ++count[static_cast<std::size_t>(cell_of[i])];
  }
  // closing (dilate, erode) with a 3x3 element fills one-cell gaps between scan lines
  std::vector<char> occ(count.size()), dil(count.size(), 0);
  for (std::size_t i = 0; i < count.size(); ++i) occ[i] = count[i] > 0;
  std::vector<char> clo = occ;  // border cells (rounding) keep their own occupancy
  for (int y = 1; y + 1 < H; ++y)
    for (int x = 1; x + 1 < W; ++x) {
      bool any = false;
      for (int dy = -1; dy <= 1 && !any; ++dy)
        for (int dx = -1; dx <= 1 && !any; ++dx) any = occ[static_cast<std::size_t>(y + dy) * W + x + dx];
      dil[static_cast<std::size_t>(y) * W + x] = any;
    }
  for (int y = 1; y + 1 < H; ++y)
    for (int x = 1; x + 1 < W; ++x) {
      bool all = true;
      for (int dy = -1; dy <= 1 && all; ++dy)
        for (int dx = -1; dx <= 1 && all; ++dx) all = dil[static_cast<std::size_t>(y + dy) * W + x + dx];
      clo[static_cast<std::size_t>(y) * W + x] = all || occ[static_cast<std::size_t>(y) * W + x];
    }
  // 8-connected components
  std::vector<std::int32_t> comp(count.size(), -1);
  std::vector<std::vector<std::int32_t>> comps;
  for (std::size_t st = 0; st < clo.size(); ++st) {
    if (!clo[st] || comp[st] >= 0) continue;
    const std::int32_t id = static_cast<std::int32_t>(comps.size());
    comps.emplace_back();
    std::vector<std::int32_t> stack{static_cast<std::int32_t>(st)};
    comp[st] = id;
    while (!stack.empty()) {
      const std::int32_t c = stack.back();
      stack.pop_back();
      comps[static_cast<std::size_t>(id)].push_back(c);
      const int cx = c % W, cy = c / W;
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const int x = cx + dx, y = cy + dy;
          if (x < 0 || y < 0 || x >= W || y >= H) continue;
          const std::size_t k = static_cast<std::size_t>(y) * W + x;
          if (clo[k] && comp[k] < 0) {
            comp[k] = id;
            stack.push_back(static_cast<std::int32_t>(k));
          }
        }
    }
  }
  std::vector<std::vector<std::uint32_t>> comp_pts(comps.size());
  for (std::size_t i = 0; i < m; ++i) comp_pts[static_cast<std::size_t>(comp[static_cast<std::size_t>(cell_of[i])])].push_back(static_cast<std::uint32_t>(i));
  for (std::size_t ci = 0; ci < comps.size(); ++ci) {
    const double area = static_cast<double>(comps[ci].size()) * cell * cell;
    if (area < s.min_patch_area_m2 || comp_pts[ci].size() < static_cast<std::size_t>(std::max(3, s.min_patch_points))) continue;
    // a surface fills its raster; scattered points that happen to lie in the plane (clutter,
    // vegetation) leave most closed cells empty
    std::size_t filled = 0;
    for (auto c : comps[ci]) filled += occ[static_cast<std::size_t>(c)] ? 1 : 0;
    const double fill = static_cast<double>(filled) / static_cast<double>(comps[ci].size());
    if (fill < s.min_fill_ratio) continue;
    std::vector<V2> poly, mesh;
    std::vector<std::array<std::uint32_t, 3>> tris;
    bool mesh_is_poly = true;
    if (s.concave) {
      int x0 = W, y0 = H, x1 = 0, y1 = 0;
      for (auto c : comps[ci]) {
        x0 = std::min(x0, c % W);
        x1 = std::max(x1, c % W);
        y0 = std::min(y0, c / W);
        y1 = std::max(y1, c / W);
      }
      const int w = x1 - x0 + 1, h = y1 - y0 + 1;
      std::vector<char> mask(static_cast<std::size_t>(w) * h, 0);
      for (auto c : comps[ci]) mask[static_cast<std::size_t>(c / W - y0) * w + (c % W - x0)] = 1;
      const std::vector<V2> raw = traceOuter(mask, w, h);
      std::vector<V2> raw_m = raw;
      for (auto& p : raw_m) p = lo + cell * (p + V2(x0, y0));
      // simplified boundary, then half the tolerance, then the raw staircase; if none is a simple
      // polygon, triangulate the raster (row runs of cells) and keep the simplified outline
      bool done = false;
      for (double eps : {s.simplify_m, 0.5 * s.simplify_m, 0.0}) {
        poly = simplifyClosed(raw_m, eps);
        if (poly.size() >= 3 && signedArea(poly) > 0 && earClip(poly, tris)) {
          done = true;
          break;
        }
      }
      if (!done && !raw_m.empty()) {
        poly = simplifyClosed(raw_m, s.simplify_m);
        tris.clear();
        mesh.clear();
        mesh_is_poly = false;
        for (int yy = 0; yy < h; ++yy) {
          int xx = 0;
          while (xx < w) {
            if (!mask[static_cast<std::size_t>(yy) * w + xx]) {
              ++xx;
              continue;
            }
            const int xs = xx;
            while (xx < w && mask[static_cast<std::size_t>(yy) * w + xx]) ++xx;
            const std::uint32_t b = static_cast<std::uint32_t>(mesh.size());
            mesh.push_back(lo + cell * V2(x0 + xs, y0 + yy));
            mesh.push_back(lo + cell * V2(x0 + xx, y0 + yy));
            mesh.push_back(lo + cell * V2(x0 + xx, y0 + yy + 1));
            mesh.push_back(lo + cell * V2(x0 + xs, y0 + yy + 1));
            tris.push_back({b, b + 1, b + 2});
            tris.push_back({b, b + 2, b + 3});
          }
        }
      }
    }
    if (poly.size() < 3 || (mesh_is_poly && tris.empty())) {
      std::vector<V2> pts;
      for (auto i : comp_pts[ci]) pts.push_back(uv[i]);
      poly = convexHull(pts);
      if (poly.size() < 3) continue;
      tris.clear();
      mesh_is_poly = true;
      for (std::uint32_t k = 1; k + 1 < poly.size(); ++k) tris.push_back({0u, k, k + 1});
    }
    PlanarPatch pp;
    pp.normal = n;
    pp.d = mp.d;
    pp.plane_id = plane_id;
    pp.area_m2 = area;
    pp.polygon_area_m2 = signedArea(poly);
    for (const auto& p : poly) pp.polygon.push_back(o + p.x() * u + p.y() * v);
    pp.mesh_is_polygon = mesh_is_poly;
    if (mesh_is_poly) pp.mesh_vertices = pp.polygon;
    else
      for (const auto& p : mesh) pp.mesh_vertices.push_back(o + p.x() * u + p.y() * v);
    pp.triangles = std::move(tris);
    double sq = 0;
    for (auto i : comp_pts[ci]) {
      const Eigen::Vector3d x = P[mp.inliers[i]].cast<double>();
      pp.centroid += x;
      const double r = n.dot(x) - mp.d;
      sq += r * r;
    }
    pp.num_points = comp_pts[ci].size();
    for (auto i : comp_pts[ci]) covered.push_back(mp.inliers[i]);
    pp.centroid /= static_cast<double>(pp.num_points);
    pp.rms_m = std::sqrt(sq / static_cast<double>(pp.num_points));
    out.push_back(std::move(pp));
  }
}

}  // namespace

std::size_t PlaneMap::modelBytes() const {
  std::size_t b = 0;
  for (const auto& p : patches)
    b += 4 * sizeof(float) + p.polygon.size() * 3 * sizeof(float) + (p.mesh_is_polygon ? 0 : p.mesh_vertices.size() * 3 * sizeof(float)) +
         p.triangles.size() * 3 * sizeof(std::uint32_t);
  return b;
}

PlaneMap extractPlanes(const PointCloud& cloud, const HoughPlaneSettings& s) {
  checkSettings(s);
  const auto t_total = Clock::now();
  PlaneMap map;
  // ---- voxel reduction ------------------------------------------------------------------
  auto t = Clock::now();
  std::vector<Eigen::Vector3f> P;
  {
    std::vector<Eigen::Vector3f> finite;
    finite.reserve(cloud.size());
    for (const auto& p : cloud.points)
      if (p.head<3>().allFinite()) finite.push_back(p.head<3>());
    map.input_points = finite.size();
    if (finite.empty()) throw InvalidInput("extractPlanes: the cloud has no finite point");
    if (s.voxel_m > 0) {
      const double inv = 1.0 / s.voxel_m;
      for (const auto& p : finite)
        if (std::abs(p.x()) * inv > 2e9 || std::abs(p.y()) * inv > 2e9 || std::abs(p.z()) * inv > 2e9)
          throw InvalidInput("extractPlanes: coordinates too large for voxel_m (wrong units?)");
      std::unordered_map<detail::VoxelKey, std::pair<Eigen::Vector3d, std::uint32_t>, detail::VoxelKeyHash> vox;
      vox.reserve(finite.size());
      std::vector<detail::VoxelKey> order;
      for (const auto& p : finite) {
        const auto k = detail::voxelKey(p, inv);
        auto [it, fresh] = vox.try_emplace(k, Eigen::Vector3d::Zero(), 0u);
        if (fresh) order.push_back(k);
        it->second.first += p.cast<double>();
        ++it->second.second;
      }
      P.reserve(order.size());
      for (const auto& k : order) {
        const auto& v = vox[k];
        P.push_back((v.first / v.second).cast<float>());
      }
    } else {
      P = std::move(finite);
    }
  }
  map.voxel_points = P.size();
  map.milliseconds["voxel"] = msSince(t);
  // ---- sections -------------------------------------------------------------------------
  t = Clock::now();
  Eigen::Vector3f lo = P[0], hi = P[0];
  for (const auto& p : P) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const double S = s.section_size_m, stride = S * (1.0 - s.section_overlap);
  int nsec[3];
  for (int a = 0; a < 3; ++a) {
    const double ext = hi[a] - lo[a];
    nsec[a] = ext <= S ? 1 : static_cast<int>(std::ceil((ext - S) / stride)) + 1;
  }
  if (static_cast<double>(nsec[0]) * nsec[1] * nsec[2] > 5e7) throw InvalidInput("extractPlanes: too many sections (cloud extent vs section_size_m)");
  std::unordered_map<detail::VoxelKey, std::vector<std::uint32_t>, detail::VoxelKeyHash> secmap;
  for (std::uint32_t i = 0; i < P.size(); ++i) {
    int r0[3], r1[3];
    for (int a = 0; a < 3; ++a) {
      const double rel = P[i][a] - lo[a];
      r0[a] = std::max(0, static_cast<int>(std::ceil((rel - S) / stride)));
      r1[a] = std::min(nsec[a] - 1, static_cast<int>(std::floor(rel / stride)));
      if (r1[a] < r0[a]) r1[a] = r0[a];
    }
    for (int z = r0[2]; z <= r1[2]; ++z)
      for (int y = r0[1]; y <= r1[1]; ++y)
        for (int x = r0[0]; x <= r1[0]; ++x) secmap[detail::VoxelKey{x, y, z}].push_back(i);
  }
  std::vector<Section> sections;
  for (auto& [k, v] : secmap)
    if (v.size() >= static_cast<std::size_t>(s.min_points)) sections.push_back(Section{k, std::move(v)});
  std::sort(sections.begin(), sections.end(), [](const Section& a, const Section& b) {
    return std::tie(a.key.z, a.key.y, a.key.x) < std::tie(b.key.z, b.key.y, b.key.x);
  });
  map.sections = sections.size();
  map.milliseconds["sections"] = msSince(t);
  // ---- vote per section -----------------------------------------------------------------
  t = Clock::now();
  const Accumulator ball = makeBall(s.angle_step_deg * kDeg, s.orientation);
  std::vector<std::vector<SectionPlane>> per(sections.size());
  tbb::task_arena arena(s.num_threads > 0 ? s.num_threads : tbb::task_arena::automatic);
  arena.execute([&] {
    tbb::parallel_for(std::size_t(0), sections.size(), [&](std::size_t i) {
      const auto& k = sections[i].key;
      const Eigen::Vector3d c = lo.cast<double>() + Eigen::Vector3d(k.x * stride + 0.5 * S, k.y * stride + 0.5 * S, k.z * stride + 0.5 * S);
      per[i] = processSection(sections[i], i, P, c, ball, s);
    });
  });
  std::vector<SectionPlane> planes;
  for (auto& v : per)
    for (auto& p : v) planes.push_back(std::move(p));
  map.section_planes = planes.size();
  map.milliseconds["vote"] = msSince(t);
  // ---- merge ----------------------------------------------------------------------------
  t = Clock::now();
  std::stable_sort(planes.begin(), planes.end(), [](const SectionPlane& a, const SectionPlane& b) { return a.inliers.size() > b.inliers.size(); });
  std::vector<MergedPlane> merged;
  const double cos_merge = std::cos(s.merge_angle_deg * kDeg);
  for (auto& p : planes) {
    MergedPlane* into = nullptr;
    double sign = 1;
    for (auto& m : merged) {
      const double c = m.n.dot(p.n);
      if (std::abs(c) < cos_merge) continue;
      if (std::abs(m.n.dot(p.centroid) - m.d) > s.merge_distance_m) continue;
      into = &m;
      sign = c < 0 ? -1 : 1;
      break;
    }
    const double w = static_cast<double>(p.inliers.size());
    if (!into) {
      merged.push_back(MergedPlane{p.n, p.d, p.centroid, w, std::move(p.inliers)});
      continue;
    }
    // size-weighted average of normal, offset and centroid
    const double W = into->weight;
    into->n = (W * into->n + w * sign * p.n).normalized();
    into->d = (W * into->d + w * sign * p.d) / (W + w);
    into->centroid = (W * into->centroid + w * p.centroid) / (W + w);
    into->weight = W + w;
    into->inliers.insert(into->inliers.end(), p.inliers.begin(), p.inliers.end());
  }
  // de-duplicate, keep the points within the inlier distance of the merged plane, refit
  auto getp = [&](std::uint32_t i) { return P[i].cast<double>(); };
  for (auto& m : merged) {
    std::sort(m.inliers.begin(), m.inliers.end());
    m.inliers.erase(std::unique(m.inliers.begin(), m.inliers.end()), m.inliers.end());
    std::vector<std::uint32_t> keep;
    for (auto i : m.inliers)
      if (std::abs(m.n.dot(getp(i)) - m.d) <= 1.5 * s.inlier_distance_m) keep.push_back(i);
    const Fit f = fitPlane(keep, getp);
    if (f.ok && f.n.dot(m.n) > cos_merge) {
      Eigen::Vector3d n = f.n;
      bool ok = true;
      if (s.orientation == PlaneOrientation::VerticalHorizontal) ok = snapOrientation(n, s.orientation_tolerance_deg * kDeg);
      if (ok) {
        double d = n.dot(f.centroid);
        canonical(n, d);
        m.n = n;
        m.d = d;
        m.centroid = f.centroid;
      }
    }
    m.inliers = std::move(keep);
  }
  // each point belongs to one plane only: the one it lies closest to (strips of a neighbouring
  // plane within the inlier distance of this one are not part of its patches)
  {
    std::vector<float> best(P.size(), std::numeric_limits<float>::infinity());
    std::vector<std::int32_t> owner(P.size(), -1);
    for (std::size_t k = 0; k < merged.size(); ++k)
      for (auto i : merged[k].inliers) {
        const float dd = static_cast<float>(std::abs(merged[k].n.dot(getp(i)) - merged[k].d));
        if (dd < best[i]) {
          best[i] = dd;
          owner[i] = static_cast<std::int32_t>(k);
        }
      }
    for (std::size_t k = 0; k < merged.size(); ++k) {
      auto& in = merged[k].inliers;
      in.erase(std::remove_if(in.begin(), in.end(), [&](std::uint32_t i) { return owner[i] != static_cast<std::int32_t>(k); }), in.end());
    }
  }
  map.merged_planes = merged.size();
  map.milliseconds["merge"] = msSince(t);
  // ---- patches --------------------------------------------------------------------------
  t = Clock::now();
  std::vector<std::vector<PlanarPatch>> pp(merged.size());
  std::vector<std::vector<std::uint32_t>> covered(merged.size());
  arena.execute([&] {
    tbb::parallel_for(std::size_t(0), merged.size(), [&](std::size_t i) {
      if (merged[i].inliers.size() >= 3) makePatches(merged[i], static_cast<int>(i), P, s, pp[i], covered[i]);
    });
  });
  std::vector<char> explained(P.size(), 0);
  for (const auto& c : covered)
    for (auto k : c) explained[k] = 1;
  map.explained_points = static_cast<std::size_t>(std::count(explained.begin(), explained.end(), 1));
  for (auto& v : pp)
    for (auto& p : v) map.patches.push_back(std::move(p));
  map.milliseconds["patches"] = msSince(t);
  map.milliseconds["total"] = msSince(t_total);
  return map;
}

// ---- export ---------------------------------------------------------------------------------
namespace {
std::array<int, 3> patchColour(int i) {
  std::mt19937 r(static_cast<unsigned>(i) * 2654435761u + 1u);
  std::uniform_int_distribution<int> u(40, 230);
  return {u(r), u(r), u(r)};
}
}  // namespace

void writePlanesPly(const std::string& path, const PlaneMap& map) {
  std::size_t nv = 0, nf = 0;
  for (const auto& p : map.patches) {
    nv += p.mesh_vertices.size();
    nf += p.triangles.size();
  }
  std::ostringstream o;
  o << "ply\nformat ascii 1.0\ncomment vdbloc planar map: " << map.patches.size() << " patches\n"
    << "element vertex " << nv << "\nproperty float x\nproperty float y\nproperty float z\n"
    << "property uchar red\nproperty uchar green\nproperty uchar blue\n"
    << "element face " << nf << "\nproperty list uchar int vertex_indices\nproperty int patch\nend_header\n";
  o.precision(7);
  for (std::size_t k = 0; k < map.patches.size(); ++k) {
    const auto c = patchColour(static_cast<int>(k));
    for (const auto& v : map.patches[k].mesh_vertices)
      o << static_cast<float>(v.x()) << ' ' << static_cast<float>(v.y()) << ' ' << static_cast<float>(v.z()) << ' ' << c[0]
        << ' ' << c[1] << ' ' << c[2] << '\n';
  }
  std::size_t base = 0;
  for (std::size_t k = 0; k < map.patches.size(); ++k) {
    for (const auto& t : map.patches[k].triangles)
      o << "3 " << base + t[0] << ' ' << base + t[1] << ' ' << base + t[2] << ' ' << k << '\n';
    base += map.patches[k].mesh_vertices.size();
  }
  writeFileAtomic(path, o.str());
}

void writePlanesObj(const std::string& path, const PlaneMap& map) {
  std::ostringstream o;
  o << "# vdbloc planar map: " << map.patches.size() << " patches (n . x = d per patch in the comments)\n";
  o.precision(7);
  std::size_t base = 1;
  for (std::size_t k = 0; k < map.patches.size(); ++k) {
    const auto& p = map.patches[k];
    o << "o patch_" << k << "\n# n " << p.normal.x() << ' ' << p.normal.y() << ' ' << p.normal.z() << " d " << p.d << '\n';
    for (const auto& v : p.mesh_vertices) o << "v " << v.x() << ' ' << v.y() << ' ' << v.z() << '\n';
    for (const auto& t : p.triangles) o << "f " << base + t[0] << ' ' << base + t[1] << ' ' << base + t[2] << '\n';
    std::size_t lb = base;  // boundary polyline: the polygon's vertices (appended when the mesh is the raster)
    base += p.mesh_vertices.size();
    if (!p.mesh_is_polygon) {
      for (const auto& v : p.polygon) o << "v " << v.x() << ' ' << v.y() << ' ' << v.z() << '\n';
      lb = base;
      base += p.polygon.size();
    }
    o << 'l';
    for (std::size_t i = 0; i < p.polygon.size(); ++i) o << ' ' << lb + i;
    o << ' ' << lb << '\n';
  }
  writeFileAtomic(path, o.str());
}

void writePlanes(const std::string& path, const PlaneMap& map) {
  auto ends = [&](const char* e) {
    const std::string x(e);
    if (path.size() < x.size()) return false;
    std::string tail = path.substr(path.size() - x.size());
    std::transform(tail.begin(), tail.end(), tail.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    return tail == x;
  };
  if (ends(".ply")) return writePlanesPly(path, map);
  if (ends(".obj")) return writePlanesObj(path, map);
  throw InvalidInput(path + ": unknown planar-map extension (use .ply or .obj)");
}

// ---- synthetic scene and evaluation -----------------------------------------------------------
PointCloud makePlaneScene(const PlaneSceneSettings& s, std::vector<PlaneRectangle>& truth) {
  if (!(s.point_spacing_m > 0) || !(s.noise_sigma_m >= 0) || !(s.clutter_ratio >= 0))
    throw InvalidInput("PlaneSceneSettings: spacing > 0, noise >= 0, clutter >= 0");
  truth.clear();
  auto rect = [&](Eigen::Vector3d c, Eigen::Vector3d hu, Eigen::Vector3d hv) { truth.push_back(PlaneRectangle{c, hu, hv}); };
  const Eigen::Vector3d X = Eigen::Vector3d::UnitX(), Y = Eigen::Vector3d::UnitY(), Z = Eigen::Vector3d::UnitZ();
  // two rooms 12 x 8 and 8 x 8, 3 m high
  rect({10, 4, 0}, 10 * X, 4 * Y);    // floor
  rect({10, 4, 3}, 10 * X, 4 * Y);    // ceiling
  rect({10, 0, 1.5}, 10 * X, 1.5 * Z);  // south wall
  rect({10, 8, 1.5}, 10 * X, 1.5 * Z);  // north wall
  rect({0, 4, 1.5}, 4 * Y, 1.5 * Z);   // west wall
  rect({20, 4, 1.5}, 4 * Y, 1.5 * Z);  // east wall
  rect({12, 4, 1.5}, 4 * Y, 1.5 * Z);  // shared wall
  if (s.tilted) {
    const double r = 15 * kDeg, a = 30 * kDeg;
    rect({4, 4, 2.0 * std::sin(r)}, 2.0 * Eigen::Vector3d(std::cos(r), 0, std::sin(r)), 1.0 * Y);  // ramp, 15 deg
    rect({10, 2, 3.5 + 2 * std::tan(a)}, 10 * X, (2.0 / std::cos(a)) * Eigen::Vector3d(0, std::cos(a), std::sin(a)));  // roof south
    rect({10, 6, 3.5 + 2 * std::tan(a)}, 10 * X, (2.0 / std::cos(a)) * Eigen::Vector3d(0, -std::cos(a), std::sin(a)));  // roof north
    const Eigen::Vector3d nb = Eigen::Vector3d(0.3, 0.5, 0.81).normalized();
    const Eigen::Vector3d bu = nb.cross(Z).normalized(), bv = nb.cross(bu);
    rect({16, 3, 1.2}, 1.2 * bu, 0.8 * bv);  // leaning board, arbitrary orientation
  }
  // Counted before sampling: a tiny spacing (planes --synthetic --spacing 1e-4) ran for hours, and
  // below ~1e-9 m the per-rectangle counts overflowed int.
  double total = 0;
  for (const auto& t : truth) total += std::ceil(2 * t.half_u.norm() / s.point_spacing_m) * std::ceil(2 * t.half_v.norm() / s.point_spacing_m);
  total *= 1.0 + s.clutter_ratio;
  constexpr double kMaxPoints = 5e7;
  if (!(total <= kMaxPoints))
    throw InvalidInput("PlaneSceneSettings: point_spacing_m " + std::to_string(s.point_spacing_m) + " gives " +
                       std::to_string(total) + " points, more than the limit of 5e7");
  std::mt19937_64 rng(s.seed);
  std::normal_distribution<double> n01(0, 1);
  std::uniform_real_distribution<double> u01(0, 1);
  PointCloud c;
  c.frame_id = "map";
  for (const auto& t : truth) {
    const double lu = 2 * t.half_u.norm(), lv = 2 * t.half_v.norm();
    const int nu = std::max(1, static_cast<int>(lu / s.point_spacing_m)), nv = std::max(1, static_cast<int>(lv / s.point_spacing_m));
    const Eigen::Vector3d n = t.normal();
    for (int i = 0; i < nu; ++i)
      for (int j = 0; j < nv; ++j) {
        const double a = -1 + 2 * (i + u01(rng)) / nu, b = -1 + 2 * (j + u01(rng)) / nv;
        const Eigen::Vector3d p = t.center + a * t.half_u + b * t.half_v + s.noise_sigma_m * n01(rng) * n;
        c.push_back(p.cast<float>());
      }
  }
  const std::size_t clutter = static_cast<std::size_t>(s.clutter_ratio * static_cast<double>(c.size()));
  for (std::size_t i = 0; i < clutter; ++i) c.push_back(Eigen::Vector3f(static_cast<float>(20 * u01(rng)), static_cast<float>(8 * u01(rng)),
                                                                       static_cast<float>(5 * u01(rng))));
  return c;
}

PlaneEvaluation evaluatePlanes(const PlaneMap& map, const std::vector<PlaneRectangle>& truth, double angle_deg, double offset_m) {
  PlaneEvaluation e;
  e.truth_planes = truth.size();
  e.patches = map.patches.size();
  std::vector<char> matched(map.patches.size(), 0);
  double sa = 0, so = 0, sr = 0;
  for (const auto& t : truth) {
    const Eigen::Vector3d nt = t.normal();
    const Eigen::Vector3d eu = t.half_u.normalized(), ev = t.half_v.normalized();
    const double hu = t.half_u.norm(), hv = t.half_v.norm();
    double best_pts = -1, best_ang = 0, best_off = 0, area = 0;
    for (std::size_t k = 0; k < map.patches.size(); ++k) {
      const auto& p = map.patches[k];
      const double ang = std::acos(std::clamp(std::abs(p.normal.dot(nt)), 0.0, 1.0)) / kDeg;
      const double off = std::abs(p.normal.dot(t.center) - p.d);
      const Eigen::Vector3d dc = p.centroid - t.center;
      if (ang > angle_deg || off > offset_m) continue;
      if (std::abs(dc.dot(eu)) > hu + 0.1 || std::abs(dc.dot(ev)) > hv + 0.1 || std::abs(dc.dot(nt)) > offset_m) continue;
      matched[k] = 1;
      area += p.area_m2;
      if (static_cast<double>(p.num_points) > best_pts) {
        best_pts = static_cast<double>(p.num_points);
        best_ang = ang;
        best_off = off;
      }
    }
    if (best_pts < 0) continue;
    ++e.detected;
    sa += best_ang;
    so += best_off;
    sr += area / (4 * hu * hv);
    e.max_angle_error_deg = std::max(e.max_angle_error_deg, best_ang);
    e.max_offset_error_m = std::max(e.max_offset_error_m, best_off);
  }
  for (char m : matched) e.false_patches += m ? 0 : 1;
  e.recall = e.truth_planes ? static_cast<double>(e.detected) / static_cast<double>(e.truth_planes) : 0.0;
  if (e.detected) {
    e.mean_angle_error_deg = sa / static_cast<double>(e.detected);
    e.mean_offset_error_m = so / static_cast<double>(e.detected);
    e.mean_area_ratio = sr / static_cast<double>(e.detected);
  }
  return e;
}

}  // namespace vdbloc
