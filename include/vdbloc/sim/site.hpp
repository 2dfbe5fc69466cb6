/// @file site.hpp
/// @brief The built-in procedural industrial site (the "Spot scenario"), generated deterministically
/// from a seed: a building with a tall hall (pillars, a staircase up to a mezzanine, shelving), a
/// corridor with pipes under the ceiling, side rooms with doors and clutter, and an outdoor yard with
/// containers, a tank, a pipe rack, light poles and a perimeter wall.
///
/// World frame: x east, y north, z up, origin at the site's south-west corner on the ground (z = 0);
/// the site spans [0, SiteSettings::size_x_m] x [0, SiteSettings::size_y_m]. Layout: docs/sim.md.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "vdbloc/sim/scene.hpp"

namespace vdbloc::sim {

/// Parameters of the procedural site. Defaults give the documented ~60 x 40 m site.
struct SiteSettings {
  double size_x_m = 60.0;            ///< site extent east [m]
  double size_y_m = 40.0;            ///< site extent north [m]
  double room_height_m = 3.5;        ///< clear height of rooms and corridor [m]
  double hall_height_m = 7.5;        ///< clear height of the hall [m]
  double wall_thickness_m = 0.25;    ///< interior/exterior wall thickness [m]
  int stair_steps = 13;              ///< number of stair steps up to the mezzanine
  double stair_rise_m = 0.18;        ///< step rise [m]
  double stair_run_m = 0.30;         ///< step run (tread depth) [m]
  int clutter_per_room = 10;         ///< boxes/barrels/shelves tried per room (kept if they fit)
  int yard_containers = 6;           ///< shipping containers tried in the yard
};

/// A box that may be moved between map time and scan time (scenario changes).
struct MovableBox {
  std::size_t primitive = 0;  ///< index into Site::primitives
};

/// A person walking back and forth between two points (scenario changes).
struct WalkingPerson {
  Eigen::Vector2d a = Eigen::Vector2d::Zero(), b = Eigen::Vector2d::Zero();  ///< end points (x, y) [m]
  double floor_z_m = 0.0;     ///< floor height under the path [m]
  double speed_mps = 1.2;     ///< walking speed [m/s]
  double phase_s = 0.0;       ///< time offset [s]
  /// Position (x, y, floor z) at time t: ping-pong along a -> b.
  Eigen::Vector3d positionAt(double t) const;
  /// Primitives (legs, torso, arms, head) at time t.
  std::vector<Primitive> primitivesAt(double t) const;
};

/// The generated site.
struct Site {
  SiteSettings settings;
  std::uint64_t seed = 0;
  std::vector<Primitive> primitives;          ///< static scene at map time
  std::vector<MovableBox> movable;            ///< boxes that --changes may move or remove
  std::vector<Eigen::Vector3d> stations;      ///< terrestrial scanner stations (instrument centre) [m]
  std::vector<Eigen::Vector3d> route;         ///< Spot's route waypoints (x, y, ground z) before smoothing
  std::vector<Eigen::Vector3d> path;          ///< smoothed route, ~5 cm spacing, z = walkable surface height
  std::vector<WalkingPerson> people;          ///< people used when changes are enabled

  // stair geometry (for the ground-height function)
  double stair_x0 = 0, stair_x1 = 0, stair_y0 = 0, stair_y1 = 0, mezzanine_z = 0;
  Eigen::AlignedBox2d mezzanine;              ///< mezzanine footprint (x, y)

  /// Height of the walkable surface under (x, y) at or below `z_hint` [m]: 0 on the ground, a ramp
  /// over the stairs (the line of the step noses), the mezzanine top on the platform when
  /// `z_hint` is above it.
  double groundHeight(double x, double y, double z_hint) const;

  /// The scene at scan time. Without changes it equals the map-time scene. With changes, each
  /// movable box is moved (0.4-1.5 m, random yaw) or removed (1 in 4) and a few new boxes appear,
  /// deterministically from `seed`.
  std::vector<Primitive> changedPrimitives(std::uint64_t seed) const;
};

/// Corner-cutting (Chaikin) smoothing of a polyline, then resampling every `spacing_m`; the end
/// points are kept.
std::vector<Eigen::Vector3d> smoothPolyline(const std::vector<Eigen::Vector3d>& pts, int iterations, double spacing_m);

/// Generates the site. Deterministic: the same seed and settings give the same site on every
/// machine and thread count. Throws InvalidInput for settings out of range.
Site generateSite(std::uint64_t seed, const SiteSettings& settings = {});

}  // namespace vdbloc::sim
