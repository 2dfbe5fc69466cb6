/// @file level_set_math.hpp
/// @brief Trilinear sampling of the map's NanoVDB level set with its analytic gradient; shared
/// verbatim by the CPU and CUDA paths (GLSL twin: shaders/raycast.comp, `sampleTri`).
///
/// Index space: the grid's index (0,0,0) is at world (0,0,0) and world = index * voxel_m (see
/// level_set_map.hpp). Values are phi in metres (shell distance; u = phi + w is the surface distance).
#pragma once

#include <nanovdb/NanoVDB.h>

#include <utility>

#include "vdbloc/core/hostdev.hpp"

namespace vdbloc::kern {

template <typename AccT>
using const_leaf_ptr = decltype(std::declval<const AccT&>().probeLeaf(nanovdb::Coord()));

/// phi at index-space position xi by trilinear interpolation of the 8 surrounding samples.
/// If grad_index is non-null it receives d phi / d xi (metres per index unit; divide by voxel_m for
/// per metre). The gradient is the exact derivative of the interpolant inside the cell.
template <typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE float sampleTrilinear(const AccT& acc, const nanovdb::Vec3f& xi,
                                                   nanovdb::Vec3f* grad_index) {
  const int32_t i = nanovdb::Floor(xi[0]), j = nanovdb::Floor(xi[1]), k = nanovdb::Floor(xi[2]);
  const float u = xi[0] - float(i), v = xi[1] - float(j), w = xi[2] - float(k);
  float v000, v100, v010, v110, v001, v101, v011, v111;
  const const_leaf_ptr<AccT> leaf =
      ((i & 7) != 7 && (j & 7) != 7 && (k & 7) != 7) ? acc.probeLeaf(nanovdb::Coord(i, j, k)) : nullptr;
  if (leaf) {  // fast path: all 8 samples in one leaf (7 of 8 cells along each axis)
    const uint32_t n = (uint32_t(i & 7) << 6) | (uint32_t(j & 7) << 3) | uint32_t(k & 7);
    v000 = leaf->getValue(n);
    v100 = leaf->getValue(n + 64);
    v010 = leaf->getValue(n + 8);
    v110 = leaf->getValue(n + 72);
    v001 = leaf->getValue(n + 1);
    v101 = leaf->getValue(n + 65);
    v011 = leaf->getValue(n + 9);
    v111 = leaf->getValue(n + 73);
  } else {  // the cell straddles leaves: probe each leaf once, read voxels directly
    float vals[8];
    const_leaf_ptr<AccT> cur = nullptr;
    nanovdb::Coord cur_origin(0x7fffffff);
    for (int c = 0; c < 8; ++c) {
      const nanovdb::Coord q(i + (c & 1), j + ((c >> 1) & 1), k + (c >> 2));
      const nanovdb::Coord qo = q & ~7;
      if (!(qo == cur_origin)) {
        cur = acc.probeLeaf(q);
        cur_origin = qo;
      }
      vals[c] = cur ? cur->getValue((uint32_t(q[0] & 7) << 6) | (uint32_t(q[1] & 7) << 3) | uint32_t(q[2] & 7))
                    : acc.getValue(q);
    }
    v000 = vals[0];
    v100 = vals[1];
    v010 = vals[2];
    v110 = vals[3];
    v001 = vals[4];
    v101 = vals[5];
    v011 = vals[6];
    v111 = vals[7];
  }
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
