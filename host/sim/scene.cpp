#include "vdbloc/sim/scene.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <cmath>

#include "vdbloc/core/errors.hpp"

namespace vdbloc::sim {

const char* toString(SurfaceClass c) noexcept {
  switch (c) {
    case SurfaceClass::Ground: return "ground";
    case SurfaceClass::Floor: return "floor";
    case SurfaceClass::Wall: return "wall";
    case SurfaceClass::Ceiling: return "ceiling";
    case SurfaceClass::Stair: return "stair";
    case SurfaceClass::Railing: return "railing";
    case SurfaceClass::Pillar: return "pillar";
    case SurfaceClass::Pipe: return "pipe";
    case SurfaceClass::Clutter: return "clutter";
    case SurfaceClass::Structure: return "structure";
    case SurfaceClass::Person: return "person";
    case SurfaceClass::Other: return "other";
  }
  return "other";
}

// ------------------------------------------------------------------------------------------------
// Primitive factories

Primitive Primitive::box(const Eigen::Vector3d& min, const Eigen::Vector3d& max, float refl, SurfaceClass s) {
  Primitive p;
  p.kind = PrimitiveKind::Box;
  p.center = 0.5 * (min + max);
  p.half = 0.5 * (max - min);
  p.reflectivity = refl;
  p.surface = s;
  return p;
}

Primitive Primitive::boxYaw(const Eigen::Vector3d& center, const Eigen::Vector3d& half, double yaw, float refl,
                            SurfaceClass s) {
  Primitive p;
  p.kind = PrimitiveKind::Box;
  p.center = center;
  p.half = half;
  p.rotation = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  p.reflectivity = refl;
  p.surface = s;
  return p;
}

namespace {
/// Rotation whose third column is the unit vector a.
Eigen::Matrix3d frameFromAxis(const Eigen::Vector3d& a) {
  const Eigen::Vector3d z = a.normalized();
  const Eigen::Vector3d helper = std::abs(z.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
  const Eigen::Vector3d x = (helper - helper.dot(z) * z).normalized();
  Eigen::Matrix3d R;
  R.col(0) = x;
  R.col(1) = z.cross(x);
  R.col(2) = z;
  return R;
}

/// 1 / d per axis with zeros replaced by +-1e300 (a ray parallel to a slab then gets +-huge
/// distances instead of 0 * inf = NaN).
inline Eigen::Vector3d safeInverse(const Eigen::Vector3d& d) {
  Eigen::Vector3d inv;
  for (int i = 0; i < 3; ++i) inv[i] = d[i] == 0.0 ? std::copysign(1e300, d[i]) : 1.0 / d[i];
  return inv;
}

/// Slab test of a ray against the box [lo, hi] with a finite inverse direction (safeInverse).
/// On a hit in (t_min, t_max): t, the face axis and whether it is the entry face (false: the
/// origin is inside and the ray leaves through `axis`).
inline bool slabHit(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, const Eigen::Vector3d& o,
                    const Eigen::Vector3d& inv_d, double t_min, double t_max, double& t, int& axis, bool& entry) {
  double t0 = -std::numeric_limits<double>::infinity(), t1 = std::numeric_limits<double>::infinity();
  int a0 = -1, a1 = -1;
  for (int i = 0; i < 3; ++i) {
    double ta = (lo[i] - o[i]) * inv_d[i], tb = (hi[i] - o[i]) * inv_d[i];
    if (ta > tb) std::swap(ta, tb);
    if (ta > t0) { t0 = ta; a0 = i; }
    if (tb < t1) { t1 = tb; a1 = i; }
  }
  if (t0 > t1) return false;
  if (t0 > t_min) { t = t0; axis = a0; entry = true; }
  else if (t1 > t_min) { t = t1; axis = a1; entry = false; }  // origin inside: exit face
  else return false;
  return t < t_max && axis >= 0;
}

}  // namespace

Primitive Primitive::cylinder(const Eigen::Vector3d& p0, const Eigen::Vector3d& p1, double radius, float refl,
                              SurfaceClass s) {
  Primitive p;
  p.kind = PrimitiveKind::Cylinder;
  p.center = 0.5 * (p0 + p1);
  const Eigen::Vector3d a = p1 - p0;
  p.rotation = frameFromAxis(a.norm() > 0 ? a : Eigen::Vector3d::UnitZ());
  p.half = Eigen::Vector3d(radius, radius, 0.5 * a.norm());
  p.reflectivity = refl;
  p.surface = s;
  return p;
}

Primitive Primitive::sphere(const Eigen::Vector3d& center, double radius, float refl, SurfaceClass s) {
  Primitive p;
  p.kind = PrimitiveKind::Sphere;
  p.center = center;
  p.half = Eigen::Vector3d::Constant(radius);
  p.reflectivity = refl;
  p.surface = s;
  return p;
}

Primitive Primitive::quad(const Eigen::Vector3d& center, const Eigen::Vector3d& u, const Eigen::Vector3d& v, float refl,
                          SurfaceClass s) {
  Primitive p;
  p.kind = PrimitiveKind::Quad;
  p.center = center;
  p.rotation.col(0) = u.normalized();
  p.rotation.col(2) = u.cross(v).normalized();
  p.rotation.col(1) = p.rotation.col(2).cross(p.rotation.col(0));
  p.half = Eigen::Vector3d(u.norm(), v.dot(p.rotation.col(1)), 0.0);
  p.reflectivity = refl;
  p.surface = s;
  return p;
}

Eigen::AlignedBox3d Primitive::bounds() const {
  Eigen::Vector3d ext;
  switch (kind) {
    case PrimitiveKind::Sphere: ext = half; break;
    case PrimitiveKind::Cylinder: {
      // Exact bounds of a capped cylinder: half-length along the axis plus the radius of the cap disks.
      const Eigen::Vector3d a = rotation.col(2);
      for (int i = 0; i < 3; ++i) ext[i] = std::abs(a[i]) * half.z() + half.x() * std::sqrt(std::max(0.0, 1.0 - a[i] * a[i]));
      break;
    }
    default: ext = rotation.cwiseAbs() * half; break;
  }
  return Eigen::AlignedBox3d(center - ext, center + ext);
}

bool Primitive::intersect(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, double t_min, double t_max,
                          double& t_out, Eigen::Vector3d& n_out) const {
  const Eigen::Vector3d o = rotation.transpose() * (origin - center);
  const Eigen::Vector3d d = rotation.transpose() * dir;
  switch (kind) {
    case PrimitiveKind::Box: {
      double t;
      int axis;
      bool entry;
      if (!slabHit(-half, half, o, safeInverse(d), t_min, t_max, t, axis, entry)) return false;
      const double c = o[axis] + t * d[axis];
      Eigen::Vector3d nl = Eigen::Vector3d::Zero();
      nl[axis] = c > 0 ? 1.0 : -1.0;
      t_out = t;
      n_out = rotation * nl;
      return true;
    }
    case PrimitiveKind::Sphere: {
      const double r = half.x();
      const double a = d.squaredNorm(), b = o.dot(d), c = o.squaredNorm() - r * r;
      const double disc = b * b - a * c;
      if (disc < 0) return false;
      const double sq = std::sqrt(disc);
      double t = (-b - sq) / a;
      if (!(t > t_min)) t = (-b + sq) / a;
      if (!(t > t_min) || t >= t_max) return false;
      t_out = t;
      n_out = rotation * ((o + t * d) / r);
      return true;
    }
    case PrimitiveKind::Cylinder: {
      const double r = half.x(), h = half.z();
      double best = t_max;
      Eigen::Vector3d nl;
      bool found = false;
      // side: (ox + t dx)^2 + (oy + t dy)^2 = r^2
      const double a = d.x() * d.x() + d.y() * d.y();
      if (a > 0) {
        const double b = o.x() * d.x() + o.y() * d.y();
        const double c = o.x() * o.x() + o.y() * o.y() - r * r;
        const double disc = b * b - a * c;
        if (disc >= 0) {
          const double sq = std::sqrt(disc);
          for (double t : {(-b - sq) / a, (-b + sq) / a}) {
            if (t > t_min && t < best) {
              const double z = o.z() + t * d.z();
              if (std::abs(z) <= h) {
                best = t;
                nl = Eigen::Vector3d(o.x() + t * d.x(), o.y() + t * d.y(), 0.0) / r;
                found = true;
                break;
              }
            }
          }
        }
      }
      // caps z = +-h
      if (d.z() != 0.0) {
        for (double zc : {-h, h}) {
          const double t = (zc - o.z()) / d.z();
          if (t > t_min && t < best) {
            const double x = o.x() + t * d.x(), y = o.y() + t * d.y();
            if (x * x + y * y <= r * r) {
              best = t;
              nl = Eigen::Vector3d(0, 0, zc > 0 ? 1.0 : -1.0);
              found = true;
            }
          }
        }
      }
      if (!found) return false;
      t_out = best;
      n_out = rotation * nl;
      return true;
    }
    case PrimitiveKind::Quad: {
      if (d.z() == 0.0) return false;
      const double t = -o.z() / d.z();
      if (!(t > t_min) || t >= t_max) return false;
      const double x = o.x() + t * d.x(), y = o.y() + t * d.y();
      if (std::abs(x) > half.x() || std::abs(y) > half.y()) return false;
      t_out = t;
      // two-sided: report the normal facing the ray's origin
      n_out = rotation.col(2) * (o.z() >= 0 ? 1.0 : -1.0);
      return true;
    }
  }
  return false;
}

double Primitive::distance(const Eigen::Vector3d& p) const {
  const Eigen::Vector3d q = rotation.transpose() * (p - center);
  switch (kind) {
    case PrimitiveKind::Box: {
      const Eigen::Vector3d e = q.cwiseAbs() - half;
      const double outside = e.cwiseMax(0.0).norm();
      const double inside = std::min(e.maxCoeff(), 0.0);
      return std::abs(outside + inside);
    }
    case PrimitiveKind::Sphere: return std::abs(q.norm() - half.x());
    case PrimitiveKind::Cylinder: {
      const Eigen::Vector2d e(std::hypot(q.x(), q.y()) - half.x(), std::abs(q.z()) - half.z());
      const double outside = e.cwiseMax(0.0).norm();
      const double inside = std::min(e.maxCoeff(), 0.0);
      return std::abs(outside + inside);
    }
    case PrimitiveKind::Quad: {
      const double dx = std::max(std::abs(q.x()) - half.x(), 0.0), dy = std::max(std::abs(q.y()) - half.y(), 0.0);
      return std::sqrt(dx * dx + dy * dy + q.z() * q.z());
    }
  }
  return std::numeric_limits<double>::infinity();
}

bool Primitive::contains(const Eigen::Vector3d& p) const {
  const Eigen::Vector3d q = rotation.transpose() * (p - center);
  switch (kind) {
    case PrimitiveKind::Box: return (q.cwiseAbs() - half).maxCoeff() <= 0.0;
    case PrimitiveKind::Sphere: return q.norm() <= half.x();
    case PrimitiveKind::Cylinder: return std::hypot(q.x(), q.y()) <= half.x() && std::abs(q.z()) <= half.z();
    case PrimitiveKind::Quad: return false;
  }
  return false;
}

// ------------------------------------------------------------------------------------------------
// BVH

namespace {
constexpr int kBins = 16;
constexpr int kMaxLeaf = 4;

double area(const Eigen::AlignedBox3d& b) {
  if (b.isEmpty()) return 0.0;
  const Eigen::Vector3d e = b.sizes();
  return 2.0 * (e.x() * e.y() + e.y() * e.z() + e.z() * e.x());
}

/// Slab test of a ray against an AABB; returns the entry distance or +inf. `inv_d` must be finite
/// (see safeInverse), so no NaN arises from 0 * inf.
inline double rayBox(const Eigen::AlignedBox3d& b, const Eigen::Vector3d& o, const Eigen::Vector3d& inv_d, double t_min,
                     double t_max) {
  double t0 = t_min, t1 = t_max;
  for (int i = 0; i < 3; ++i) {
    const double ta = (b.min()[i] - o[i]) * inv_d[i];
    const double tb = (b.max()[i] - o[i]) * inv_d[i];
    const double lo = ta < tb ? ta : tb, hi = ta < tb ? tb : ta;
    t0 = lo > t0 ? lo : t0;
    t1 = hi < t1 ? hi : t1;
  }
  return t0 <= t1 ? t0 : std::numeric_limits<double>::infinity();
}

/// Axis-aligned box with precomputed (finite) inverse direction: walls, floors, steps.
inline bool alignedBox(const Primitive& p, const Eigen::Vector3d& o, const Eigen::Vector3d& inv_d, double t_min, double t_max,
                       double& t_out, Eigen::Vector3d& n_out) {
  double t;
  int axis;
  bool entry;
  if (!slabHit(p.center - p.half, p.center + p.half, o, inv_d, t_min, t_max, t, axis, entry)) return false;
  n_out = Eigen::Vector3d::Zero();
  // entry face: normal against the ray; exit face: along it
  n_out[axis] = (inv_d[axis] > 0) == entry ? -1.0 : 1.0;
  t_out = t;
  return true;
}
}  // namespace

Scene::Scene(std::vector<Primitive> primitives) : prims_(std::move(primitives)) {
  std::vector<Eigen::AlignedBox3d> boxes(prims_.size());
  std::vector<Eigen::Vector3d> centroids(prims_.size());
  for (std::size_t i = 0; i < prims_.size(); ++i) {
    const Primitive& p = prims_[i];
    const bool finite = p.center.allFinite() && p.half.allFinite() && p.rotation.allFinite();
    const bool positive = p.kind == PrimitiveKind::Quad ? (p.half.x() > 0 && p.half.y() > 0) : (p.half.minCoeff() > 0);
    if (!finite || !positive)
      throw InvalidInput("sim::Scene: primitive " + std::to_string(i) + " is non-finite or has non-positive extents");
    if ((p.rotation.transpose() * p.rotation - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-6)
      throw InvalidInput("sim::Scene: primitive " + std::to_string(i) + " has a non-orthonormal rotation");
    aligned_.push_back(p.kind == PrimitiveKind::Box && p.rotation == Eigen::Matrix3d::Identity());
    boxes[i] = p.bounds();
    centroids[i] = boxes[i].center();
  }
  order_.resize(prims_.size());
  for (std::size_t i = 0; i < order_.size(); ++i) order_[i] = static_cast<std::int32_t>(i);
  if (!prims_.empty()) {
    nodes_.reserve(2 * prims_.size());
    build(0, static_cast<std::int32_t>(prims_.size()), boxes, centroids, 0);
  }
}

std::int32_t Scene::build(std::int32_t first, std::int32_t count, std::vector<Eigen::AlignedBox3d>& boxes,
                          std::vector<Eigen::Vector3d>& centroids, int depth) {
  const std::int32_t index = static_cast<std::int32_t>(nodes_.size());
  nodes_.emplace_back();
  Eigen::AlignedBox3d bb, cb;
  for (std::int32_t i = first; i < first + count; ++i) {
    bb.extend(boxes[order_[i]]);
    cb.extend(centroids[order_[i]]);
  }
  nodes_[index].box = bb;
  auto makeLeaf = [&] {
    nodes_[index].left = -1;
    nodes_[index].first = first;
    nodes_[index].count = count;
    return index;
  };
  if (count <= kMaxLeaf) return makeLeaf();
  // Depth guard (traversal stacks hold 128 entries): below depth kMedianDepth split at the object
  // median of the widest centroid axis, which halves the count and bounds the depth by
  // kMedianDepth + log2(n).
  constexpr int kMedianDepth = 48;
  if (depth >= kMedianDepth) {
    const Eigen::Vector3d ext = cb.sizes();
    int axis = 0;
    if (ext.y() > ext[axis]) axis = 1;
    if (ext.z() > ext[axis]) axis = 2;
    const std::int32_t mid = first + count / 2;
    std::nth_element(order_.begin() + first, order_.begin() + mid, order_.begin() + first + count,
                     [&](std::int32_t a, std::int32_t b) { return centroids[a][axis] < centroids[b][axis]; });
    nodes_[index].left = static_cast<std::int32_t>(nodes_.size());
    nodes_[index].count = 0;
    build(first, mid - first, boxes, centroids, depth + 1);
    const std::int32_t right = build(mid, first + count - mid, boxes, centroids, depth + 1);
    nodes_[index].first = right;
    return index;
  }

  // Binned SAH over the three axes.
  double best_cost = std::numeric_limits<double>::infinity();
  int best_axis = -1, best_split = -1;
  const Eigen::Vector3d cext = cb.sizes();
  for (int axis = 0; axis < 3; ++axis) {
    if (cext[axis] <= 0) continue;
    std::array<Eigen::AlignedBox3d, kBins> bin_box;
    std::array<int, kBins> bin_count{};
    auto binOf = [&](std::int32_t prim) {
      const int b = static_cast<int>(kBins * (centroids[prim][axis] - cb.min()[axis]) / cext[axis]);
      return std::clamp(b, 0, kBins - 1);
    };
    for (std::int32_t i = first; i < first + count; ++i) {
      const int b = binOf(order_[i]);
      bin_box[b].extend(boxes[order_[i]]);
      ++bin_count[b];
    }
    std::array<double, kBins> right_area{};
    std::array<int, kBins> right_count{};
    Eigen::AlignedBox3d acc;
    int n = 0;
    for (int b = kBins - 1; b > 0; --b) {
      acc.extend(bin_box[b]);
      n += bin_count[b];
      right_area[b] = area(acc);
      right_count[b] = n;
    }
    acc.setEmpty();
    n = 0;
    for (int b = 0; b < kBins - 1; ++b) {
      acc.extend(bin_box[b]);
      n += bin_count[b];
      if (n == 0 || right_count[b + 1] == 0) continue;
      const double cost = area(acc) * n + right_area[b + 1] * right_count[b + 1];
      if (cost < best_cost) {
        best_cost = cost;
        best_axis = axis;
        best_split = b;
      }
    }
  }
  std::int32_t mid;
  if (best_axis < 0) {
    // all centroids coincide: split in the middle of the list
    mid = first + count / 2;
  } else {
    const double leaf_cost = area(bb) * count;
    if (best_cost >= leaf_cost && count <= 2 * kMaxLeaf) return makeLeaf();
    const auto it = std::partition(order_.begin() + first, order_.begin() + first + count, [&](std::int32_t prim) {
      const int b = std::clamp(static_cast<int>(kBins * (centroids[prim][best_axis] - cb.min()[best_axis]) / cext[best_axis]),
                               0, kBins - 1);
      return b <= best_split;
    });
    mid = static_cast<std::int32_t>(it - order_.begin());
    if (mid == first || mid == first + count) mid = first + count / 2;
  }
  const std::int32_t left = static_cast<std::int32_t>(nodes_.size());
  nodes_[index].left = left;
  nodes_[index].count = 0;
  // children must be adjacent: reserve both slots, then build into them
  build(first, mid - first, boxes, centroids, depth + 1);
  const std::int32_t r = build(mid, first + count - mid, boxes, centroids, depth + 1);
  // The right child was appended after the whole left subtree; record it explicitly.
  nodes_[index].first = r;  // inner nodes reuse `first` as the right child's index
  return index;
}

Eigen::AlignedBox3d Scene::bounds() const { return nodes_.empty() ? Eigen::AlignedBox3d() : nodes_[0].box; }

Hit Scene::intersect(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, double t_max, double t_min) const {
  Hit hit;
  if (nodes_.empty()) return hit;
  const Eigen::Vector3d inv_d = safeInverse(dir);
  double best = t_max;
  std::int32_t stack[128];
  int sp = 0;
  if (rayBox(nodes_[0].box, origin, inv_d, t_min, best) == std::numeric_limits<double>::infinity()) return hit;
  stack[sp++] = 0;
  while (sp > 0) {
    const Node& node = nodes_[stack[--sp]];
    if (node.left < 0) {
      for (std::int32_t i = node.first; i < node.first + node.count; ++i) {
        double t;
        Eigen::Vector3d n;
        const std::int32_t pi = order_[i];
        const bool h = aligned_[pi] ? alignedBox(prims_[pi], origin, inv_d, t_min, best, t, n)
                                    : prims_[pi].intersect(origin, dir, t_min, best, t, n);
        if (h) {
          best = t;
          hit.hit = true;
          hit.t = t;
          hit.normal = n;
          hit.primitive = pi;
        }
      }
      continue;
    }
    const std::int32_t a = node.left, b = node.first;
    const double ta = rayBox(nodes_[a].box, origin, inv_d, t_min, best);
    const double tb = rayBox(nodes_[b].box, origin, inv_d, t_min, best);
    const bool ha = ta < std::numeric_limits<double>::infinity(), hb = tb < std::numeric_limits<double>::infinity();
    if (ha && hb) {
      // push the farther first so the nearer is popped first
      if (ta < tb) { stack[sp++] = b; stack[sp++] = a; }
      else { stack[sp++] = a; stack[sp++] = b; }
    } else if (ha) {
      stack[sp++] = a;
    } else if (hb) {
      stack[sp++] = b;
    }
  }
  return hit;
}

bool Scene::occluded(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, double t_max, double t_min) const {
  if (nodes_.empty()) return false;
  const Eigen::Vector3d inv_d = safeInverse(dir);
  std::int32_t stack[128];
  int sp = 0;
  stack[sp++] = 0;
  while (sp > 0) {
    const Node& node = nodes_[stack[--sp]];
    if (rayBox(node.box, origin, inv_d, t_min, t_max) == std::numeric_limits<double>::infinity()) continue;
    if (node.left < 0) {
      for (std::int32_t i = node.first; i < node.first + node.count; ++i) {
        double t;
        Eigen::Vector3d n;
        const std::int32_t pi = order_[i];
        if (aligned_[pi] ? alignedBox(prims_[pi], origin, inv_d, t_min, t_max, t, n)
                         : prims_[pi].intersect(origin, dir, t_min, t_max, t, n))
          return true;
      }
      continue;
    }
    stack[sp++] = node.left;
    stack[sp++] = node.first;
  }
  return false;
}

std::vector<Hit> Scene::intersect(const std::vector<Eigen::Vector3d>& origins, const std::vector<Eigen::Vector3d>& dirs,
                                  double t_max) const {
  if (origins.size() != 1 && origins.size() != dirs.size())
    throw InvalidInput("sim::Scene::intersect: need one origin or one per direction (" + std::to_string(origins.size()) +
                       " origins, " + std::to_string(dirs.size()) + " directions)");
  std::vector<Hit> hits(dirs.size());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, dirs.size(), 1024), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i)
      hits[i] = intersect(origins.size() == 1 ? origins[0] : origins[i], dirs[i], t_max);
  });
  return hits;
}

double Scene::distance(const Eigen::Vector3d& p, std::int32_t* nearest) const {
  double best = std::numeric_limits<double>::infinity();
  std::int32_t best_i = -1;
  if (!nodes_.empty()) {
    std::int32_t stack[128];
    int sp = 0;
    stack[sp++] = 0;
    while (sp > 0) {
      const Node& node = nodes_[stack[--sp]];
      if (node.box.exteriorDistance(p) >= best) continue;
      if (node.left < 0) {
        for (std::int32_t i = node.first; i < node.first + node.count; ++i) {
          const double d = prims_[order_[i]].distance(p);
          if (d < best) {
            best = d;
            best_i = order_[i];
          }
        }
        continue;
      }
      const double da = nodes_[node.left].box.exteriorDistance(p), db = nodes_[node.first].box.exteriorDistance(p);
      if (da < db) { stack[sp++] = node.first; stack[sp++] = node.left; }
      else { stack[sp++] = node.left; stack[sp++] = node.first; }
    }
  }
  if (nearest) *nearest = best_i;
  return best;
}

bool Scene::inside(const Eigen::Vector3d& p) const {
  if (nodes_.empty()) return false;
  std::int32_t stack[128];
  int sp = 0;
  stack[sp++] = 0;
  while (sp > 0) {
    const Node& node = nodes_[stack[--sp]];
    if (!node.box.contains(p)) continue;
    if (node.left < 0) {
      for (std::int32_t i = node.first; i < node.first + node.count; ++i)
        if (prims_[order_[i]].contains(p)) return true;
      continue;
    }
    stack[sp++] = node.left;
    stack[sp++] = node.first;
  }
  return false;
}

Hit intersectAll(const std::vector<const Scene*>& scenes, const Eigen::Vector3d& origin, const Eigen::Vector3d& dir,
                 double t_max, double t_min) {
  Hit best;
  std::int32_t offset = 0;
  for (const Scene* s : scenes) {
    if (s) {
      Hit h = s->intersect(origin, dir, best.hit ? best.t : t_max, t_min);
      if (h.hit) {
        h.primitive += offset;
        best = h;
      }
      offset += static_cast<std::int32_t>(s->size());
    }
  }
  return best;
}

}  // namespace vdbloc::sim
