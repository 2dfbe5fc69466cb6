/// @file level_set_map.hpp
/// @brief The prior map as a NanoVDB narrow-band level set of the map's surface, plus the map
/// points themselves (with normals) indexed by the voxel they are nearest to.
///
/// Method (see docs/raycast.md): every map point becomes a surfel, a disk of radius R_i with the
/// PCA normal of its neighbourhood (a ball when the neighbourhood is degenerate). The grid stores
/// phi(x) = u(x) - w, where u is the exact distance to the union of surfels and w the half
/// thickness of a thin shell around the surface. The zero level of phi is therefore a shell w
/// outside the true surface on both sides (orientation-free: walls seen from both sides work).
/// Consumers that want the distance to the surface use sampleDistance(), which returns u = phi + w;
/// the raycaster finds the phi = 0 crossing at sub-voxel precision and then steps the remaining w
/// to the surface (exact for locally planar surfaces), so hits are not biased short the way
/// ParticlesToLevelSet's union-of-balls surface is (that one is inflated by the particle radius).
///
/// Grid layout: a NanoVDB FloatGrid (GridClass::LevelSet) whose index (0,0,0) is at world (0,0,0)
/// and whose value at integer index ijk is phi at world ijk * voxel_m (voxel-corner sampling, as
/// nanovdb::SampleFromVoxels assumes). A second NanoVDB Int32Grid of the same active topology holds,
/// per active voxel, the index of the nearest map point (the surfel that gave the minimum): that is
/// how raycast hits become real map points (submap extraction).
///
/// Units: metres. Frame: the map frame of the input cloud.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "vdbloc/core/point_cloud.hpp"

namespace vdbloc {

/// How a point-cloud map becomes a level set. Defaults suit a terrestrial-scanner map at 2-10 cm.
struct LevelSetBuildSettings {
  double voxel_m = 0.05;                ///< voxel edge length [m]
  double half_thickness_voxels = 1.0;   ///< w: the zero level lies w outside the surface [voxels]; >= 0.87 so
                                        ///< that every voxel-level march sees the shell
  int band_voxels = 3;                  ///< narrow band kept beyond the shell [voxels]; phi in [-w, band]
  double surfel_radius_m = 0.0;         ///< surfel disk radius; 0 = per point, from the local spacing
  double surfel_radius_scale = 1.0;     ///< auto radius = scale * distance to the 4th nearest neighbour
  double max_surfel_radius_voxels = 4;  ///< auto radius is clamped to [0.5, this] voxels
  int normal_neighbors = 12;            ///< k for PCA normals when the cloud has no normals
  double max_extent_m = 1e4;            ///< largest bounding-box edge of the cloud [m] accepted (10 km): a
                                        ///< larger one is taken for a wrong unit (millimetres) and refused
                                        ///< with InvalidInput; 0 = no check
  std::string source;                   ///< recorded in the metadata (e.g. the input file name)
};

/// What a map file records about itself (also what `vdbloc info MAP.nvdb` prints).
struct LevelSetMapInfo {
  int format_version = 0;               ///< container format version
  std::string source;                   ///< input the map was built from
  std::string created_utc;              ///< ISO-8601 build time
  double voxel_m = 0.0;                 ///< voxel size [m]
  double half_thickness_m = 0.0;        ///< w [m]
  double band_m = 0.0;                  ///< narrow band beyond the shell [m] (= grid background)
  double surfel_radius_m = 0.0;         ///< fixed radius, or 0 when per-point automatic
  double median_surfel_radius_m = 0.0;  ///< median of the radii actually used
  int normal_neighbors = 0;             ///< k used for normals
  std::uint64_t point_count = 0;        ///< map points kept (finite input points)
  std::uint64_t active_voxels = 0;      ///< active voxels of the distance grid
  std::uint64_t grid_bytes = 0;         ///< NanoVDB FloatGrid buffer size
  std::uint64_t index_grid_bytes = 0;   ///< NanoVDB Int32Grid (nearest point) buffer size
  Eigen::Vector3d points_min = Eigen::Vector3d::Zero();  ///< bounds of the map points [m]
  Eigen::Vector3d points_max = Eigen::Vector3d::Zero();
  Eigen::Vector3d grid_min = Eigen::Vector3d::Zero();    ///< world bounds of the active voxels [m]
  Eigen::Vector3d grid_max = Eigen::Vector3d::Zero();
  double build_ms = 0.0;                ///< wall time of build()
};

/// An immutable level-set map. Cheap to copy (shared storage); thread-safe for concurrent reads.
class LevelSetMap {
public:
  LevelSetMap();  ///< an empty map (empty() is true); raycasting it hits nothing

  /// Builds the level set from a map cloud (non-finite points are dropped; normals are used when
  /// present, else estimated). Throws InvalidInput for an empty cloud or bad settings.
  static LevelSetMap build(const PointCloud& map_points, const LevelSetBuildSettings& settings = {});

  /// Reads a map file written by save(). Validates magic, format version, sizes, CRC-32, the NanoVDB
  /// grids (magic, type Float / Int32, class, byte counts); any problem throws IoError naming the file.
  static LevelSetMap load(const std::string& path);
  /// Writes the map (temporary file + rename). Throws IoError.
  void save(const std::string& path) const;

  bool empty() const noexcept;
  const LevelSetMapInfo& info() const noexcept;
  double voxelSize() const noexcept;              ///< [m]
  double halfThickness() const noexcept;          ///< w [m]
  double bandWidth() const noexcept;              ///< largest distance the grid represents beyond w [m]

  /// Raw NanoVDB buffers (FloatGrid / Int32Grid at offset 0), ready for upload to a device.
  const void* gridData() const noexcept;
  std::size_t gridBytes() const noexcept;
  const void* indexGridData() const noexcept;
  std::size_t indexGridBytes() const noexcept;

  /// The map points (x, y, z, 1) with unit normals (nx, ny, nz, 0; zero for ball surfels) and
  /// their surfel radii. Index i here is what nearestPoint() and submaps return.
  const PointCloud& points() const noexcept;
  const std::vector<float>& surfelRadii() const noexcept;

  /// Distance to the surface u = phi + w at p [m], trilinear in the grid, and optionally its
  /// gradient (d u / d p, pointing away from the surface, |g| ~ 1 near it). Outside the narrow band
  /// it returns bandWidth() + w and a zero gradient. Accurate where the 8 surrounding samples lie on
  /// one side of the surface; within ~1 voxel of the surface the V-shaped |distance| is rounded.
  float sampleDistance(const Eigen::Vector3f& p_map, Eigen::Vector3f* gradient = nullptr) const;
  /// Batched sampleDistance over float4 points (TBB); gradients may be null.
  void sampleDistances(const Eigen::Vector4f* p_map, std::size_t n, float* distance,
                       Eigen::Vector4f* gradient = nullptr) const;
  /// True if p lies in the narrow band (the grid holds a value there).
  bool inBand(const Eigen::Vector3f& p_map) const;
  /// Index of the map point whose surfel is nearest to p (from the voxel containing p), or -1
  /// outside the band.
  std::int64_t nearestPoint(const Eigen::Vector3f& p_map) const;

  /// All map points within radius_m of center (the radius-crop submap baseline), as indices.
  std::vector<std::uint32_t> radiusCrop(const Eigen::Vector3f& center, float radius_m) const;

  struct Impl;

private:
  explicit LevelSetMap(std::shared_ptr<const Impl> impl);
  std::shared_ptr<const Impl> impl_;
};

}  // namespace vdbloc
