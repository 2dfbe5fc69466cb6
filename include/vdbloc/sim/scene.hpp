/// @file scene.hpp
/// @brief Analytic 3D scenes for simulation: boxes, capped cylinders, spheres and quads with exact
/// ray intersection, held in a bounding-volume hierarchy (binned SAH) so that millions of rays are
/// cast quickly (TBB-parallel batch queries).
///
/// The simulator casts every LiDAR and laser-scanner ray against these primitives; it never looks at
/// a VDB map, so that localization evaluated on simulated data is not circular.
/// Units: metres. Double precision throughout.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

namespace vdbloc::sim {

/// What a primitive is for (semantic class); written to scenario.yaml statistics and usable as labels.
enum class SurfaceClass : std::uint8_t {
  Ground, Floor, Wall, Ceiling, Stair, Railing, Pillar, Pipe, Clutter, Structure, Person, Other
};
const char* toString(SurfaceClass c) noexcept;

enum class PrimitiveKind : std::uint8_t {
  Box,       ///< oriented box: `center`, `rotation` (local -> world), `half` extents
  Cylinder,  ///< capped cylinder: axis = rotation.col(2) through `center`, half(0) radius, half(2) half length
  Sphere,    ///< `center`, half(0) radius
  Quad,      ///< rectangle in the local x-y plane (two-sided): half(0), half(1); normal = rotation.col(2)
};

/// One analytic primitive. Use the factory functions; fields are public for inspection.
struct Primitive {
  PrimitiveKind kind = PrimitiveKind::Box;
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();  ///< local -> world
  Eigen::Vector3d half = Eigen::Vector3d::Zero();
  float reflectivity = 0.5f;  ///< diffuse reflectivity in [0, 1] (drives simulated intensity)
  SurfaceClass surface = SurfaceClass::Other;

  /// Axis-aligned box from its min and max corners.
  static Primitive box(const Eigen::Vector3d& min, const Eigen::Vector3d& max, float reflectivity = 0.5f,
                       SurfaceClass s = SurfaceClass::Other);
  /// Box rotated by `yaw_rad` about z around its centre.
  static Primitive boxYaw(const Eigen::Vector3d& center, const Eigen::Vector3d& half, double yaw_rad,
                          float reflectivity = 0.5f, SurfaceClass s = SurfaceClass::Other);
  /// Capped cylinder between the centres of its two end caps.
  static Primitive cylinder(const Eigen::Vector3d& p0, const Eigen::Vector3d& p1, double radius,
                            float reflectivity = 0.5f, SurfaceClass s = SurfaceClass::Other);
  static Primitive sphere(const Eigen::Vector3d& center, double radius, float reflectivity = 0.5f,
                          SurfaceClass s = SurfaceClass::Other);
  /// Rectangle centre + c +- u +- v (u, v orthogonal half-edge vectors).
  static Primitive quad(const Eigen::Vector3d& center, const Eigen::Vector3d& u_half, const Eigen::Vector3d& v_half,
                        float reflectivity = 0.5f, SurfaceClass s = SurfaceClass::Other);

  /// World-space axis-aligned bounds.
  Eigen::AlignedBox3d bounds() const;
  /// Smallest t in (t_min, t_max) where origin + t * dir meets the surface (dir need not be unit:
  /// t is in units of |dir|). On a hit sets `t` and the unit outward normal.
  bool intersect(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, double t_min, double t_max, double& t,
                 Eigen::Vector3d& normal) const;
  /// Unsigned distance from p to the surface [m].
  double distance(const Eigen::Vector3d& p) const;
  /// True if p is inside the (closed) solid; quads have no inside.
  bool contains(const Eigen::Vector3d& p) const;
};

/// Result of a ray query.
struct Hit {
  bool hit = false;
  double t = std::numeric_limits<double>::infinity();  ///< distance along the ray (units of |dir|)
  Eigen::Vector3d normal = Eigen::Vector3d::Zero();    ///< unit, outward from the primitive
  std::int32_t primitive = -1;                         ///< index into Scene::primitives()
};

/// A static set of primitives with a BVH. Immutable after construction; all queries are thread-safe.
class Scene {
public:
  Scene() = default;
  /// Builds the BVH (binned SAH, leaves of <= 4 primitives). Throws InvalidInput on non-finite or
  /// degenerate primitives (zero or negative extents).
  explicit Scene(std::vector<Primitive> primitives);

  const std::vector<Primitive>& primitives() const noexcept { return prims_; }
  std::size_t size() const noexcept { return prims_.size(); }
  bool empty() const noexcept { return prims_.empty(); }
  Eigen::AlignedBox3d bounds() const;

  /// Nearest hit of the ray origin + t * dir with t in (t_min, t_max).
  Hit intersect(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir,
                double t_max = std::numeric_limits<double>::infinity(), double t_min = 1e-9) const;
  /// True if anything is hit with t in (t_min, t_max) (shadow ray; stops at the first hit).
  bool occluded(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, double t_max, double t_min = 1e-9) const;
  /// Batch query, TBB-parallel: hits[i] for (origins[i] or origins[0] if origins.size()==1, dirs[i]).
  std::vector<Hit> intersect(const std::vector<Eigen::Vector3d>& origins, const std::vector<Eigen::Vector3d>& dirs,
                             double t_max = std::numeric_limits<double>::infinity()) const;
  /// Unsigned distance from p to the nearest surface (BVH-pruned); infinity for an empty scene.
  double distance(const Eigen::Vector3d& p, std::int32_t* nearest_primitive = nullptr) const;
  /// True if p lies inside any solid primitive.
  bool inside(const Eigen::Vector3d& p) const;

  /// Depth and node count of the BVH (diagnostics, tests).
  std::size_t nodeCount() const noexcept { return nodes_.size(); }

private:
  struct Node {
    Eigen::AlignedBox3d box;
    std::int32_t left = -1;   ///< inner: first child index (second = left + 1); leaf: -1
    std::int32_t first = 0;   ///< leaf: first index into order_
    std::int32_t count = 0;   ///< leaf: number of primitives (0 for inner nodes)
  };
  std::int32_t build(std::int32_t first, std::int32_t count, std::vector<Eigen::AlignedBox3d>& boxes,
                     std::vector<Eigen::Vector3d>& centroids, int depth);

  std::vector<Primitive> prims_;
  std::vector<std::int32_t> order_;
  std::vector<std::uint8_t> aligned_;  ///< axis-aligned box: fast slab test
  std::vector<Node> nodes_;
};

/// Nearest hit over several scenes (e.g. the static site plus a per-scan scene of moving people);
/// the primitive id is offset by the sizes of the scenes before it.
Hit intersectAll(const std::vector<const Scene*>& scenes, const Eigen::Vector3d& origin, const Eigen::Vector3d& dir,
                 double t_max, double t_min = 1e-9);

}  // namespace vdbloc::sim
