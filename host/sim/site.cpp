// The procedural industrial site. Layout (defaults; see docs/sim.md for the map):
//   building x in [3, 39], y in [3, 25]:
//     hall      x in [3, 17]  (7.5 m high): columns, crane rails, pallet racks, a 13-step staircase
//               (x in [8, 10], rising north from y = 11) up to a mezzanine (x in [3, 11], y in [14.9, 21]),
//               roller door to the yard in the north wall
//     corridor  x in [17, 39], y in [12.5, 15.5] (3.5 m high), pipes and a cable tray under the ceiling,
//               exterior door at the east end
//     rooms     three south of the corridor, two north of it, each with a door and clutter
//   yard: everything else inside the 60 x 40 m perimeter wall: containers, a tank, a pipe rack, a shed,
//         light poles, bollards.
// Random choices (wall positions, doors, clutter, containers) come from `seed` only.
#include "vdbloc/sim/site.hpp"

#include <algorithm>
#include <cmath>

#include "random.hpp"
#include "vdbloc/core/errors.hpp"

namespace vdbloc::sim {

using Eigen::Vector2d;
using Eigen::Vector3d;
using detail::Rng;

namespace {
constexpr double kPi = 3.14159265358979323846;

// reflectivities (diffuse, 0..1)
constexpr float kConcrete = 0.35f, kPaint = 0.55f, kSteel = 0.45f, kAsphalt = 0.15f, kWood = 0.4f;

struct Opening {
  double s0, s1, height;  // along-wall interval and top of the opening
};

class Builder {
public:
  std::vector<Primitive> prims;

  void add(const Primitive& p) { prims.push_back(p); }
  /// Axis-aligned box; large boxes (ground, slabs, long walls) are split into tiles of at most
  /// kTile along x and y so that the BVH can cull them (the union is the same solid).
  void box(Vector3d a, Vector3d b, float r, SurfaceClass s) {
    constexpr double kTile = 6.0;
    for (int i = 0; i < 3; ++i)
      if (a[i] > b[i]) std::swap(a[i], b[i]);
    const int nx = std::max(1, static_cast<int>(std::ceil((b.x() - a.x()) / kTile)));
    const int ny = std::max(1, static_cast<int>(std::ceil((b.y() - a.y()) / kTile)));
    for (int i = 0; i < nx; ++i)
      for (int j = 0; j < ny; ++j) {
        const Vector3d lo(a.x() + (b.x() - a.x()) * i / nx, a.y() + (b.y() - a.y()) * j / ny, a.z());
        const Vector3d hi(i + 1 == nx ? b.x() : a.x() + (b.x() - a.x()) * (i + 1) / nx,
                          j + 1 == ny ? b.y() : a.y() + (b.y() - a.y()) * (j + 1) / ny, b.z());
        prims.push_back(Primitive::box(lo, hi, r, s));
      }
  }
  /// Wall along x (at y = c) from x = a to b, or along y (at x = c) from y = a to b; height h, with openings.
  void wall(bool along_x, double c, double a, double b, double h, double thick, std::vector<Opening> openings,
            float refl = kPaint) {
    std::sort(openings.begin(), openings.end(), [](const Opening& u, const Opening& v) { return u.s0 < v.s0; });
    auto piece = [&](double s0, double s1, double z0, double z1) {
      if (s1 - s0 < 1e-6 || z1 - z0 < 1e-6) return;
      if (along_x) box({s0, c - thick / 2, z0}, {s1, c + thick / 2, z1}, refl, SurfaceClass::Wall);
      else box({c - thick / 2, s0, z0}, {c + thick / 2, s1, z1}, refl, SurfaceClass::Wall);
    };
    double s = a;
    for (const Opening& o : openings) {
      piece(s, o.s0, 0.0, h);
      piece(o.s0, o.s1, o.height, h);  // lintel
      s = o.s1;
    }
    piece(s, b, 0.0, h);
  }
  void cylinder(const Vector3d& p0, const Vector3d& p1, double r, float refl, SurfaceClass s) {
    prims.push_back(Primitive::cylinder(p0, p1, r, refl, s));
  }
  /// Railing between two points on a floor at height z: posts every ~1.5 m, top and mid rails.
  void railing(const Vector2d& a, const Vector2d& b, double z) {
    const double len = (b - a).norm();
    const int n = std::max(1, static_cast<int>(std::ceil(len / 1.5)));
    for (int i = 0; i <= n; ++i) {
      const Vector2d p = a + (b - a) * (static_cast<double>(i) / n);
      cylinder({p.x(), p.y(), z}, {p.x(), p.y(), z + 1.0}, 0.025, kSteel, SurfaceClass::Railing);
    }
    cylinder({a.x(), a.y(), z + 1.0}, {b.x(), b.y(), z + 1.0}, 0.025, kSteel, SurfaceClass::Railing);
    cylinder({a.x(), a.y(), z + 0.5}, {b.x(), b.y(), z + 0.5}, 0.02, kSteel, SurfaceClass::Railing);
  }
};

/// 2D distance from point q to the polyline pts (x, y only).
double distanceToPath2d(const std::vector<Vector3d>& pts, const Vector2d& q) {
  double best = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i + 1 < pts.size(); ++i) {
    const Vector2d a = pts[i].head<2>(), b = pts[i + 1].head<2>();
    const Vector2d ab = b - a;
    const double l2 = ab.squaredNorm();
    const double s = l2 > 0 ? std::clamp((q - a).dot(ab) / l2, 0.0, 1.0) : 0.0;
    best = std::min(best, (a + s * ab - q).norm());
  }
  return best;
}

/// Footprint of a candidate object: oriented rectangle (centre, half sizes, yaw).
struct Footprint {
  Vector2d c;
  Vector2d h;
  double yaw;
  double radius() const { return h.norm(); }
};

bool overlaps(const Footprint& a, const Footprint& b, double margin) {
  // conservative circle test on the circumscribed radii is too strict for long shelves: use a
  // separating-axis test on the two rectangles grown by margin.
  const Vector2d ax[4] = {{std::cos(a.yaw), std::sin(a.yaw)}, {-std::sin(a.yaw), std::cos(a.yaw)},
                          {std::cos(b.yaw), std::sin(b.yaw)}, {-std::sin(b.yaw), std::cos(b.yaw)}};
  const Vector2d d = b.c - a.c;
  for (const Vector2d& n : ax) {
    const double ra = (a.h.x() + margin) * std::abs(n.dot(ax[0])) + (a.h.y() + margin) * std::abs(n.dot(ax[1]));
    const double rb = b.h.x() * std::abs(n.dot(ax[2])) + b.h.y() * std::abs(n.dot(ax[3]));
    if (std::abs(d.dot(n)) > ra + rb) return false;
  }
  return true;
}

double distanceToFootprint(const Footprint& f, const Vector2d& q) {
  const Vector2d d = q - f.c;
  const Vector2d l(std::cos(f.yaw) * d.x() + std::sin(f.yaw) * d.y(), -std::sin(f.yaw) * d.x() + std::cos(f.yaw) * d.y());
  const Vector2d e = (l.cwiseAbs() - f.h).cwiseMax(0.0);
  return e.norm();
}

/// Places objects without overlaps, off the path and away from scanner stations.
class Placer {
public:
  Placer(const std::vector<Vector3d>& path, const std::vector<Vector3d>& stations) : path_(path), stations_(stations) {}
  void block(const Footprint& f) { taken_.push_back(f); }
  bool tryPlace(const Footprint& f, double path_clearance, double margin = 0.15) {
    for (const Footprint& t : taken_)
      if (overlaps(f, t, margin)) return false;
    for (const Vector3d& s : stations_)
      if (distanceToFootprint(f, s.head<2>()) < 0.7) return false;
    // path clearance: every path point must be outside the grown footprint
    for (const Vector3d& p : path_)
      if ((p.head<2>() - f.c).norm() < f.radius() + path_clearance && distanceToFootprint(f, p.head<2>()) < path_clearance)
        return false;
    taken_.push_back(f);
    return true;
  }

private:
  const std::vector<Vector3d>& path_;
  const std::vector<Vector3d>& stations_;
  std::vector<Footprint> taken_;
};

struct Room {
  double x0, y0, x1, y1;  // interior (wall faces)
  double height;
};

}  // namespace

// ------------------------------------------------------------------------------------------------

Vector3d WalkingPerson::positionAt(double t) const {
  const double len = (b - a).norm();
  if (len <= 0) return {a.x(), a.y(), floor_z_m};
  double s = std::fmod(std::abs(t + phase_s) * speed_mps, 2.0 * len);
  if (s > len) s = 2.0 * len - s;
  const Vector2d p = a + (b - a) * (s / len);
  return {p.x(), p.y(), floor_z_m};
}

std::vector<Primitive> WalkingPerson::primitivesAt(double t) const {
  const Vector3d p = positionAt(t);
  const double len = (b - a).norm();
  // heading: towards b on the way out, towards a on the way back
  const double s = std::fmod(std::abs(t + phase_s) * speed_mps, 2.0 * len);
  Vector2d dir = len > 0 ? Vector2d((b - a) / len) : Vector2d(1, 0);
  if (s > len) dir = -dir;
  const Vector2d side(-dir.y(), dir.x());
  const double stride = 0.25 * std::sin(2.0 * kPi * 0.9 * (t + phase_s));  // legs swing at ~0.9 Hz
  std::vector<Primitive> out;
  const float refl = 0.25f;
  for (int k : {-1, 1}) {
    const Vector2d hip = p.head<2>() + side * (0.1 * k);
    const Vector2d foot = hip + dir * (stride * k);
    out.push_back(Primitive::cylinder({foot.x(), foot.y(), p.z() + 0.02}, {hip.x(), hip.y(), p.z() + 0.9}, 0.075, refl,
                                      SurfaceClass::Person));
    const Vector2d sh = p.head<2>() + side * (0.24 * k);
    const Vector2d hand = sh - dir * (stride * k * 0.8);
    out.push_back(Primitive::cylinder({sh.x(), sh.y(), p.z() + 1.42}, {hand.x(), hand.y(), p.z() + 0.82}, 0.045, refl,
                                      SurfaceClass::Person));
  }
  out.push_back(Primitive::cylinder({p.x(), p.y(), p.z() + 0.88}, {p.x(), p.y(), p.z() + 1.48}, 0.17, 0.35f,
                                    SurfaceClass::Person));
  out.push_back(Primitive::sphere({p.x(), p.y(), p.z() + 1.63}, 0.11, 0.3f, SurfaceClass::Person));
  return out;
}

double Site::groundHeight(double x, double y, double z_hint) const {
  if (x >= stair_x0 && x <= stair_x1 && y >= stair_y0 && y <= stair_y1)
    return mezzanine_z * (y - stair_y0) / (stair_y1 - stair_y0);
  if (mezzanine.contains(Vector2d(x, y)) && z_hint > 0.5 * mezzanine_z) return mezzanine_z;
  return 0.0;
}

std::vector<Vector3d> smoothPolyline(const std::vector<Vector3d>& pts, int iterations, double spacing) {
  if (pts.size() < 3) return pts;
  std::vector<Vector3d> cur = pts;
  for (int it = 0; it < iterations; ++it) {
    std::vector<Vector3d> nxt;
    nxt.reserve(cur.size() * 2);
    nxt.push_back(cur.front());
    for (std::size_t i = 0; i + 1 < cur.size(); ++i) {
      nxt.push_back(0.75 * cur[i] + 0.25 * cur[i + 1]);
      nxt.push_back(0.25 * cur[i] + 0.75 * cur[i + 1]);
    }
    nxt.push_back(cur.back());
    cur.swap(nxt);
  }
  // resample by 2D arc length
  std::vector<Vector3d> out;
  out.push_back(cur.front());
  double carry = 0.0;
  for (std::size_t i = 0; i + 1 < cur.size(); ++i) {
    const Vector3d a = cur[i], b = cur[i + 1];
    const double len = (b - a).head<2>().norm();
    double s = spacing - carry;
    while (s <= len) {
      out.push_back(a + (b - a) * (s / len));
      s += spacing;
    }
    carry = len - (s - spacing);
  }
  if ((out.back() - cur.back()).head<2>().norm() > 1e-9) out.push_back(cur.back());
  return out;
}

// ------------------------------------------------------------------------------------------------

Site generateSite(std::uint64_t seed, const SiteSettings& st) {
  if (!(st.size_x_m >= 50.0 && st.size_y_m >= 35.0 && st.size_x_m <= 500 && st.size_y_m <= 500))
    throw InvalidInput("sim site: size must be at least 50 x 35 m (got " + std::to_string(st.size_x_m) + " x " +
                       std::to_string(st.size_y_m) + ")");
  if (!(st.room_height_m >= 2.6 && st.hall_height_m >= st.room_height_m + 1.0 && st.hall_height_m <= 20))
    throw InvalidInput("sim site: need room_height_m >= 2.6 and hall_height_m >= room_height_m + 1");
  if (st.stair_steps < 3 || st.stair_steps > 20 || !(st.stair_rise_m > 0.1 && st.stair_rise_m < 0.25) ||
      !(st.stair_run_m > 0.2 && st.stair_run_m < 0.4))
    throw InvalidInput("sim site: stairs need 3..20 steps, rise in (0.1, 0.25) m and run in (0.2, 0.4) m");
  if (!(st.wall_thickness_m >= 0.05 && st.wall_thickness_m <= 0.5)) throw InvalidInput("sim site: wall_thickness_m in [0.05, 0.5]");
  if (st.clutter_per_room < 0 || st.clutter_per_room > 100 || st.yard_containers < 0 || st.yard_containers > 40)
    throw InvalidInput("sim site: clutter_per_room in [0, 100] and yard_containers in [0, 40]");

  Site site;
  site.settings = st;
  site.seed = seed;
  Rng rng(seed);
  Builder B;
  const double W = st.size_x_m, H = st.size_y_m, t = st.wall_thickness_m;
  const double hr = st.room_height_m, hh = st.hall_height_m, slab = 0.3;

  // ---- building frame
  const double bx0 = 3, by0 = 3, bx1 = 39, by1 = 25, hall_x1 = 17;
  const double cy0 = 12.5, cy1 = 15.5;  // corridor walls (centre lines)
  const double w1 = 24.0 + rng.uniform(-1.0, 1.0), w2 = 31.0 + rng.uniform(-1.0, 1.0), w3 = 28.0 + rng.uniform(-2.0, 2.0);
  // doors (centre x) into the rooms from the corridor
  auto doorIn = [&](double a, double b) { return rng.uniform(a + 1.2, b - 1.2); };
  const double d_s1 = doorIn(hall_x1, w1), d_s2 = doorIn(w1, w2), d_s3 = doorIn(w2, bx1);
  const double d_n1 = doorIn(hall_x1, w3), d_n2 = doorIn(w3, bx1);
  const double door_w = 1.1, door_h = 2.1;
  const double roller_x0 = 12.5, roller_x1 = 16.0;

  // ground (yard and floors) and the perimeter wall
  B.box({-20, -20, -0.3}, {W + 20, H + 20, 0.0}, kAsphalt, SurfaceClass::Ground);
  B.wall(true, 0.1, 0, W, 2.2, 0.2, {}, kConcrete);
  B.wall(true, H - 0.1, 0, W, 2.2, 0.2, {}, kConcrete);
  B.wall(false, 0.1, 0.2, H - 0.2, 2.2, 0.2, {}, kConcrete);
  B.wall(false, W - 0.1, 0.2, H - 0.2, 2.2, 0.2, {{18.0, 24.0, 2.2}}, kConcrete);  // gate (open)

  // exterior walls
  B.wall(true, by0, bx0 - t / 2, hall_x1, hh + slab, t, {}, kConcrete);
  B.wall(true, by0, hall_x1, bx1 + t / 2, hr + slab, t, {}, kConcrete);
  B.wall(true, by1, bx0 - t / 2, hall_x1, hh + slab, t, {{roller_x0, roller_x1, 4.0}}, kConcrete);
  B.wall(true, by1, hall_x1, bx1 + t / 2, hr + slab, t, {}, kConcrete);
  B.wall(false, bx0, by0 + t / 2, by1 - t / 2, hh + slab, t, {}, kConcrete);
  B.wall(false, bx1, by0 + t / 2, by1 - t / 2, hr + slab, t, {{13.0, 15.0, 2.4}}, kConcrete);
  // hall / rooms wall (full hall height), door into the corridor
  B.wall(false, hall_x1, by0 + t / 2, by1 - t / 2, hh + slab, t, {{13.0, 15.0, 2.6}});
  // corridor walls with room doors, and the room partitions
  B.wall(true, cy0, hall_x1 + t / 2, bx1 - t / 2, hr, t,
         {{d_s1 - door_w / 2, d_s1 + door_w / 2, door_h}, {d_s2 - door_w / 2, d_s2 + door_w / 2, door_h},
          {d_s3 - door_w / 2, d_s3 + door_w / 2, door_h}});
  B.wall(true, cy1, hall_x1 + t / 2, bx1 - t / 2, hr, t,
         {{d_n1 - door_w / 2, d_n1 + door_w / 2, door_h}, {d_n2 - door_w / 2, d_n2 + door_w / 2, door_h}});
  B.wall(false, w1, by0 + t / 2, cy0 - t / 2, hr, t, {});
  B.wall(false, w2, by0 + t / 2, cy0 - t / 2, hr, t, {});
  B.wall(false, w3, cy1 + t / 2, by1 - t / 2, hr, t, {});
  // ceilings / roofs
  B.box({hall_x1 + t / 2, by0 - t / 2, hr}, {bx1 + t / 2, by1 + t / 2, hr + slab}, kConcrete, SurfaceClass::Ceiling);
  B.box({bx0 - t / 2, by0 - t / 2, hh}, {hall_x1 + t / 2, by1 + t / 2, hh + slab}, kConcrete, SurfaceClass::Ceiling);

  // ---- hall: staircase and mezzanine
  const int n = st.stair_steps;
  const double rise = st.stair_rise_m, run = st.stair_run_m, mz = n * rise;
  const double sx0 = 8.0, sx1 = 10.0, sy0 = 11.0, sy1 = sy0 + n * run;
  for (int k = 0; k < n; ++k)
    B.box({sx0, sy0 + k * run, 0.0}, {sx1, sy0 + (k + 1) * run, (k + 1) * rise}, kConcrete, SurfaceClass::Stair);
  const double mx0 = bx0 + t / 2, mx1 = 11.0, my0 = sy1, my1 = 21.0;
  B.box({mx0, my0, mz - 0.25}, {mx1, my1, mz}, kSteel, SurfaceClass::Floor);
  for (const Vector2d& c : {Vector2d(mx1 - 0.15, my0 + 0.15), Vector2d(mx1 - 0.15, my1 - 0.15), Vector2d(7.0, my1 - 0.15),
                            Vector2d(mx0 + 0.3, my1 - 0.15), Vector2d(mx1 - 0.15, 18.0)})
    B.box({c.x() - 0.12, c.y() - 0.12, 0.0}, {c.x() + 0.12, c.y() + 0.12, mz - 0.25}, kSteel, SurfaceClass::Pillar);
  B.railing({mx0, my1 - 0.05}, {mx1 - 0.05, my1 - 0.05}, mz);
  B.railing({mx1 - 0.05, my0 + 0.05}, {mx1 - 0.05, my1 - 0.05}, mz);
  B.railing({mx0, my0 + 0.05}, {sx0 - 0.05, my0 + 0.05}, mz);
  B.railing({sx1 + 0.05, my0 + 0.05}, {mx1 - 0.05, my0 + 0.05}, mz);
  for (double x : {sx0 + 0.03, sx1 - 0.03}) {  // stair handrails along the slope
    B.cylinder({x, sy0, rise + 0.9}, {x, sy1, mz + 0.9}, 0.025, kSteel, SurfaceClass::Railing);
    B.cylinder({x, sy0, 0.0}, {x, sy0, rise + 0.9}, 0.025, kSteel, SurfaceClass::Railing);
    B.cylinder({x, 0.5 * (sy0 + sy1), 0.5 * (rise + mz)}, {x, 0.5 * (sy0 + sy1), 0.5 * (rise + mz) + 0.9}, 0.025, kSteel,
               SurfaceClass::Railing);
  }
  site.stair_x0 = sx0;
  site.stair_x1 = sx1;
  site.stair_y0 = sy0;
  site.stair_y1 = sy1;
  site.mezzanine_z = mz;
  site.mezzanine = Eigen::AlignedBox2d(Vector2d(mx0, my0), Vector2d(mx1, my1));

  // hall columns and crane rails
  const bool round_columns = rng.chance(0.5);
  std::vector<Vector2d> columns = {{6.5, 7.5}, {13.5, 7.5}, {6.5, 12.5}, {12.5, 20.5}, {15.8, 17.5}};
  for (const Vector2d& c : columns) {
    if (round_columns) B.cylinder({c.x(), c.y(), 0.0}, {c.x(), c.y(), hh}, 0.25, kConcrete, SurfaceClass::Pillar);
    else B.box({c.x() - 0.2, c.y() - 0.2, 0.0}, {c.x() + 0.2, c.y() + 0.2, hh}, kConcrete, SurfaceClass::Pillar);
  }
  for (double x : {6.5, 13.5}) B.box({x - 0.2, by0 + t / 2, hh - 1.3}, {x + 0.2, by1 - t / 2, hh - 0.9}, kSteel, SurfaceClass::Structure);
  // pallet racks along the west wall (south part, below the mezzanine's south edge)
  {
    const double rx0 = bx0 + 0.3, rx1 = rx0 + 1.1;
    const double ry0 = by0 + 0.6, ry1 = 10.4;
    const int bays = std::max(1, static_cast<int>((ry1 - ry0) / 2.7));
    for (int i = 0; i <= bays; ++i) {
      const double y = ry0 + (ry1 - ry0) * i / bays;
      for (double x : {rx0, rx1}) B.box({x - 0.05, y - 0.05, 0.0}, {x + 0.05, y + 0.05, 4.5}, 0.6f, SurfaceClass::Structure);
    }
    for (double z : {1.5, 3.0, 4.4})
      for (double x : {rx0, rx1}) B.box({x - 0.05, ry0, z - 0.12}, {x + 0.05, ry1, z}, 0.6f, SurfaceClass::Structure);
    for (int i = 0; i < bays; ++i)
      for (double z : {0.0, 1.5, 3.0}) {
        if (rng.chance(0.25)) continue;
        const double y = ry0 + (ry1 - ry0) * (i + 0.5) / bays;
        const double hx = rng.uniform(0.35, 0.5), hy = rng.uniform(0.8, 1.2), hz = rng.uniform(0.3, 0.6);
        const double zb = z + (z > 0 ? 0.0 : 0.12);
        B.box({0.5 * (rx0 + rx1) - hx, y - hy, zb}, {0.5 * (rx0 + rx1) + hx, y + hy, zb + 2 * hz},
              static_cast<float>(rng.uniform(0.3, 0.7)), SurfaceClass::Clutter);
      }
  }
  // pipes in the hall: vertical risers on the east wall, a horizontal main along the south wall
  for (int i = 0; i < 3; ++i) {
    const double y = 4.5 + 2.0 * i + rng.uniform(-0.3, 0.3);
    B.cylinder({hall_x1 - t / 2 - 0.25, y, 0.0}, {hall_x1 - t / 2 - 0.25, y, hh}, 0.08 + 0.04 * i, kSteel, SurfaceClass::Pipe);
  }
  B.cylinder({bx0 + t / 2, by0 + t / 2 + 0.4, 5.0}, {hall_x1 - t / 2, by0 + t / 2 + 0.4, 5.0}, 0.2, kSteel, SurfaceClass::Pipe);

  // corridor pipes and cable tray
  B.cylinder({hall_x1 + t / 2, cy0 + 0.6, hr - 0.3}, {bx1 - t / 2, cy0 + 0.6, hr - 0.3}, 0.1, kSteel, SurfaceClass::Pipe);
  B.cylinder({hall_x1 + t / 2, cy0 + 0.95, hr - 0.25}, {bx1 - t / 2, cy0 + 0.95, hr - 0.25}, 0.06, kSteel, SurfaceClass::Pipe);
  B.box({hall_x1 + t / 2, cy1 - 0.75, hr - 0.45}, {bx1 - t / 2, cy1 - 0.25, hr - 0.35}, kSteel, SurfaceClass::Structure);
  for (double x = hall_x1 + 2.0; x < bx1 - 1.0; x += 3.0)  // pipe hangers
    B.cylinder({x, cy0 + 0.6, hr - 0.2}, {x, cy0 + 0.6, hr}, 0.012, kSteel, SurfaceClass::Structure);

  // ---- yard structures
  const Vector2d tank_c(52.0 + rng.uniform(-1.0, 1.0), 31.0 + rng.uniform(-1.0, 1.0));
  B.cylinder({tank_c.x(), tank_c.y(), 0.0}, {tank_c.x(), tank_c.y(), 6.0}, 2.5, 0.6f, SurfaceClass::Structure);
  B.cylinder({tank_c.x(), tank_c.y(), 6.0}, {tank_c.x(), tank_c.y(), 6.6}, 1.2, 0.6f, SurfaceClass::Structure);
  B.cylinder({tank_c.x() - 2.5, tank_c.y(), 5.0}, {tank_c.x() - 2.5, tank_c.y() - 8.0, 5.0}, 0.15, kSteel, SurfaceClass::Pipe);
  // pipe rack along the north perimeter
  for (double x = 8.0; x <= 46.0; x += 5.0) {
    for (double y : {37.2, 38.6}) B.box({x - 0.12, y - 0.12, 0.0}, {x + 0.12, y + 0.12, 4.6}, kSteel, SurfaceClass::Structure);
    B.box({x - 0.1, 37.0, 4.4}, {x + 0.1, 38.8, 4.6}, kSteel, SurfaceClass::Structure);
  }
  for (int i = 0; i < 3; ++i) {
    const double y = 37.4 + 0.55 * i, r = 0.12 + 0.04 * i;
    B.cylinder({8.0, y, 4.6 + r}, {46.0, y, 4.6 + r}, r, kSteel, SurfaceClass::Pipe);
  }
  // shed in the south-east corner
  B.box({53.0, 2.0, 0.0}, {58.0, 6.0, 2.8}, kPaint, SurfaceClass::Structure);
  // light poles
  for (const Vector2d& p : {Vector2d(41.5, 4.0), Vector2d(41.5, 24.0), Vector2d(30.0, 27.5), Vector2d(58.0, 14.0), Vector2d(20.0, 35.0)}) {
    B.cylinder({p.x(), p.y(), 0.0}, {p.x(), p.y(), 8.0}, 0.09, kSteel, SurfaceClass::Structure);
    B.box({p.x() - 0.5, p.y() - 0.15, 8.0}, {p.x() + 0.5, p.y() + 0.15, 8.15}, kSteel, SurfaceClass::Structure);
  }

  // ---- the route (before clutter so clutter can keep clear of it)
  const Room s1{hall_x1 + t / 2, by0 + t / 2, w1 - t / 2, cy0 - t / 2, hr};
  const Room s2{w1 + t / 2, by0 + t / 2, w2 - t / 2, cy0 - t / 2, hr};
  const Room s3{w2 + t / 2, by0 + t / 2, bx1 - t / 2, cy0 - t / 2, hr};
  const Room n1{hall_x1 + t / 2, cy1 + t / 2, w3 - t / 2, by1 - t / 2, hr};
  const Room n2{w3 + t / 2, cy1 + t / 2, bx1 - t / 2, by1 - t / 2, hr};
  const Room hall{bx0 + t / 2, by0 + t / 2, hall_x1 - t / 2, by1 - t / 2, hh};
  const double cmid = 0.5 * (cy0 + cy1);
  const double up_x = 9.5, down_x = 8.5;
  std::vector<Vector3d> r;
  auto go = [&](double x, double y, double z = 0.0) { r.emplace_back(x, y, z); };
  // hall: start facing north, up the stairs, U-turn on the mezzanine, down, to the corridor door
  go(up_x, 5.0); go(up_x, 8.0); go(up_x, sy0 - 0.3); go(up_x, sy0); go(up_x, sy1, mz); go(up_x, sy1 + 1.0, mz);
  go(up_x, sy1 + 2.2, mz); go(down_x, sy1 + 2.2, mz); go(down_x, sy1 + 1.0, mz); go(down_x, sy1, mz); go(down_x, sy0);
  go(down_x, sy0 - 0.6); go(down_x + 0.4, sy0 - 1.6); go(11.5, 10.5); go(14.5, cmid); go(hall_x1, cmid);
  // corridor, south room 1 (loop), north room 2 (loop), out of the east door
  go(d_s1, cmid); go(d_s1, cy0); go(d_s1, cy0 - 1.2);
  go(s1.x1 - 1.2, 8.0); go(s1.x1 - 1.2, 5.5); go(s1.x0 + 1.2, 5.5); go(s1.x0 + 1.2, 9.0); go(d_s1, cy0 - 1.2);
  go(d_s1, cy0); go(d_s1, cmid);
  go(d_n2, cmid); go(d_n2, cy1); go(d_n2, cy1 + 1.2);
  go(n2.x1 - 1.2, 18.0); go(n2.x1 - 1.2, 22.5); go(n2.x0 + 1.2, 22.5); go(n2.x0 + 1.2, 18.0); go(d_n2, cy1 + 1.2);
  go(d_n2, cy1); go(d_n2, cmid);
  go(bx1, cmid);
  // yard loop: east, north around the tank, west along the pipe rack, back into the hall
  go(42.5, cmid); go(46.0, 9.0); go(52.0, 9.5); go(55.5, 15.0); go(55.5, 22.0); go(tank_c.x() - 5.0, tank_c.y() - 4.5);
  go(tank_c.x() - 6.5, tank_c.y() + 2.0); go(40.0, 34.0); go(28.0, 32.0); go(20.0, 30.5);
  go(0.5 * (roller_x0 + roller_x1), 28.5); go(0.5 * (roller_x0 + roller_x1), by1); go(0.5 * (roller_x0 + roller_x1), 22.0);
  go(15.0, 17.0); go(12.0, 9.0); go(up_x + 0.5, 4.5);
  site.route = r;
  site.path = smoothPolyline(r, 4, 0.05);
  for (Vector3d& p : site.path) p.z() = site.groundHeight(p.x(), p.y(), p.z());

  // ---- scanner stations (instrument centre 1.5 m above the floor)
  auto station = [&](double x, double y, double floor = 0.0) { site.stations.emplace_back(x, y, floor + 1.5); };
  station(5.5, 5.5); station(12.0, 5.0); station(15.5, 11.0); station(6.0, 11.5); station(15.0, 22.5); station(5.5, 18.0);
  station(6.0, 18.5, mz); station(9.0, 23.5);
  for (double x : {20.5, 27.5, 34.5}) station(x, cmid + rng.uniform(-0.3, 0.3));
  for (const Room& rm : {s1, s2, s3, n1, n2}) station(0.5 * (rm.x0 + rm.x1) + rng.uniform(-0.5, 0.5), 0.5 * (rm.y0 + rm.y1) + rng.uniform(-0.5, 0.5));
  for (const Vector2d& p : {Vector2d(44.0, 6.0), Vector2d(44.0, 20.0), Vector2d(57.0, 9.0), Vector2d(57.5, 26.0),
                            Vector2d(45.0, 31.0), Vector2d(57.0, 37.0), Vector2d(34.0, 30.0), Vector2d(24.0, 33.5),
                            Vector2d(12.0, 32.0), Vector2d(3.0, 28.0), Vector2d(1.5, 2.0)})
    station(p.x(), p.y());

  // ---- clutter (kept clear of the path and the stations)
  Placer placer(site.path, site.stations);
  auto blockBox = [&](double x0, double y0, double x1, double y1) {
    placer.block({Vector2d(0.5 * (x0 + x1), 0.5 * (y0 + y1)), Vector2d(0.5 * std::abs(x1 - x0), 0.5 * std::abs(y1 - y0)), 0.0});
  };
  blockBox(sx0 - 0.2, sy0 - 0.3, sx1 + 0.2, sy1);            // stairs
  blockBox(bx0, by0, bx0 + 2.0, 10.8);                       // pallet racks
  for (const Vector2d& c : columns) blockBox(c.x() - 0.3, c.y() - 0.3, c.x() + 0.3, c.y() + 0.3);
  blockBox(tank_c.x() - 2.6, tank_c.y() - 2.6, tank_c.x() + 2.6, tank_c.y() + 2.6);
  blockBox(53.0, 2.0, 58.0, 6.0);
  blockBox(6.0, 36.5, 48.0, 39.5);                           // pipe rack
  blockBox(roller_x0 - 0.5, by1 - 1.5, roller_x1 + 0.5, by1 + 3.0);  // in front of the roller door
  blockBox(W - 1.5, 17.5, W, 24.5);                          // gate

  auto clutterIn = [&](const Room& rm, int count, double floor_z, bool indoor, bool can_move = true) {
    const double margin = 0.1;
    for (int i = 0; i < count; ++i) {
      for (int attempt = 0; attempt < 30; ++attempt) {
        const int type = rng.integer(0, indoor ? 4 : 2);
        Footprint f;
        double hz = 0.5;
        float refl = static_cast<float>(rng.uniform(0.25, 0.75));
        const bool against_wall = indoor && (type == 3 || type == 4);
        if (type == 0) {  // crate / pallet load
          f.h = Vector2d(rng.uniform(0.25, 0.7), rng.uniform(0.25, 0.7));
          hz = rng.uniform(0.2, 0.7);
          f.yaw = rng.uniform(-kPi, kPi);
        } else if (type == 1) {  // barrel
          f.h = Vector2d(0.3, 0.3);
          hz = 0.45;
          f.yaw = 0;
        } else if (type == 2) {  // low pallet
          f.h = Vector2d(0.6, 0.4);
          hz = 0.075;
          f.yaw = rng.uniform(-kPi, kPi);
          refl = kWood;
        } else {  // shelf (3) or cabinet (4) against a wall
          f.h = type == 3 ? Vector2d(rng.uniform(0.8, 1.5), 0.25) : Vector2d(rng.uniform(0.4, 0.6), 0.3);
          hz = type == 3 ? rng.uniform(0.9, 1.1) : rng.uniform(0.6, 1.0);
        }
        if (against_wall) {
          const int side = rng.integer(0, 3);
          if (side < 2) {  // south / north wall
            f.yaw = 0;
            f.c.x() = rng.uniform(rm.x0 + f.h.x() + margin, rm.x1 - f.h.x() - margin);
            f.c.y() = side == 0 ? rm.y0 + f.h.y() + 0.02 : rm.y1 - f.h.y() - 0.02;
          } else {
            f.yaw = kPi / 2;
            f.c.y() = rng.uniform(rm.y0 + f.h.x() + margin, rm.y1 - f.h.x() - margin);
            f.c.x() = side == 2 ? rm.x0 + f.h.y() + 0.02 : rm.x1 - f.h.y() - 0.02;
          }
        } else {
          const double rr = f.h.norm() + margin;
          if (rm.x1 - rm.x0 < 2 * rr || rm.y1 - rm.y0 < 2 * rr) continue;
          f.c = Vector2d(rng.uniform(rm.x0 + rr, rm.x1 - rr), rng.uniform(rm.y0 + rr, rm.y1 - rr));
        }
        if (!placer.tryPlace(f, indoor ? 0.75 : 1.2)) continue;
        if (type == 1) {
          B.cylinder({f.c.x(), f.c.y(), floor_z}, {f.c.x(), f.c.y(), floor_z + 2 * hz}, 0.3, refl, SurfaceClass::Clutter);
        } else {
          B.add(Primitive::boxYaw({f.c.x(), f.c.y(), floor_z + hz}, {f.h.x(), f.h.y(), hz}, f.yaw, refl, SurfaceClass::Clutter));
          // stacked crate on some crates (those stay put: only single boxes are movable)
          const bool stacked = type == 0 && rng.chance(0.3);
          if ((type == 0 || type == 2) && !stacked && can_move) site.movable.push_back({B.prims.size() - 1});
          if (stacked) {
            const double h2 = rng.uniform(0.15, 0.4);
            B.add(Primitive::boxYaw({f.c.x(), f.c.y(), floor_z + 2 * hz + h2}, {0.7 * f.h.x(), 0.7 * f.h.y(), h2},
                                    f.yaw + rng.uniform(-0.3, 0.3), static_cast<float>(rng.uniform(0.25, 0.75)),
                                    SurfaceClass::Clutter));
          }
        }
        break;
      }
    }
  };
  for (const Room& rm : {s1, s2, s3, n1, n2}) {
    clutterIn(rm, st.clutter_per_room, 0.0, true);
    // a vertical pipe in one corner of each room
    const double px = rng.chance(0.5) ? rm.x0 + 0.2 : rm.x1 - 0.2, py = rng.chance(0.5) ? rm.y0 + 0.2 : rm.y1 - 0.2;
    if (placer.tryPlace({Vector2d(px, py), Vector2d(0.1, 0.1), 0.0}, 0.6, 0.0))
      B.cylinder({px, py, 0.0}, {px, py, rm.height}, 0.07, kSteel, SurfaceClass::Pipe);
  }
  clutterIn(hall, st.clutter_per_room + 4, 0.0, true);
  {  // a few crates on the mezzanine
    Room mez{mx0 + 0.1, my0 + 0.3, mx1 - 0.3, my1 - 0.3, hh - mz};
    clutterIn(mez, 3, mz, false, false);  // not movable: they could be pushed off the platform
  }
  // yard: containers, then smaller clutter
  const Room yard_e{40.0, 1.0, W - 1.0, H - 1.0, 0.0}, yard_n{1.0, 26.0, 40.0, H - 1.0, 0.0};
  for (int i = 0; i < st.yard_containers; ++i) {
    for (int attempt = 0; attempt < 60; ++attempt) {
      const Room& y = rng.chance(0.5) ? yard_e : yard_n;
      Footprint f;
      f.h = Vector2d(3.03, 1.22);
      f.yaw = (rng.chance(0.5) ? 0.0 : kPi / 2) + rng.uniform(-0.1, 0.1);
      f.c = Vector2d(rng.uniform(y.x0 + 3.5, y.x1 - 3.5), rng.uniform(y.y0 + 3.5, y.y1 - 3.5));
      if (!placer.tryPlace(f, 1.5, 0.5)) continue;
      const double hz = 1.295;
      B.add(Primitive::boxYaw({f.c.x(), f.c.y(), hz}, {f.h.x(), f.h.y(), hz}, f.yaw, static_cast<float>(rng.uniform(0.3, 0.7)),
                              SurfaceClass::Structure));
      if (rng.chance(0.3))  // stacked container
        B.add(Primitive::boxYaw({f.c.x(), f.c.y(), 3 * hz}, {f.h.x(), f.h.y(), hz}, f.yaw, static_cast<float>(rng.uniform(0.3, 0.7)),
                                SurfaceClass::Structure));
      break;
    }
  }
  clutterIn(yard_e, 8, 0.0, false);
  clutterIn(yard_n, 8, 0.0, false);
  // bollards at the corridor's exterior door
  for (double y : {cmid - 1.8, cmid + 1.8})
    if (placer.tryPlace({Vector2d(bx1 + 1.0, y), Vector2d(0.1, 0.1), 0.0}, 0.6, 0.0))
      B.cylinder({bx1 + 1.0, y, 0.0}, {bx1 + 1.0, y, 1.0}, 0.1, 0.7f, SurfaceClass::Structure);

  site.primitives = std::move(B.prims);

  // ---- people (used only when scenario changes are on)
  site.people.push_back({Vector2d(11.5, 4.5), Vector2d(15.5, 9.5), 0.0, 1.1, 0.0});
  site.people.push_back({Vector2d(20.0, cmid + 0.7), Vector2d(37.0, cmid + 0.7), 0.0, 1.3, 3.0});
  site.people.push_back({Vector2d(44.0, 24.0), Vector2d(50.0, 18.0), 0.0, 1.2, 1.5});
  return site;
}

std::vector<Primitive> Site::changedPrimitives(std::uint64_t change_seed) const {
  std::vector<Primitive> out = primitives;
  Rng rng(detail::hash3(seed, change_seed, 0xC4A9E5));
  std::vector<bool> removed(out.size(), false);
  for (const MovableBox& m : movable) {
    Primitive& p = out[m.primitive];
    if (rng.chance(0.25)) {
      removed[m.primitive] = true;
      continue;
    }
    for (int attempt = 0; attempt < 20; ++attempt) {
      const double dist = rng.uniform(0.4, 1.5), ang = rng.uniform(-kPi, kPi);
      const Vector3d c = p.center + Vector3d(dist * std::cos(ang), dist * std::sin(ang), 0.0);
      const double r = std::hypot(p.half.x(), p.half.y());
      if (distanceToPath2d(path, c.head<2>()) < r + 0.8) continue;
      bool hits_other = false;
      for (std::size_t i = 0; i < out.size() && !hits_other; ++i) {
        if (i == m.primitive || out[i].surface == SurfaceClass::Ground || out[i].surface == SurfaceClass::Ceiling) continue;
        const auto b = out[i].bounds();
        Eigen::AlignedBox3d mine(c - Vector3d(r, r, p.half.z() - 0.01), c + Vector3d(r, r, p.half.z()));
        hits_other = b.intersects(mine);
      }
      if (hits_other) continue;
      p = Primitive::boxYaw(c, p.half, rng.uniform(-kPi, kPi), p.reflectivity, p.surface);
      break;
    }
  }
  std::vector<Primitive> kept;
  kept.reserve(out.size() + 4);
  for (std::size_t i = 0; i < out.size(); ++i)
    if (!removed[i]) kept.push_back(out[i]);
  // new boxes in the hall and the rooms near the route (deliveries since the survey)
  const Vector2d spots[] = {{11.0, 6.5}, {15.0, 15.5}, {20.0, 8.0}, {46.0, 14.0}};
  for (const Vector2d& s : spots) {
    const double dist = rng.uniform(1.3, 1.8), ang = rng.uniform(-kPi, kPi);
    const Vector2d c = s + Vector2d(std::cos(ang), std::sin(ang)) * 0.3;
    const Vector3d half(rng.uniform(0.3, 0.5), rng.uniform(0.3, 0.5), rng.uniform(0.3, 0.6));
    if (distanceToPath2d(path, c) < std::hypot(half.x(), half.y()) + 0.8 + 0.0 * dist) continue;
    kept.push_back(Primitive::boxYaw({c.x(), c.y(), half.z()}, half, rng.uniform(-kPi, kPi), 0.6f, SurfaceClass::Clutter));
  }
  return kept;
}

}  // namespace vdbloc::sim
