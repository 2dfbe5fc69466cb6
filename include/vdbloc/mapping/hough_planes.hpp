/// @file hough_planes.hpp
/// @brief Planar maps by a 3D Hough transform: planes d = x sin(theta) cos(phi) + y sin(theta)
/// sin(phi) + z cos(theta) are voted in a discretised (theta, phi, d) accumulator over overlapping
/// cubic sections of the cloud, peaks above a threshold are refined by least squares, planes of
/// neighbouring sections that are close with similar normals are merged (weighted by their size),
/// and each merged plane is cut into bounded planar patches (polygons: concave raster contour or
/// convex hull of the inliers in the plane), exported as PLY or OBJ.
///
/// The accumulator is the "ball" of Borrmann et al. (2011): theta rings of equal angular step,
/// each ring with about 2 pi sin(theta) / step phi cells, over the upper hemisphere (each plane
/// appears once). Units: metres, radians (degrees only in the `_deg` settings).
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "vdbloc/core/point_cloud.hpp"

namespace vdbloc {

/// Which plane orientations the accumulator holds.
enum class PlaneOrientation {
  Any,                 ///< the whole hemisphere of normals
  VerticalHorizontal,  ///< only horizontal planes (normal = z) and vertical planes (normal in xy)
};

/// Settings of extractPlanes(). Defaults suit building-scale maps (0.05-0.2 m resolution).
struct HoughPlaneSettings {
  double voxel_m = 0.1;                ///< input is reduced to one point per voxel first (0 = keep all)
  double section_size_m = 6.0;         ///< edge of the cubic sections
  double section_overlap = 0.5;        ///< overlap of neighbouring sections (0 .. 0.75)
  double angle_step_deg = 3.0;         ///< theta / phi step of the accumulator
  double distance_step_m = 0.1;        ///< d bin width of the accumulator
  int max_votes_per_section = 1200;    ///< points of a section that vote (random sample)
  int min_points = 120;                ///< a plane needs this many inliers in a section (peak threshold)
  double inlier_distance_m = 0.06;     ///< point-to-plane distance of inliers after refinement
  int max_planes_per_section = 12;     ///< peaks taken per section
  PlaneOrientation orientation = PlaneOrientation::Any;  ///< accumulator constraint
  double orientation_tolerance_deg = 5.0;  ///< VerticalHorizontal: refined normals within this are snapped
  double merge_angle_deg = 5.0;        ///< planes whose normals differ less ...
  double merge_distance_m = 0.12;      ///< ... and whose offsets differ less are merged
  double patch_cell_m = 0.2;           ///< raster cell of the inliers in the plane (patch boundary)
  double min_patch_area_m2 = 0.5;      ///< smaller patches are dropped
  int min_patch_points = 20;           ///< patches with fewer inliers are dropped
  double min_fill_ratio = 0.0;         ///< share of a patch's (closed) raster cells that must hold inliers (0 = off)
  bool concave = true;                 ///< concave raster contour (true) or convex hull (false)
  double simplify_m = 0.15;            ///< Douglas-Peucker tolerance of the boundary polygon
  int num_threads = 0;                 ///< 0 = all cores (TBB)
  std::uint64_t seed = 1;              ///< vote sampling seed (results are deterministic)
};

/// One bounded planar patch: the plane n . x = d and its boundary polygon.
struct PlanarPatch {
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();  ///< unit normal (upper hemisphere convention)
  double d = 0.0;                                     ///< offset [m]: n . x = d on the plane
  std::vector<Eigen::Vector3d> polygon;               ///< outer boundary, counter-clockwise about the normal
  /// Triangulated surface: vertices and triangles (indices into mesh_vertices). Usually the ear
  /// clipping of the polygon (mesh_vertices == polygon); where the simplified boundary is not a simple
  /// polygon, the inlier raster itself (row runs of cells as quads, holes kept).
  std::vector<Eigen::Vector3d> mesh_vertices;
  std::vector<std::array<std::uint32_t, 3>> triangles;
  bool mesh_is_polygon = true;                        ///< mesh_vertices are the polygon's vertices
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero(); ///< of the inliers
  std::size_t num_points = 0;                         ///< inliers of the patch
  double area_m2 = 0.0;                               ///< area covered by the inlier raster
  double polygon_area_m2 = 0.0;                       ///< area enclosed by the polygon
  double rms_m = 0.0;                                 ///< RMS point-to-plane distance of the inliers
  int plane_id = 0;                                   ///< merged plane this patch belongs to
};

/// Output of extractPlanes(), with the statistics of the run.
struct PlaneMap {
  std::vector<PlanarPatch> patches;
  std::size_t input_points = 0;      ///< finite input points
  std::size_t voxel_points = 0;      ///< after the voxel reduction
  std::size_t sections = 0;          ///< sections with enough points to vote
  std::size_t section_planes = 0;    ///< planes found in the sections (before merging)
  std::size_t merged_planes = 0;     ///< after merging
  std::size_t explained_points = 0;  ///< voxel points inside some patch's inlier set
  std::map<std::string, double> milliseconds;  ///< "voxel", "sections", "vote", "merge", "patches", "total"
  /// Bytes of the planar model: per patch 4 floats of plane, 3 floats per polygon vertex (and per
  /// mesh vertex when the mesh is not the polygon), 3 uint32 per triangle.
  std::size_t modelBytes() const;
  /// Bytes of the input as float xyz (12 per point) — the cloud the model replaces.
  std::size_t cloudBytes() const { return input_points * 12; }
};

/// Extracts bounded planar patches from a cloud (any frame). Non-finite points are skipped.
/// Throws InvalidInput for bad settings or a cloud without finite points.
PlaneMap extractPlanes(const PointCloud& cloud, const HoughPlaneSettings& settings = {});

/// Writes the patches as an ASCII PLY mesh (vertices with a per-patch colour, triangle faces).
/// Atomic (temporary file + rename). Throws IoError.
void writePlanesPly(const std::string& path, const PlaneMap& map);
/// Writes the patches as a Wavefront OBJ (one object per patch, triangle faces, boundary as a line).
void writePlanesObj(const std::string& path, const PlaneMap& map);
/// Writes PLY or OBJ by the extension (.ply / .obj). Throws InvalidInput for another extension.
void writePlanes(const std::string& path, const PlaneMap& map);

// ---------------------------------------------------------------------------------------------
// Evaluation helpers (simulator with known planes)

/// A ground-truth rectangle of a synthetic scene: centre, two in-plane edge half-vectors.
struct PlaneRectangle {
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  Eigen::Vector3d half_u = Eigen::Vector3d::UnitX();  ///< half edge [m]
  Eigen::Vector3d half_v = Eigen::Vector3d::UnitY();  ///< half edge [m]
  Eigen::Vector3d normal() const { return half_u.cross(half_v).normalized(); }
};

/// Settings of makePlaneScene().
struct PlaneSceneSettings {
  double point_spacing_m = 0.05;  ///< sampling density on the rectangles
  double noise_sigma_m = 0.01;    ///< Gaussian noise along the normal
  double clutter_ratio = 0.05;    ///< extra uniform random points, as a share of the plane points
  bool tilted = true;             ///< add a ramp and two pitched roof planes besides floor/walls/ceiling
  std::uint64_t seed = 1;
};

/// A synthetic building: two rooms (floor, ceiling, walls with a shared wall), plus a ramp and a
/// pitched roof when `tilted`; returns the cloud and the ground-truth rectangles.
PointCloud makePlaneScene(const PlaneSceneSettings& settings, std::vector<PlaneRectangle>& truth);

/// Scores patches against ground-truth rectangles.
struct PlaneEvaluation {
  std::size_t truth_planes = 0;
  std::size_t detected = 0;          ///< truth planes matched by some patch
  double recall = 0.0;               ///< detected / truth_planes
  std::size_t patches = 0;
  std::size_t false_patches = 0;     ///< patches matching no truth plane
  double mean_angle_error_deg = 0.0; ///< over the detected planes (largest matching patch)
  double max_angle_error_deg = 0.0;
  double mean_offset_error_m = 0.0;  ///< |d - d_true| at the truth rectangle's centre
  double max_offset_error_m = 0.0;
  double mean_area_ratio = 0.0;      ///< summed matching patch area / truth area
};
/// A patch matches a truth rectangle when the normals differ less than `angle_deg`, the truth
/// centre lies within `offset_m` of the patch plane and the patch centroid lies on the rectangle.
PlaneEvaluation evaluatePlanes(const PlaneMap& map, const std::vector<PlaneRectangle>& truth,
                               double angle_deg = 3.0, double offset_m = 0.1);

}  // namespace vdbloc
