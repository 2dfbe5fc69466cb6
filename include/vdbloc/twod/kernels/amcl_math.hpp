/// @file amcl_math.hpp
/// @brief Per-particle AMCL measurement math shared verbatim by the CPU batch (TBB) and the CUDA
/// kernel: likelihood-field lookup and the beam model with an Amanatides-Woo grid raycast.
/// All in float; the CPU path calls exactly these functions.
#pragma once

#include <cmath>
#include <cstdint>

#include "vdbloc/core/hostdev.hpp"

namespace vdbloc::twod::kern {

/// Cell classes as stored in OccupancyGrid::cells().
constexpr std::uint8_t kFree = 0, kOccupied = 1, kSemi = 2;

struct GridView {
  const std::uint8_t* cells = nullptr;  ///< CellClass bytes, row-major from the bottom row
  const float* lf_logp = nullptr;       ///< likelihood-field log-probability per cell
  int width = 0, height = 0;
  float res = 0.05f, origin_x = 0.f, origin_y = 0.f;
  float lf_outside = 0.f;               ///< log-probability of endpoints outside the grid
};

struct BeamParams {
  float z_hit, z_short, z_max, z_rand, sigma_hit, lambda_short, z_semi, sigma_semi, max_range;
  int any_semi;
};

/// Sum of likelihood-field log-probabilities of the laser-frame endpoints (ex, ey) seen from
/// laser pose (x, y, th).
VDBLOC_HOSTDEV VDBLOC_INLINE float lfLogLik(const GridView& g, float x, float y, float th, const float* ex,
                                            const float* ey, int n) {
  const float ir = 1.f / g.res;
  const float c = cosf(th) * ir, s = sinf(th) * ir;
  const float ox = (x - g.origin_x) * ir, oy = (y - g.origin_y) * ir;
  const float W = static_cast<float>(g.width), H = static_cast<float>(g.height);
  float sum = 0.f;
  for (int k = 0; k < n; ++k) {
    const float gx = ox + c * ex[k] - s * ey[k];
    const float gy = oy + s * ex[k] + c * ey[k];
    const bool in = gx >= 0.f && gy >= 0.f && gx < W && gy < H;
    sum += in ? g.lf_logp[static_cast<std::size_t>(static_cast<int>(gy)) * static_cast<std::size_t>(g.width) +
                          static_cast<std::size_t>(static_cast<int>(gx))]
              : g.lf_outside;
  }
  return sum;
}

/// Range to the first occupied (or, with semi_blocks, semi-occupied) cell along the ray, or
/// max_range. *hit receives the class of the stopping cell (kFree when nothing was hit).
VDBLOC_HOSTDEV VDBLOC_INLINE float castRay(const GridView& g, float x, float y, float angle, float max_range,
                                           bool semi_blocks, std::uint8_t* hit) {
  *hit = kFree;
  const float dx = cosf(angle), dy = sinf(angle);
  const float gx = (x - g.origin_x) / g.res, gy = (y - g.origin_y) / g.res;
  int ix = static_cast<int>(floorf(gx)), iy = static_cast<int>(floorf(gy));
  const int step_x = dx > 0.f ? 1 : -1, step_y = dy > 0.f ? 1 : -1;
  const float big = 1e30f;
  const float tdx = dx != 0.f ? fabsf(1.f / dx) : big, tdy = dy != 0.f ? fabsf(1.f / dy) : big;
  float tmx = dx != 0.f ? (dx > 0.f ? (static_cast<float>(ix + 1) - gx) : (gx - static_cast<float>(ix))) * tdx : big;
  float tmy = dy != 0.f ? (dy > 0.f ? (static_cast<float>(iy + 1) - gy) : (gy - static_cast<float>(iy))) * tdy : big;
  const float tmax = max_range / g.res;
  float t = 0.f;
  while (t <= tmax) {
    if (ix < 0 || iy < 0 || ix >= g.width || iy >= g.height) break;
    const std::uint8_t c = g.cells[static_cast<std::size_t>(iy) * static_cast<std::size_t>(g.width) + static_cast<std::size_t>(ix)];
    if (c == kOccupied || (semi_blocks && c == kSemi)) {
      *hit = c;
      return t * g.res;
    }
    if (tmx < tmy) {
      t = tmx;
      tmx += tdx;
      ix += step_x;
    } else {
      t = tmy;
      tmy += tdy;
      iy += step_y;
    }
  }
  return max_range;
}

/// Beam-model log-likelihood (Probabilistic Robotics Table 6.1 + the semi-occupied component) of
/// ranges r at laser-frame angles ang from laser pose (x, y, th).
VDBLOC_HOSTDEV VDBLOC_INLINE float beamLogLik(const GridView& g, const BeamParams& p, float x, float y, float th,
                                              const float* r, const float* ang, const std::uint8_t* is_max, int n) {
  const float inv_sqrt_2pi = 0.3989422804f;
  const float norm_hit = inv_sqrt_2pi / p.sigma_hit, norm_semi = inv_sqrt_2pi / p.sigma_semi;
  float sum = 0.f;
  for (int k = 0; k < n; ++k) {
    const float a = th + ang[k];
    std::uint8_t hit, hit2;
    const float zs = castRay(g, x, y, a, p.max_range, false, &hit);  // semi-occupied cells transparent
    float zsemi = zs;
    hit2 = hit;
    if (p.any_semi) zsemi = castRay(g, x, y, a, p.max_range, true, &hit2);
    const float z = r[k];
    float q = 0.f;
    if (is_max[k]) {
      q += p.z_max;
    } else {
      const float dz = z - zs;
      q += p.z_hit * norm_hit * expf(-dz * dz / (2.f * p.sigma_hit * p.sigma_hit));
      if (z < zs) q += p.z_short * p.lambda_short * expf(-p.lambda_short * z) / (1.f - expf(-p.lambda_short * zs) + 1e-12f);
      if (p.any_semi && hit2 == kSemi && zsemi < zs) {
        const float ds = z - zsemi;
        q += p.z_semi * norm_semi * expf(-ds * ds / (2.f * p.sigma_semi * p.sigma_semi));
      }
    }
    q += p.z_rand / p.max_range;
    sum += logf(q);
  }
  return sum;
}

}  // namespace vdbloc::twod::kern
