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

namespace detail {
VDBLOC_HOSTDEV VDBLOC_INLINE float mfloor(float v) { return floorf(v); }
VDBLOC_HOSTDEV VDBLOC_INLINE double mfloor(double v) { return floor(v); }
VDBLOC_HOSTDEV VDBLOC_INLINE float mabs(float v) { return fabsf(v); }
VDBLOC_HOSTDEV VDBLOC_INLINE double mabs(double v) { return fabs(v); }
VDBLOC_HOSTDEV VDBLOC_INLINE void msincos(float a, float* s, float* c) { *s = sinf(a); *c = cosf(a); }
VDBLOC_HOSTDEV VDBLOC_INLINE void msincos(double a, double* s, double* c) { *s = sin(a); *c = cos(a); }
}  // namespace detail

/// Amanatides-Woo march through a row-major class grid (origin at the lower-left corner of cell
/// (0, 0)): range to the first occupied (or, with semi_blocks, semi-occupied) cell along the ray,
/// or max_range. *hit receives the class of the stopping cell (kFree when nothing was hit). Real is
/// float for the AMCL batch (CPU and CUDA) and double for OccupancyGrid::castRay.
template <typename Real>
VDBLOC_HOSTDEV VDBLOC_INLINE Real gridRayMarch(const std::uint8_t* cells, int width, int height, Real res,
                                               Real origin_x, Real origin_y, Real x, Real y, Real angle,
                                               Real max_range, bool semi_blocks, std::uint8_t* hit) {
  *hit = kFree;
  Real dx, dy;
  detail::msincos(angle, &dy, &dx);
  const Real gx = (x - origin_x) / res, gy = (y - origin_y) / res;
  int ix = static_cast<int>(detail::mfloor(gx)), iy = static_cast<int>(detail::mfloor(gy));
  const int step_x = dx > Real(0) ? 1 : -1, step_y = dy > Real(0) ? 1 : -1;
  const Real big = Real(1e30);
  const Real tdx = dx != Real(0) ? detail::mabs(Real(1) / dx) : big;
  const Real tdy = dy != Real(0) ? detail::mabs(Real(1) / dy) : big;
  Real tmx = dx != Real(0) ? (dx > Real(0) ? (static_cast<Real>(ix + 1) - gx) : (gx - static_cast<Real>(ix))) * tdx : big;
  Real tmy = dy != Real(0) ? (dy > Real(0) ? (static_cast<Real>(iy + 1) - gy) : (gy - static_cast<Real>(iy))) * tdy : big;
  const Real tmax = max_range / res;
  Real t = Real(0);
  while (t <= tmax) {
    if (ix < 0 || iy < 0 || ix >= width || iy >= height) break;  // rays leaving the map hit nothing
    const std::uint8_t c = cells[static_cast<std::size_t>(iy) * static_cast<std::size_t>(width) + static_cast<std::size_t>(ix)];
    if (c == kOccupied || (semi_blocks && c == kSemi)) {
      *hit = c;
      return t * res;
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

/// gridRayMarch over the AMCL grid view, in float.
VDBLOC_HOSTDEV VDBLOC_INLINE float castRay(const GridView& g, float x, float y, float angle, float max_range,
                                           bool semi_blocks, std::uint8_t* hit) {
  return gridRayMarch<float>(g.cells, g.width, g.height, g.res, g.origin_x, g.origin_y, x, y, angle, max_range,
                             semi_blocks, hit);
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
