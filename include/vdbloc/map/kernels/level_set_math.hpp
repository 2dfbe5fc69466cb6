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

/// floor(x) as an integer, for |x| < 2^31. On the host one truncating conversion and a compare:
/// without SSE4.1 (the library's baseline x86-64 flags) floorf is a long bit-twiddling sequence,
/// which was ~15 % of the CPU raycast.
VDBLOC_HOSTDEV VDBLOC_INLINE int32_t floorToInt(float x) {
#if defined(__CUDA_ARCH__)
  return int32_t(floorf(x));
#else
  const int32_t i = int32_t(x);  // rounds toward zero
  return i - int32_t(x < float(i));
#endif
}

/// The 8 grid values at the corners of the cell with lower corner (i, j, k), in the order
/// c = dx + 2 dy + 4 dz (v[0] = v000, v[1] = v100, v[2] = v010, ... v[7] = v111). Voxels are read
/// from their leaf directly: one leaf in 7 of 8 cells along each axis, else each distinct leaf is
/// probed once (a missing leaf gives the tile / background value).
template <typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE void loadCorners(const AccT& acc, int32_t i, int32_t j, int32_t k, float* v) {
  const bool sx = (i & 7) == 7, sy = (j & 7) == 7, sz = (k & 7) == 7;
  if (!(sx || sy || sz)) {
    const const_leaf_ptr<AccT> leaf = acc.probeLeaf(nanovdb::Coord(i, j, k));
    if (leaf) {  // fast path: all 8 samples in one leaf
      const uint32_t n = (uint32_t(i & 7) << 6) | (uint32_t(j & 7) << 3) | uint32_t(k & 7);
      v[0] = leaf->getValue(n);
      v[1] = leaf->getValue(n + 64);
      v[2] = leaf->getValue(n + 8);
      v[3] = leaf->getValue(n + 72);
      v[4] = leaf->getValue(n + 1);
      v[5] = leaf->getValue(n + 65);
      v[6] = leaf->getValue(n + 9);
      v[7] = leaf->getValue(n + 73);
      return;
    }
  }
  // the cell straddles leaves (or has none): each distinct leaf probed once
  const_leaf_ptr<AccT> leaves[8];
  unsigned probed = 0u;
  for (int c = 0; c < 8; ++c) {
    const int dx = c & 1, dy = (c >> 1) & 1, dz = c >> 2;
    const nanovdb::Coord q(i + dx, j + dy, k + dz);
    const int l = (sx ? dx : 0) | ((sy ? dy : 0) << 1) | ((sz ? dz : 0) << 2);
    if (!(probed & (1u << l))) {
      leaves[l] = acc.probeLeaf(q);
      probed |= 1u << l;
    }
    v[c] = leaves[l] ? leaves[l]->getValue((uint32_t(q[0] & 7) << 6) | (uint32_t(q[1] & 7) << 3) | uint32_t(q[2] & 7))
                     : acc.getValue(q);
  }
}

/// Trilinear interpolation of the cell's corner values v (loadCorners order) at local coordinates
/// (u, v, w) in [0, 1]^3; grad_index (if non-null) receives the exact derivative of the interpolant.
VDBLOC_HOSTDEV VDBLOC_INLINE float interpCorners(const float* c, float u, float v, float w, nanovdb::Vec3f* grad_index) {
  const float v000 = c[0], v100 = c[1], v010 = c[2], v110 = c[3], v001 = c[4], v101 = c[5], v011 = c[6], v111 = c[7];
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

/// phi at index-space position xi by trilinear interpolation of the 8 surrounding samples.
/// If grad_index is non-null it receives d phi / d xi (metres per index unit; divide by voxel_m for
/// per metre). The gradient is the exact derivative of the interpolant inside the cell.
template <typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE float sampleTrilinear(const AccT& acc, const nanovdb::Vec3f& xi,
                                                   nanovdb::Vec3f* grad_index) {
  const int32_t i = floorToInt(xi[0]), j = floorToInt(xi[1]), k = floorToInt(xi[2]);
  float c[8];
  loadCorners(acc, i, j, k, c);
  return interpCorners(c, xi[0] - float(i), xi[1] - float(j), xi[2] - float(k), grad_index);
}

}  // namespace vdbloc::kern
