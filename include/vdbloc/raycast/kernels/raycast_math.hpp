/// @file raycast_math.hpp
/// @brief Per-ray math of the virtual scanner, written once for the CPU (TBB) and CUDA paths:
/// ray setup in index space, HDDA march through the narrow band, sub-voxel refinement of the
/// shell crossing (trilinear interpolation + bracketing + Illinois regula falsi), normal from the
/// trilinear gradient, and the step of w from the shell back to the surface.
/// GLSL twin: shaders/raycast.comp (held to this by tests/test_raycast_vulkan.cpp).
#pragma once

#include <nanovdb/NanoVDB.h>
#include <nanovdb/util/HDDA.h>
#include <nanovdb/util/Ray.h>

#include "vdbloc/core/hostdev.hpp"
#include "vdbloc/core/kernels/transform_math.hpp"
#include "vdbloc/map/kernels/level_set_math.hpp"

namespace vdbloc::kern {

/// Constants of one cast, shared by all rays (also the layout of the GLSL push constants' head).
struct CastParams {
  float inv_voxel = 20.f;   ///< index units per metre
  float w_m = 0.05f;        ///< shell half thickness [m]
  float min_cos = 0.25f;    ///< incidence cosine floor for the shell correction (caps it at w / min_cos)
  int refine = 1;           ///< 1: sub-voxel refinement + correction; 0: voxel-level hit (entry of the
                            ///< first negative voxel), normal still from the gradient
  int bbox_min[3] = {0, 0, 0};  ///< index bbox of active voxels (inclusive)
  int bbox_max[3] = {0, 0, 0};
  int pad = 0;
};

/// Refinement constants (the GLSL twin uses the same values):
constexpr float kBracketBack = 1.0f;   ///< bracket starts this far before the voxel-level candidate [index]
constexpr float kBracketStep = 1.0f;   ///< [index units]; the shell is >= 2w >= 1.7 voxels thick along any ray
constexpr float kBracketAhead = 2.0f;  ///< bracket search ends this far past the candidate [index]
constexpr int kBackSteps = 12;         ///< backward search for the outside, one voxel per step (grazing rays)
constexpr int kFalsiIters = 3;         ///< Illinois regula-falsi iterations per crossing
constexpr int kExitSteps = 16;         ///< shell exit search: up to 16 voxels past the entry
constexpr float kMidpointBelowCos = 0.3f;  ///< below this incidence cosine: entry/exit midpoint, validated

/// Clips the index-space ray o + t d (|d| = 1) to the box [lo, hi + 1]. Returns false if empty.
VDBLOC_HOSTDEV VDBLOC_INLINE bool clipToBox(const nanovdb::Vec3f& o, const nanovdb::Vec3f& d, const int* lo,
                                            const int* hi, float& t0, float& t1) {
  for (int a = 0; a < 3; ++a) {
    const float l = float(lo[a]) - 1.0f, h = float(hi[a]) + 2.0f;  // one voxel margin for trilinear
    if (d[a] != 0.0f) {
      const float inv = 1.0f / d[a];
      float ta = (l - o[a]) * inv, tb = (h - o[a]) * inv;
      if (ta > tb) {
        const float s = ta;
        ta = tb;
        tb = s;
      }
      t0 = ta > t0 ? ta : t0;
      t1 = tb < t1 ? tb : t1;
    } else if (o[a] < l || o[a] > h) {
      return false;
    }
  }
  return t0 <= t1;
}

/// Node size the march steps over at ijk: the accessor's (1 in a leaf, else the tile/node size),
/// except that a leaf whose values are all >= 0 (leaf minimum, from the grid statistics) holds no
/// voxel-level shell crossing and is stepped over whole (8 voxels).
template <typename AccT, typename RayT>
VDBLOC_HOSTDEV VDBLOC_INLINE uint32_t marchDim(const AccT& acc, const nanovdb::Coord& ijk, const RayT& ray) {
  const auto* leaf = acc.probeLeaf(ijk);
  if (leaf) return leaf->minimum() >= 0.0f ? 8u : 1u;
  return acc.getDim(ijk, ray);
}

/// phi along the index-space ray at time t.
template <typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE float phiAt(const AccT& acc, const nanovdb::Vec3f& o, const nanovdb::Vec3f& d, float t) {
  return sampleTrilinear(acc, o + d * t, nullptr);
}

/// Illinois regula falsi on [ta, tb] with f(ta), f(tb) of opposite signs; returns the root and the
/// trilinear gradient at the last iterate (index units).
template <typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE float falsi(const AccT& acc, const nanovdb::Vec3f& o, const nanovdb::Vec3f& d, float ta,
                                         float fa, float tb, float fb, nanovdb::Vec3f* grad) {
  int side = 0;
  for (int it = 0; it < kFalsiIters; ++it) {
    const float tm = (fa * tb - fb * ta) / (fa - fb);
    const float fm = sampleTrilinear(acc, o + d * tm, it + 1 == kFalsiIters ? grad : nullptr);
    if ((fm < 0.0f) == (fa < 0.0f)) {
      ta = tm;
      fa = fm;
      if (side == -1) fb *= 0.5f;
      side = -1;
    } else {
      tb = tm;
      fb = fm;
      if (side == 1) fa *= 0.5f;
      side = 1;
    }
  }
  return (fa * tb - fb * ta) / (fa - fb);
}

/// Refines a voxel-level candidate at index time tc (the ray entered a voxel whose sample is < 0)
/// to the trilinear phi = 0 crossing t_out, with the gradient there. Returns false if the
/// interpolated field shows no crossing near tc (the march then continues). t_lo bounds the
/// backward search.
template <typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE bool refineCrossing(const AccT& acc, const nanovdb::Vec3f& o, const nanovdb::Vec3f& d,
                                                 float tc, float t_lo, float& t_out, nanovdb::Vec3f& grad) {
  float ta = tc - kBracketBack;
  ta = ta > t_lo ? ta : t_lo;
  float fa = phiAt(acc, o, d, ta);
  // At grazing incidence the interpolated field can go negative well before the first voxel
  // whose sample is negative: walk back (one voxel at a time) to the outside.
  for (int b = 0; b < kBackSteps && fa < 0.0f && ta > t_lo; ++b) {
    ta = ta - 1.0f > t_lo ? ta - 1.0f : t_lo;
    fa = phiAt(acc, o, d, ta);
  }
  if (fa < 0.0f) return false;  // inside since the start of the march (origin in the shell)
  float tb = ta, fb = fa;
  bool found = false;
  while (tb < tc + kBracketAhead) {
    tb = ta + kBracketStep;
    fb = phiAt(acc, o, d, tb);
    if (fb < 0.0f) {
      found = true;
      break;
    }
    ta = tb;
    fa = fb;
  }
  if (!found) return false;
  t_out = falsi(acc, o, d, ta, fa, tb, fb, &grad);
  return true;
}

/// Finds where the ray leaves the shell after entering it at index time t_in (phi back to >= 0),
/// searching at most kExitSteps steps of `step` index units (the caller passes ~1/cos, at least 1:
/// the chord through a shell of thickness 2w >= 1.7 voxels is >= 1.7/cos long). Returns false if
/// the ray stays inside.
template <typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE bool findExit(const AccT& acc, const nanovdb::Vec3f& o, const nanovdb::Vec3f& d, float t_in,
                                           float step, float& t_out) {
  float ta = t_in, fa = -1.0f, tb = t_in, fb = -1.0f;
  for (int s = 0; s < kExitSteps; ++s) {
    tb = ta + step;
    fb = phiAt(acc, o, d, tb);
    if (fb >= 0.0f) {
      if (s == 0) fa = phiAt(acc, o, d, ta);
      if (!(fa < 0.0f)) fa = -1e-6f;
      t_out = falsi(acc, o, d, ta, fa, tb, fb, nullptr);
      return true;
    }
    ta = tb;
    fa = fb;
  }
  return false;
}

/// Turns a refined shell crossing (index time tc, gradient g there) into a surface hit. The normal
/// is the gradient at the crossing (outside the surface, where the field is linear). The surface
/// lies between the shell entry and exit: for a locally planar surface w / cos(incidence) past the
/// entry, and exactly at the entry/exit midpoint. Near normal incidence the planar step is used
/// (cheap, exact for planes); below kMidpointBelowCos the midpoint (robust on curved surfaces),
/// falling back to the planar step capped at w / min_cos, and the hit is then accepted only if it
/// lands near the surface (u < w / 2): a ray that only brushes the shell (a silhouette) is no hit.
/// Without refinement (voxel-level mode) tc is the voxel entry and the range is tc itself.
/// Returns false for a brush (the march goes on); true for a surface at t_m (whatever the range window).
template <typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE bool surfaceHit(const AccT& acc, const CastParams& P, const nanovdb::Vec3f& o,
                                             const nanovdb::Vec3f& d, float tc, nanovdb::Vec3f g, float& t_m,
                                             nanovdb::Vec3f& n, bool refine) {
  if (!refine) sampleTrilinear(acc, o + d * tc, &g);
  const float gl = g.length();
  n = gl > 0.0f ? g * (1.0f / gl) : -d;
  float c = -n.dot(d);  // incidence cosine; > 0 when the shell faces the origin
  if (c < 0.0f) {
    n = -n;
    c = -c;
  }
  float t = tc;
  if (refine) {
    if (c >= kMidpointBelowCos) {
      t += P.w_m * P.inv_voxel / c;
    } else {
      float t_out;
      const float step = kBracketStep;
      if (findExit(acc, o, d, tc, step, t_out)) t = 0.5f * (tc + t_out);
      else t += P.w_m * P.inv_voxel / (c > P.min_cos ? c : P.min_cos);
      const float u = phiAt(acc, o, d, t) + P.w_m;
      if (!(u < 0.5f * P.w_m)) return false;
    }
  }
  t_m = t / P.inv_voxel;
  return true;
}

/// Casts one ray. o_w: origin [m]; d_w: direction (normalised here; zero/NaN never hits);
/// [tmin_m, tmax_m]: range window. On a hit returns true with t_m = range along the unit ray [m]
/// and n = unit normal (map frame) facing the ray origin.
template <typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE bool castRay(const AccT& acc, const CastParams& P, const nanovdb::Vec3f& o_w,
                                          nanovdb::Vec3f d_w, float tmin_m, float tmax_m, float& t_m,
                                          nanovdb::Vec3f& n) {
  const float len = d_w.length();
  if (!(len > 1e-6f) || !(len < 1e30f)) return false;  // zero, NaN or inf direction
  d_w = d_w * (1.0f / len);
  if (!(o_w[0] == o_w[0]) || !(o_w[1] == o_w[1]) || !(o_w[2] == o_w[2])) return false;
  const nanovdb::Vec3f o = o_w * P.inv_voxel;  // index space; |d| = 1 so index t = metres * inv_voxel
  const nanovdb::Vec3f& d = d_w;
  // March from the origin (a surface closer than tmin_m blocks the ray, as on a real sensor).
  float t0 = 0.0f, t1 = tmax_m * P.inv_voxel;
  if (!(t1 >= 0.0f)) return false;
  const float t_first = t0;
  if (!clipToBox(o, d, P.bbox_min, P.bbox_max, t0, t1)) return false;

  using RayT = nanovdb::Ray<float>;
  const RayT ray(o, d, t0, t1);
  // positions as o + d * t (nanovdb::Ray::operator() calls fmaf: a libm call without -mfma)
  nanovdb::Coord ijk = nanovdb::RoundDown<nanovdb::Coord>(o + d * t0);
  // The leaf the march is in (null outside leaves): voxel reads and "still in this leaf" tests
  // go to it directly, without a tree lookup per step.
  using LeafPtr = const_leaf_ptr<AccT>;
  LeafPtr leaf = acc.probeLeaf(ijk);
  uint32_t dim = leaf ? (leaf->minimum() >= 0.0f ? 8u : 1u) : acc.getDim(ijk, ray);
  nanovdb::HDDA<RayT, nanovdb::Coord> hdda(ray, int(dim));
  bool armed = t0 > t_first + 1e-4f;  // entered the box from outside: nothing behind us
  float t_skip = t0;                  // candidates before this were examined already
  while (true) {
    if (hdda.dim() == 1) {
      const nanovdb::Coord& vx = hdda.voxel();
      const float v = (leaf && (vx & ~7) == leaf->origin())
                          ? leaf->getValue((uint32_t(vx[0] & 7) << 6) | (uint32_t(vx[1] & 7) << 3) | uint32_t(vx[2] & 7))
                          : acc.getValue(vx);
      if (v < 0.0f) {
        if (armed && hdda.time() >= t_skip) {
          nanovdb::Vec3f g(0.0f);
          if (!P.refine) {
            if (surfaceHit(acc, P, o, d, hdda.time(), g, t_m, n, false)) return t_m >= tmin_m && t_m <= tmax_m;
          } else {
            float tw;
            if (refineCrossing(acc, o, d, hdda.time(), t0, tw, g)) {
              // the first surface ends the ray: one closer than tmin_m blocks it, as on a real sensor
              if (surfaceHit(acc, P, o, d, tw, g, t_m, n, true)) return t_m >= tmin_m && t_m <= tmax_m;
              t_skip = tw + kBracketAhead + 1.0f;  // a grazing brush of the shell: look further on
            } else {
              t_skip = hdda.time() + kBracketAhead;  // the interpolated field was searched up to here
            }
          }
        }
      } else {
        armed = true;
      }
    } else {
      armed = true;
    }
    if (!hdda.step()) break;
    // the voxel / node the ray has just entered (exact integer stepping; no probe position, unlike
    // ZeroCrossing's ray(t + 1.0001))
    ijk = hdda.voxel();
    if (!(hdda.dim() == 1 && leaf && (ijk & ~7) == leaf->origin())) {
      leaf = acc.probeLeaf(ijk);
      dim = leaf ? (leaf->minimum() >= 0.0f ? 8u : 1u) : acc.getDim(ijk, ray);
      hdda.update(ray, int(dim));
    }
  }
  return false;
}

/// The naive baseline: plain nanovdb::ZeroCrossing (voxel-quantised, no normal) on the same grid.
template <typename GridT, typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE bool castRayNaive(const GridT& grid, AccT& acc, const nanovdb::Vec3f& o_w,
                                               const nanovdb::Vec3f& d_w, float& t_m) {
  nanovdb::Ray<float> iRay = nanovdb::Ray<float>(o_w, d_w).worldToIndexF(grid);
  nanovdb::Coord ijk;
  float v = 0.f, t = 0.f;
  if (!nanovdb::ZeroCrossing(iRay, acc, ijk, v, t)) return false;
  t_m = t / grid.worldToIndexDirF(d_w).length();
  return true;
}

/// Method of a cast: the refined (or voxel-level, per CastParams::refine) march, or the naive baseline.
enum CastMode : int { kCastShell = 0, kCastNaive = 1 };

/// Everything one sensor ray produces.
struct RayOut {
  float range = 0.f;        ///< [m] along the unit ray; 0 when no hit
  int map_point = -1;       ///< nearest map point of the hit voxel, -1 when none
  int hit = 0;
  float p_sensor[3] = {0.f, 0.f, 0.f};
  float p_map[3] = {0.f, 0.f, 0.f};
  float n_map[3] = {0.f, 0.f, 0.f};
};

/// One ray of a sensor at pose T (sensor -> map): direction dir_s (sensor frame, xyz), range window.
/// iacc may be null (no map-point lookup).
template <typename GridT, typename AccT, typename IAccT>
VDBLOC_HOSTDEV VDBLOC_INLINE void castSensorRay(const GridT& grid, AccT& acc, const IAccT* iacc, const CastParams& P,
                                                int mode, const Rigid3f& T, const float* dir_s, float min_r,
                                                float max_r, RayOut& out) {
  out = RayOut();
  const nanovdb::Vec3f o(T.m[3], T.m[7], T.m[11]);
  const nanovdb::Vec3f d(T.m[0] * dir_s[0] + T.m[1] * dir_s[1] + T.m[2] * dir_s[2],
                         T.m[4] * dir_s[0] + T.m[5] * dir_s[1] + T.m[6] * dir_s[2],
                         T.m[8] * dir_s[0] + T.m[9] * dir_s[1] + T.m[10] * dir_s[2]);
  float t = 0.f;
  nanovdb::Vec3f n(0.f);
  bool hit;
  if (mode == kCastNaive) {
    const float len = d.length();
    hit = len > 1e-6f && len < 1e30f && castRayNaive(grid, acc, o, d * (1.0f / len), t) && t >= min_r && t <= max_r;
  } else {
    hit = castRay(acc, P, o, d, min_r, max_r, t, n);
  }
  if (!hit) return;
  const float sl = nanovdb::Vec3f(dir_s[0], dir_s[1], dir_s[2]).length();  // sensor-frame direction length
  const float ts = t / sl;
  out.hit = 1;
  out.range = t;
  for (int a = 0; a < 3; ++a) out.p_sensor[a] = dir_s[a] * ts;
  const float dl = d.length();
  for (int a = 0; a < 3; ++a) out.p_map[a] = o[a] + d[a] * (t / dl);
  out.n_map[0] = n[0];
  out.n_map[1] = n[1];
  out.n_map[2] = n[2];
  if (iacc) {
    const nanovdb::Vec3f q(out.p_map[0] * P.inv_voxel + 0.5f, out.p_map[1] * P.inv_voxel + 0.5f, out.p_map[2] * P.inv_voxel + 0.5f);
    out.map_point = iacc->getValue(nanovdb::RoundDown<nanovdb::Coord>(q));
  }
}

}  // namespace vdbloc::kern
