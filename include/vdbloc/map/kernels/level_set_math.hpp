/// @file level_set_math.hpp
/// @brief Trilinear sampling of the map's NanoVDB level set with its analytic gradient; shared
/// verbatim by the CPU and CUDA paths (GLSL twin: shaders/raycast.comp, `sampleTri`).
///
/// Index space: the grid's index (0,0,0) is at world (0,0,0) and world = index * voxel_m (see
/// level_set_map.hpp). Values are phi in metres (shell distance; u = phi + w is the surface distance).
#pragma once

#include <nanovdb/NanoVDB.h>

#include "vdbloc/core/hostdev.hpp"

namespace vdbloc::kern {

/// phi at index-space position xi by trilinear interpolation of the 8 surrounding samples.
/// If grad_index is non-null it receives d phi / d xi (metres per index unit; divide by voxel_m for
/// per metre). The gradient is the exact derivative of the interpolant inside the cell.
template <typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE float sampleTrilinear(const AccT& acc, const nanovdb::Vec3f& xi,
                                                   nanovdb::Vec3f* grad_index) {
  const int32_t i = nanovdb::Floor(xi[0]), j = nanovdb::Floor(xi[1]), k = nanovdb::Floor(xi[2]);
  const float u = xi[0] - float(i), v = xi[1] - float(j), w = xi[2] - float(k);
  const float v000 = acc.getValue(nanovdb::Coord(i, j, k));
  const float v100 = acc.getValue(nanovdb::Coord(i + 1, j, k));
  const float v010 = acc.getValue(nanovdb::Coord(i, j + 1, k));
  const float v110 = acc.getValue(nanovdb::Coord(i + 1, j + 1, k));
  const float v001 = acc.getValue(nanovdb::Coord(i, j, k + 1));
  const float v101 = acc.getValue(nanovdb::Coord(i + 1, j, k + 1));
  const float v011 = acc.getValue(nanovdb::Coord(i, j + 1, k + 1));
  const float v111 = acc.getValue(nanovdb::Coord(i + 1, j + 1, k + 1));
  // along x
  const float a00 = v000 + u * (v100 - v000);
  const float a10 = v010 + u * (v110 - v010);
  const float a01 = v001 + u * (v101 - v001);
  const float a11 = v011 + u * (v111 - v011);
  // along y
  const float b0 = a00 + v * (a10 - a00);
  const float b1 = a01 + v * (a11 - a01);
  if (grad_index) {
    const float dx0 = (v100 - v000) + v * ((v110 - v010) - (v100 - v000));
    const float dx1 = (v101 - v001) + v * ((v111 - v011) - (v101 - v001));
    (*grad_index)[0] = dx0 + w * (dx1 - dx0);
    (*grad_index)[1] = (a10 - a00) + w * ((a11 - a01) - (a10 - a00));
    (*grad_index)[2] = b1 - b0;
  }
  return b0 + w * (b1 - b0);
}

}  // namespace vdbloc::kern
