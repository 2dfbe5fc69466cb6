/// @file occupancy_grid.hpp
/// @brief Tri-state occupancy grids in the ROS map_server format (PGM + YAML), exact Euclidean
/// distance transform and the likelihood field used by the 2D measurement models.
///
/// ### File format
/// ROS map_server YAML keys: `image` (PGM path, relative to the YAML's folder), `resolution` [m/cell],
/// `origin: [x, y, yaw]` (pose of the lower-left pixel's corner in the map frame), `negate` (0/1),
/// `occupied_thresh`, `free_thresh`. A pixel value v in [0, maxval] gives the occupancy probability
/// p = (maxval - v) / maxval (negate: p = v / maxval). p > occupied_thresh: occupied;
/// p < free_thresh: free; otherwise unknown.
///
/// Semi-occupied cells (vegetation, parking: may or may not return a beam; the robot may not stand
/// there) come from either or both of two optional keys:
/// - `semi_occupied_image: mask.pgm` — same size as `image`; every pixel with value > 127 (after
///   `negate` is *not* applied: the mask is read literally) is semi-occupied, whatever `image` says;
/// - `semi_occupied_band: [lo, hi]` — pixels whose p lies in [lo, hi] are semi-occupied instead of
///   unknown. The band must lie inside [free_thresh, occupied_thresh].
/// `save()` writes free 254, occupied 0, unknown 205 and semi-occupied 128 (p = 0.498) together with
/// `semi_occupied_band: [0.45, 0.55]`, so saved tri-state maps load back unchanged (a plain
/// map_server reads semi-occupied cells as unknown).
///
/// Cell (ix, iy): ix grows with map x, iy with map y; iy = 0 is the bottom PGM row.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "vdbloc/twod/pose2.hpp"

namespace vdbloc::twod {

enum class CellClass : std::uint8_t { Free = 0, Occupied = 1, SemiOccupied = 2, Unknown = 3 };

const char* toString(CellClass c);

/// A tri-state (plus unknown) grid.
class OccupancyGrid {
public:
  OccupancyGrid() = default;
  /// All cells `fill`. Throws InvalidInput on a non-positive size or resolution.
  OccupancyGrid(int width, int height, double resolution_m, double origin_x_m, double origin_y_m,
                CellClass fill = CellClass::Unknown);

  /// Loads a map_server YAML (+ PGM P5/P2, 8 or 16 bit). Throws IoError naming the file and the
  /// problem (missing key, bad threshold, truncated image, size mismatch of the mask...).
  static OccupancyGrid load(const std::string& yaml_path);
  /// Writes `<yaml_path>` and the PGM (same stem, `.pgm`) atomically (temporary file + rename).
  void save(const std::string& yaml_path) const;

  int width() const noexcept { return width_; }
  int height() const noexcept { return height_; }
  double resolution() const noexcept { return resolution_; }
  double originX() const noexcept { return origin_x_; }
  double originY() const noexcept { return origin_y_; }
  /// Origin yaw from the YAML. Only 0 is supported for localization (map_server ignores it too).
  double originYaw() const noexcept { return origin_yaw_; }

  bool inBounds(int ix, int iy) const noexcept { return ix >= 0 && iy >= 0 && ix < width_ && iy < height_; }
  CellClass at(int ix, int iy) const noexcept { return static_cast<CellClass>(cells_[index(ix, iy)]); }
  /// Unknown outside the grid.
  CellClass atSafe(int ix, int iy) const noexcept { return inBounds(ix, iy) ? at(ix, iy) : CellClass::Unknown; }
  void set(int ix, int iy, CellClass c) noexcept { cells_[index(ix, iy)] = static_cast<std::uint8_t>(c); }
  std::size_t index(int ix, int iy) const noexcept { return static_cast<std::size_t>(iy) * static_cast<std::size_t>(width_) + static_cast<std::size_t>(ix); }

  /// Cell containing map point (x, y) (may be out of bounds).
  void worldToCell(double x, double y, int& ix, int& iy) const noexcept;
  /// Centre of cell (ix, iy) in the map frame.
  void cellToWorld(int ix, int iy, double& x, double& y) const noexcept;
  /// Class at a map point (Unknown outside).
  CellClass classAt(double x, double y) const noexcept;

  /// File the grid was loaded from (the YAML; empty for a grid built in memory): errors about the
  /// map's content (no free cells) name it.
  const std::string& source() const noexcept { return source_; }
  void setSource(std::string path) { source_ = std::move(path); }

  /// Cells as CellClass bytes, row-major from the bottom row.
  const std::vector<std::uint8_t>& cells() const noexcept { return cells_; }
  std::size_t count(CellClass c) const;

  /// Range along a ray from (x, y) in direction `angle` to the first occupied cell (semi-occupied
  /// cells count as hits when `semi_blocks`), or max_range_m. Grid traversal (Amanatides-Woo).
  float castRay(double x, double y, double angle, double max_range_m, bool semi_blocks = true) const noexcept;
  /// Same, also returns the class of the cell that stopped the ray (Free when nothing was hit).
  float castRay(double x, double y, double angle, double max_range_m, bool semi_blocks, CellClass& hit) const noexcept;

private:
  int width_ = 0, height_ = 0;
  double resolution_ = 0.05, origin_x_ = 0.0, origin_y_ = 0.0, origin_yaw_ = 0.0;
  std::vector<std::uint8_t> cells_;
  std::string source_;
};

/// Exact squared Euclidean distance transform (Felzenszwalb & Huttenlocher 2012), in cells^2:
/// out[i] = min over seeds j of |p_i - p_j|^2; seeds are cells with `seed[i] != 0`. Cells with no
/// seed in the grid get +inf. Linear time; rows run in parallel.
std::vector<float> squaredDistanceTransform(const std::vector<std::uint8_t>& seed, int width, int height);

/// Precomputed distances to the nearest occupied cell (and to the nearest semi-occupied cell), in
/// metres, clamped to `max_dist_m`.
class LikelihoodField {
public:
  LikelihoodField() = default;
  LikelihoodField(const OccupancyGrid& map, double max_dist_m);

  /// Distance [m] from map point (x, y) to the nearest occupied cell centre; max_dist outside.
  float distance(double x, double y) const noexcept {
    int ix, iy;
    toCell(x, y, ix, iy);
    return inBounds(ix, iy) ? occ_dist_[idx(ix, iy)] : max_dist_;
  }
  /// Distance [m] to the nearest semi-occupied cell; max_dist outside or when there is none.
  float semiDistance(double x, double y) const noexcept {
    int ix, iy;
    toCell(x, y, ix, iy);
    return inBounds(ix, iy) ? semi_dist_[idx(ix, iy)] : max_dist_;
  }
  const std::vector<float>& occupiedDistances() const noexcept { return occ_dist_; }
  const std::vector<float>& semiDistances() const noexcept { return semi_dist_; }
  double maxDistance() const noexcept { return max_dist_; }
  int width() const noexcept { return width_; }
  int height() const noexcept { return height_; }
  double resolution() const noexcept { return resolution_; }
  double originX() const noexcept { return origin_x_; }
  double originY() const noexcept { return origin_y_; }

  void toCell(double x, double y, int& ix, int& iy) const noexcept {
    ix = static_cast<int>(std::floor((x - origin_x_) * inv_res_));
    iy = static_cast<int>(std::floor((y - origin_y_) * inv_res_));
  }
  bool inBounds(int ix, int iy) const noexcept { return ix >= 0 && iy >= 0 && ix < width_ && iy < height_; }
  std::size_t idx(int ix, int iy) const noexcept { return static_cast<std::size_t>(iy) * static_cast<std::size_t>(width_) + static_cast<std::size_t>(ix); }

private:
  int width_ = 0, height_ = 0;
  double resolution_ = 0.05, inv_res_ = 20.0, origin_x_ = 0.0, origin_y_ = 0.0;
  float max_dist_ = 2.f;
  std::vector<float> occ_dist_, semi_dist_;
};

}  // namespace vdbloc::twod
