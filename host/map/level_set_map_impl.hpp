// Internal: storage of a LevelSetMap (NanoVDB host buffers, points, metadata).
#pragma once

#include <nanovdb/NanoVDB.h>
#include <nanovdb/util/GridHandle.h>

#include "vdbloc/map/level_set_map.hpp"

namespace vdbloc {

struct LevelSetMap::Impl {
  nanovdb::GridHandle<nanovdb::HostBuffer> grid;        ///< FloatGrid, phi [m]
  nanovdb::GridHandle<nanovdb::HostBuffer> index_grid;  ///< Int32Grid, nearest map point
  PointCloud points;                                    ///< with normals
  std::vector<float> radii;
  LevelSetMapInfo info;

  const nanovdb::FloatGrid* floatGrid() const { return grid.grid<float>(); }
  const nanovdb::Int32Grid* intGrid() const { return index_grid.grid<int32_t>(); }
};

namespace detail {
/// Builds the NanoVDB grids and metadata from points with normals and radii (host/map/level_set_build.cpp).
std::shared_ptr<LevelSetMap::Impl> buildImpl(const PointCloud& pts, const LevelSetBuildSettings& s);
/// Fills info fields derived from the grids (active voxels, bounds, bytes).
void fillGridInfo(LevelSetMap::Impl& impl);
}  // namespace detail

}  // namespace vdbloc
