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

#include <type_traits>
#include <utility>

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
  int max_brushes = 8;      ///< kMaxBrushes by default (RaycastSettings::max_brushes; the GLSL twin gets it as
                            ///< a push constant); the CUDA backend's VDBLOC_CUDA_RAYCAST brushes=N overrides it
};

/// Refinement constants (the GLSL twin uses the same values):
constexpr float kBracketBack = 1.0f;   ///< the backward search (grazing rays) reaches this far before the candidate
constexpr int kBackSteps = 12;         ///< ... plus this many voxels [index units]
constexpr float kBracketAhead = 2.0f;  ///< the forward search ends in the cell entered this far past the candidate [index]
constexpr int kFalsiIters = 3;         ///< Illinois regula-falsi iterations per crossing (inside one cell)
constexpr int kExitSteps = 16;         ///< shell exit search: up to 16 voxels past the entry ...
constexpr float kExitStep = 1.0f;      ///< ... sampled every voxel. A 2-voxel step (slightly faster casts)
                                       ///< moved 1 % of hits by > 1 mm and the default localization ATE on the
                                       ///< demo from 0.010 to 0.015 m; a chord-scaled step changed grazing hits
constexpr int kMaxCells = 64;          ///< cells one search may visit (>= the reach above x sqrt(3))
constexpr float kMidpointBelowCos = 0.3f;  ///< below this incidence cosine: entry/exit midpoint, validated
/// A ray that has brushed the shell this many times without meeting the surface ends as a miss.
/// Such rays skim a surface at about the shell's height (on hdl_map mostly downward rays that pass
/// through gaps of a sparse ground and dip in and out of its shell for metres): each dip is a
/// refinement plus an exit search, and the few rays with dozens of dips (the worst 72 of OS0-128)
/// set the latency of a one-pose cast on a GPU. On hdl_map at 4 ring poses (524k rays) 1,433 rays
/// brush more than 8 times; 617 of them used to hit something metres further on, past the surface
/// they were skimming, the others ended as misses anyway; the costliest remaining ray does 7x less
/// work than the costliest before.
constexpr int kMaxBrushes = 8;
static_assert(kMaxBrushes == CastParams().max_brushes, "CastParams::max_brushes defaults to kMaxBrushes");

/// Calls f(std::integral_constant<int, a>) for a runtime axis a in {0, 1, 2}: per-axis arrays are
/// then indexed by constants, so the GPU keeps them in registers (a runtime index puts the whole
/// array in local memory). The arithmetic is unchanged.
template <typename F>
VDBLOC_HOSTDEV VDBLOC_INLINE void withAxis(int a, const F& f) {
  if (a == 0) f(std::integral_constant<int, 0>());
  else if (a == 1) f(std::integral_constant<int, 1>());
  else f(std::integral_constant<int, 2>());
}

/// Clips the index-space ray o + t d (|d| = 1) to the box [lo, hi + 1]. Returns false if empty.
VDBLOC_HOSTDEV VDBLOC_INLINE bool clipToBox(const nanovdb::Vec3f& o, const nanovdb::Vec3f& d, const int* lo,
                                            const int* hi, float& t0, float& t1) {
  VDBLOC_UNROLL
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

/// phi along the index-space ray at time t.
template <typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE float phiAt(const AccT& acc, const nanovdb::Vec3f& o, const nanovdb::Vec3f& d, float t) {
  return sampleTrilinear(acc, o + d * t, nullptr);
}

/// The ray in index space (|d| = 1) with what cell stepping needs: step sign and 1/d per axis.
struct IndexRay {
  nanovdb::Vec3f o, d;
  float inv[3];  ///< 1/d; 0 on an axis the ray does not move along (flagged by moving)
  int s[3];      ///< step direction, +1 or -1
  bool moving[3];
  VDBLOC_HOSTDEV IndexRay() {}
  VDBLOC_HOSTDEV IndexRay(const nanovdb::Vec3f& o_, const nanovdb::Vec3f& d_) : o(o_), d(d_) {
    VDBLOC_UNROLL
    for (int a = 0; a < 3; ++a) {
      moving[a] = d[a] != 0.0f;
      s[a] = d[a] < 0.0f ? -1 : 1;
      inv[a] = moving[a] ? 1.0f / d[a] : 0.0f;
    }
  }
  /// Time at which the ray crosses the plane x_a = b (a moving axis).
  VDBLOC_HOSTDEV VDBLOC_INLINE float cross(int a, int b) const { return (float(b) - o[a]) * inv[a]; }
};

/// One voxel cell [x, x + 1)^3 on the ray: its 8 corner values (the trilinear interpolant there,
/// exact along the ray between t_in and t_out) and the faces the ray enters and leaves it by.
/// Refinement walks from cell to cell: one load of 8 values per cell, every evaluation inside a
/// cell is arithmetic only.
struct RayCell {
  int x[3];
  float v[8];
  float lo[3], hi[3];  ///< per axis: times the ray crosses the cell's entry / exit plane
  float t_in, t_out;   ///< max(lo), min(hi)
  int ax_in, ax_out;

  VDBLOC_HOSTDEV VDBLOC_INLINE void minmax() {
    const float l01 = lo[1] > lo[0] ? lo[1] : lo[0], h01 = hi[1] < hi[0] ? hi[1] : hi[0];
    ax_in = lo[1] > lo[0] ? 1 : 0;
    ax_in = lo[2] > l01 ? 2 : ax_in;
    ax_out = hi[1] < hi[0] ? 1 : 0;
    ax_out = hi[2] < h01 ? 2 : ax_out;
    t_in = lo[2] > l01 ? lo[2] : l01;
    t_out = hi[2] < h01 ? hi[2] : h01;
  }
  template <typename AccT>
  VDBLOC_HOSTDEV VDBLOC_INLINE void load(const AccT& acc, const IndexRay& R, int i, int j, int k) {
    x[0] = i;
    x[1] = j;
    x[2] = k;
    VDBLOC_UNROLL
    for (int a = 0; a < 3; ++a) {
      if (R.moving[a]) {
        lo[a] = R.cross(a, x[a] + (R.s[a] < 0 ? 1 : 0));
        hi[a] = R.cross(a, x[a] + (R.s[a] > 0 ? 1 : 0));
      } else {  // never crossed
        lo[a] = -3.0e38f;
        hi[a] = 3.0e38f;
      }
    }
    minmax();
    loadCorners(acc, i, j, k, v);
  }
  /// The next cell along the ray (dir > 0: across the exit face) or the previous one (dir < 0);
  /// only the crossed axis' plane times change (the same expressions as load(): same values).
  template <typename AccT>
  VDBLOC_HOSTDEV VDBLOC_INLINE void step(const AccT& acc, const IndexRay& R, int dir) {
    if (dir > 0) {
      withAxis(ax_out, [&](auto a) {
        x[a] += R.s[a];
        lo[a] = hi[a];
        hi[a] = R.cross(a, x[a] + (R.s[a] > 0 ? 1 : 0));
      });
    } else {
      withAxis(ax_in, [&](auto a) {
        x[a] -= R.s[a];
        hi[a] = lo[a];
        lo[a] = R.cross(a, x[a] + (R.s[a] < 0 ? 1 : 0));
      });
    }
    minmax();
    loadCorners(acc, x[0], x[1], x[2], v);
  }
  /// phi (and its index-space gradient) on the ray at time t, from this cell's corners.
  VDBLOC_HOSTDEV VDBLOC_INLINE float phi(const IndexRay& R, float t, nanovdb::Vec3f* grad) const {
    float l[3];
    VDBLOC_UNROLL
    for (int a = 0; a < 3; ++a) {
      const float u = R.o[a] + R.d[a] * t - float(x[a]);
      l[a] = u < 0.0f ? 0.0f : (u > 1.0f ? 1.0f : u);
    }
    return interpCorners(v, l[0], l[1], l[2], grad);
  }
};

/// Illinois regula falsi on [ta, tb] with f(ta), f(tb) of opposite signs, kFalsiIters steps;
/// `f(t, last)` evaluates the distance at t (`last`: the final iterate). Returns the root.
template <typename F>
VDBLOC_HOSTDEV VDBLOC_INLINE float illinois(const F& f, float ta, float fa, float tb, float fb) {
  int side = 0;
  for (int it = 0; it < kFalsiIters; ++it) {
    const float tm = (fa * tb - fb * ta) / (fa - fb);
    const float fm = f(tm, it + 1 == kFalsiIters);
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

/// Illinois regula falsi inside cell K (its 8 corner values); the trilinear gradient at the last
/// iterate goes to *grad (index units).
VDBLOC_HOSTDEV VDBLOC_INLINE float falsi(const RayCell& K, const IndexRay& R, float ta, float fa, float tb, float fb,
                                         nanovdb::Vec3f* grad) {
  return illinois([&](float t, bool last) { return K.phi(R, t, last ? grad : nullptr); }, ta, fa, tb, fb);
}

/// Illinois regula falsi on [ta, tb] (f(ta) < 0 <= f(tb)) sampling the grid (the bracket may span cells).
template <typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE float falsiSampled(const AccT& acc, const IndexRay& R, float ta, float fa, float tb, float fb) {
  return illinois([&](float t, bool) { return phiAt(acc, R.o, R.d, t); }, ta, fa, tb, fb);
}

/// Refines a voxel-level candidate (the ray entered cell (cx, cy, cz), whose lower corner is < 0,
/// at index time tc) to the first phi = 0 crossing of the trilinear field along the ray, t_out,
/// with the gradient there; K is left at the cell holding it. The walk goes back from the
/// candidate cell while the field at the cell entry is already negative (grazing rays: the
/// interpolant can cross well before the first negative corner; at most kBracketBack + kBackSteps
/// voxels, never before t_lo), then forward to the first cell the ray leaves with phi < 0 (up to
/// the cell entered kBracketAhead past tc), and solves inside that cell. Returns false if the
/// field shows no crossing there (the march then continues).
template <typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE bool refineCrossing(const AccT& acc, const IndexRay& R, int cx, int cy, int cz, float tc,
                                                 float t_lo, RayCell& K, float& t_out, nanovdb::Vec3f& grad) {
  K.load(acc, R, cx, cy, cz);
  float ta = K.t_in > t_lo ? K.t_in : t_lo;
  float fa = K.phi(R, ta, nullptr);
  const float t_back = tc - (kBracketBack + float(kBackSteps));
  int n = 0;
  while (fa < 0.0f) {  // inside at the cell entry: the crossing is further back
    if (!(ta > t_lo) || !(ta > t_back) || ++n > kMaxCells) return false;  // inside since the march start
    K.step(acc, R, -1);
    ta = K.t_in > t_lo ? K.t_in : t_lo;
    fa = K.phi(R, ta, nullptr);
  }
  while (true) {
    const float tb = K.t_out;
    const float fb = K.phi(R, tb, nullptr);
    if (fb < 0.0f) {
      t_out = falsi(K, R, ta, fa, tb, fb, &grad);
      return true;
    }
    if (!(K.t_in < tc + kBracketAhead) || ++n > kMaxCells) return false;
    K.step(acc, R, 1);
    ta = tb;
    fa = K.phi(R, ta, nullptr);
    if (fa < 0.0f) {  // the crossing is on the shared face (rounding between the two cells)
      t_out = ta;
      K.phi(R, ta, &grad);
      return true;
    }
  }
}

/// Finds where the ray leaves the shell after entering it at index time t_in (phi back to >= 0),
/// sampling ahead in steps of `step` index units for at most kExitSteps, then Illinois on the last
/// step (samples: the bracket may span cells). Returns false if the ray stays inside.
template <typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE bool findExit(const AccT& acc, const IndexRay& R, float t_in, float step, float& t_out) {
  // One sample at a time, on the GPU too. Batches of 4 samples taken together (one memory round
  // trip each) made the wavefront refinement pass 1.5x slower on the H100 (hdl_map OS0-128 x 64:
  // 6.95 against 4.59 ms). Counted on the CPU since (session 15, hdl_map OS0-128 x 4 poses): a
  // search takes 8.6 samples on average, 71 % find the exit (median at sample 4), 29 % run all 16.
  float ta = t_in, fa = -1e-6f;  // the entry root itself: inside just past it
  const float t_end = t_in + float(kExitSteps);
  while (ta < t_end) {
    const float tb = ta + step;
    const float fb = phiAt(acc, R.o, R.d, tb);
    if (fb >= 0.0f) {
      t_out = falsiSampled(acc, R, ta, fa, tb, fb);
      return true;
    }
    ta = tb;
    fa = fb;
  }
  return false;
}

/// findExit with its samples read B at a time (they lie at fixed times: t_in + step, + step, ...),
/// then tested in order: the same samples, decisions and result as findExit, in ceil(n / B)
/// memory round trips instead of n (at most B - 1 samples past the exit, or past the search's end,
/// are read for nothing). For CUDA experiments (VDBLOC_CUDA_RAYCAST exit_batch=B: the wavefront's
/// exit pass, where few registers are live, and the fused kernel); see findExit for why the
/// default paths sample one at a time.
template <int B, typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE bool findExitBatched(const AccT& acc, const IndexRay& R, float t_in, float step,
                                                  float& t_out) {
  float ta = t_in, fa = -1e-6f;  // as findExit
  const float t_end = t_in + float(kExitSteps);
  while (ta < t_end) {
    float tb[B], fb[B];
    float t = ta;
    VDBLOC_UNROLL
    for (int q = 0; q < B; ++q) {
      t = t + step;  // findExit's tb = ta + step, sample by sample
      tb[q] = t;
    }
    VDBLOC_UNROLL
    for (int q = 0; q < B; ++q) fb[q] = phiAt(acc, R.o, R.d, tb[q]);
    VDBLOC_UNROLL
    for (int q = 0; q < B; ++q) {
      if (!(ta < t_end)) return false;  // findExit would have stopped before this sample
      if (fb[q] >= 0.0f) {
        t_out = falsiSampled(acc, R, ta, fa, tb[q], fb[q]);
        return true;
      }
      ta = tb[q];
      fa = fb[q];
    }
  }
  return false;
}

/// The shell exit search, one sample at a time (B = 1: findExit) or B at a time (findExitBatched).
template <int B, typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE bool exitSearch(const AccT& acc, const IndexRay& R, float t_in, float step, float& t_out) {
  if constexpr (B > 1) return findExitBatched<B>(acc, R, t_in, step, t_out);
  else return findExit(acc, R, t_in, step, t_out);
}

/// Turns a refined shell crossing (index time tc in cell K, gradient g there) into a surface hit.
/// The normal is the gradient at the crossing (outside the surface, where the field is linear). The
/// surface lies between the shell entry and exit: for a locally planar surface w / cos(incidence)
/// past the entry, and exactly at the entry/exit midpoint. Near normal incidence the planar step is
/// used (cheap, exact for planes); below kMidpointBelowCos the midpoint (robust on curved surfaces),
/// falling back to the planar step capped at w / min_cos, and the hit is then accepted only if it
/// lands near the surface (u < w / 2): a ray that only brushes the shell (a silhouette) is no hit.
/// Without refinement (voxel-level mode) tc is the voxel entry and the range is tc itself.
/// Returns false for a brush (the march goes on); true for a surface at t_m (whatever the range window).
/// Stage (kResolveWhole unless split, see resolveStart): kResolveStart returns false only at a
/// grazing crossing (refined, below kMidpointBelowCos), with n set and its incidence cosine in *c;
/// kResolveGrazing takes that crossing's *c and does the rest (the exit search; n is not touched).
/// One body: the whole case compiles to the code it was before the stages (the same PTX).
/// ExitBatch: the exit search's samples per memory round trip (exitSearch).
enum ResolveStage : int { kResolveWhole = 0, kResolveStart = 1, kResolveGrazing = 2 };

template <int Stage = kResolveWhole, int ExitBatch = 1, typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE bool surfaceHit(const AccT& acc, const CastParams& P, const IndexRay& R, float tc, nanovdb::Vec3f g, float& t_m, nanovdb::Vec3f& n, bool refine,
                                             float* c_io = nullptr) {
  const nanovdb::Vec3f& o = R.o;
  const nanovdb::Vec3f& d = R.d;
  float c;
  if constexpr (Stage != kResolveGrazing) {
    if (!refine) sampleTrilinear(acc, o + d * tc, &g);
    const float gl = g.length();
    n = gl > 0.0f ? g * (1.0f / gl) : -d;
    c = -n.dot(d);  // incidence cosine; > 0 when the shell faces the origin
    if (c < 0.0f) {
      n = -n;
      c = -c;
    }
  } else {
    c = *c_io;
  }
  float t = tc;
  if (refine) {
    if (Stage != kResolveGrazing && c >= kMidpointBelowCos) {
      t += P.w_m * P.inv_voxel / c;
    } else if constexpr (Stage == kResolveStart) {
      *c_io = c;
      return false;
    } else {
      float t_out;
      if (exitSearch<ExitBatch>(acc, R, tc, kExitStep, t_out)) t = 0.5f * (tc + t_out);
      else t += P.w_m * P.inv_voxel / (c > P.min_cos ? c : P.min_cos);
      const float u = phiAt(acc, o, d, t) + P.w_m;
      if (!(u < 0.5f * P.w_m)) return false;
    }
  }
  t_m = t / P.inv_voxel;
  return true;
}

/// Time at which the index-space ray o + t d crosses the plane x_a = b (inv = 1 / d, or huge for
/// an axis the ray does not move along).
VDBLOC_HOSTDEV VDBLOC_INLINE float crossAt(const nanovdb::Vec3f& o, const float* inv, int a, int b) {
  return (float(b) - o[a]) * inv[a];
}

/// The step of the march out of the box of voxels [lo, hi] (inclusive per axis) the ray is in:
/// false when it leaves after t1; else t = the exit time, a = the exit axis (HDDA's tie order) and c
/// = the voxel it enters, exact on the exit axis and from the position on the others (kept inside
/// the box's slab). Node-sized steps and the cell DDA's cube jumps are such steps.
VDBLOC_HOSTDEV VDBLOC_INLINE bool leaveBox(const nanovdb::Vec3f& o, const nanovdb::Vec3f& d, const float* inv,
                                           const int* s, const int* lo, const int* hi, float t1, float& t, int& a,
                                           int* c) {
  float te[3];
  VDBLOC_UNROLL
  for (int k = 0; k < 3; ++k) te[k] = crossAt(o, inv, k, s[k] > 0 ? hi[k] + 1 : lo[k]);
  a = (te[0] < te[1] && te[0] < te[2]) ? 0 : (te[1] < te[2] ? 1 : 2);
  t = a == 0 ? te[0] : (a == 1 ? te[1] : te[2]);
  if (!(t <= t1)) return false;
  VDBLOC_UNROLL
  for (int k = 0; k < 3; ++k) {
    if (k == a) {
      c[k] = s[k] > 0 ? hi[k] + 1 : lo[k] - 1;
    } else {
      const int q = floorToInt(o[k] + d[k] * t);
      c[k] = q < lo[k] ? lo[k] : (q > hi[k] ? hi[k] : q);
    }
  }
  return true;
}

/// Optional bit masks over the float grid that let the march test voxels and leaves without
/// reading leaf headers or voxel values (the march is memory-bound on large maps: those reads were
/// ~45 % of its time on balm). Built by the host (host/raycast/virtual_scanner.cpp, CPU backend);
/// null (as in the CUDA kernel) reads the grid itself, with the same result.
struct MarchMasks {
  const uint64_t* leaf_neg = nullptr;   ///< 8 words per leaf (NanoVDB leaf order): bit n = value(n) < 0
  const uint64_t* lower_neg = nullptr;  ///< 64 words per lower node: bit n = child leaf n with minimum < 0
  /// Optional, with lower_neg: 4096 bytes per lower node, byte n = Chebyshev distance in leaf cells
  /// from child slot n to the nearest slot of the same node whose lower_neg bit is set (0: set;
  /// 255: none in the node). The march jumps over the empty cube this guarantees.
  const uint8_t* lower_dist = nullptr;
  /// Optional, with leaf_neg: 512 bytes per leaf, byte n = Chebyshev distance in voxels from voxel n
  /// to the nearest voxel of the same leaf with phi < 0 (0: negative itself; 255: none in the
  /// leaf). Inside a leaf that may hold the shell the march then jumps over the empty cube of
  /// voxels this guarantees (a grazing ray above a floor leaf, most of whose voxels are empty)
  /// instead of stepping voxel by voxel.
  const uint8_t* leaf_dist = nullptr;
  /// Optional: the index grid's first leaf when its tree has the float grid's topology (the same
  /// leaves in the same order, checked when the masks are built). The map point of a hit voxel is
  /// then read from the index leaf at the float leaf's position (found through the accessor that
  /// refined the hit, which mostly holds it already) instead of by a walk down the index tree.
  const void* index_first_leaf = nullptr;
  const void* first_leaf = nullptr;     ///< tree().getFirstLeaf(): leaves are contiguous, fixed size
  const void* first_lower = nullptr;    ///< tree().getFirstLower()
};

/// Position of a node in its level's contiguous node array.
template <typename NodeT>
VDBLOC_HOSTDEV VDBLOC_INLINE uint64_t nodeIndex(const NodeT* node, const void* first) {
  return uint64_t(reinterpret_cast<const char*>(node) - static_cast<const char*>(first)) / sizeof(NodeT);
}

VDBLOC_HOSTDEV VDBLOC_INLINE bool maskBit(const uint64_t* words, uint32_t n) { return ((words[n >> 6] >> (n & 63u)) & 1u) != 0u; }

/// The node at a coordinate, for the march: a cursor over the float grid's tree that keeps the
/// upper and lower node it is in (by key), so that a step to the next leaf-sized cell is one
/// child-mask test. Stats decide the skips: a lower node (128^3 voxels) or a leaf (8^3) whose
/// minimum is >= 0 holds no voxel-level shell crossing and is stepped over whole.
template <typename AccT>
struct MarchCursor {
  using RootT = typename std::remove_cv<typename std::remove_reference<decltype(std::declval<const AccT&>().root())>::type>::type;
  using UpperT = typename RootT::ChildNodeType;
  using LowerT = typename UpperT::ChildNodeType;
  using LeafT = typename LowerT::ChildNodeType;
  const RootT* root;
  const UpperT* up = nullptr;
  const LowerT* lo = nullptr;
  nanovdb::Coord up_key, lo_key;  ///< origins of up / lo (lo valid only under up_key)
  bool up_valid = false, lo_valid = false;
  bool lo_neg = false;  ///< lo exists and its minimum is < 0
  const MarchMasks* mm;
  const uint64_t* lo_mask = nullptr;  ///< mm->lower_neg words of lo (null without masks)

  VDBLOC_HOSTDEV MarchCursor(const RootT* r, const MarchMasks* m) : root(r), mm(m) {}

  /// The leaf at c if it may hold a negative voxel (dim = 1), else null and the size dim of the
  /// aligned cell around c that the march can step over (8, 128 or 4096, as nanovdb getDim).
  VDBLOC_HOSTDEV VDBLOC_INLINE const LeafT* find(const nanovdb::Coord& c, int& dim) {
    const nanovdb::Coord ku = c & ~int32_t(UpperT::DIM - 1);
    if (!up_valid || !(ku == up_key)) {
      up = root->probeChild(c);
      up_key = ku;
      up_valid = true;
      lo_valid = false;
    }
    if (!up) {
      dim = int(UpperT::DIM);
      return nullptr;
    }
    const nanovdb::Coord kl = c & ~int32_t(LowerT::DIM - 1);
    if (!lo_valid || !(kl == lo_key)) {
      lo = up->probeChild(c);
      lo_key = kl;
      lo_valid = true;
      lo_neg = lo && lo->minimum() < 0.0f;
      lo_mask = (mm && lo) ? mm->lower_neg + 64 * nodeIndex(lo, mm->first_lower) : nullptr;
    }
    if (!lo_neg) {
      dim = int(LowerT::DIM);
      return nullptr;
    }
    if (lo_mask && !maskBit(lo_mask, LowerT::CoordToOffset(c))) {
      dim = int(LeafT::DIM);
      return nullptr;
    }
    const LeafT* leaf = lo->probeChild(c);
    if (!leaf || !(leaf->minimum() < 0.0f)) {
      dim = int(LeafT::DIM);
      return nullptr;
    }
    dim = 1;
    return leaf;
  }
};

/// A ray set up for the march: index space, unit direction, clipped to the active box.
struct RaySetup {
  IndexRay R;
  float inv[3];  ///< 1/d per axis, 1e30 on an axis the ray does not move along (never exits)
  float t0, t1;  ///< index-time window of the march; t0 also bounds the refinement's backward walk
};

/// Where the march of one ray stands. It is all the march needs to go on, so a ray can stop at a
/// candidate, be refined elsewhere (the CUDA wavefront kernels: march and refinement as separate
/// passes over queues of rays) and resume with the same voxels and the same result.
struct MarchState {
  int c[3];       ///< the voxel the ray is in at time t
  float t;        ///< entry time of that voxel
  float t_skip;   ///< candidates before this time were examined already
  int armed;      ///< a non-negative voxel (or a coarse step) was passed: a negative voxel is a candidate
  int resume;     ///< 1: voxel c was examined already (a candidate that was no surface): step on first
  int brushes;    ///< brushes of the shell so far (kMaxBrushes ends the ray)
};

/// Sets up the ray o_w + t d_w (d_w normalised here; zero/NaN/inf directions and NaN origins never
/// hit) marching from the origin to tmax_m (a surface closer than the minimum range blocks the ray,
/// as on a real sensor). Returns false if the ray cannot hit the active box.
VDBLOC_HOSTDEV VDBLOC_INLINE bool setupRay(const CastParams& P, const nanovdb::Vec3f& o_w, nanovdb::Vec3f d_w,
                                           float tmax_m, RaySetup& S, MarchState& st) {
  const float len = d_w.length();
  if (!(len > 1e-6f) || !(len < 1e30f)) return false;  // zero, NaN or inf direction
  d_w = d_w * (1.0f / len);
  if (!(o_w[0] == o_w[0]) || !(o_w[1] == o_w[1]) || !(o_w[2] == o_w[2])) return false;
  const nanovdb::Vec3f o = o_w * P.inv_voxel;  // index space; |d| = 1 so index t = metres * inv_voxel
  const nanovdb::Vec3f& d = d_w;
  float t0 = 0.0f, t1 = tmax_m * P.inv_voxel;
  if (!(t1 >= 0.0f)) return false;
  const float t_first = t0;
  if (!clipToBox(o, d, P.bbox_min, P.bbox_max, t0, t1)) return false;
  S.R = IndexRay(o, d);
  VDBLOC_UNROLL
  for (int a = 0; a < 3; ++a) S.inv[a] = S.R.moving[a] ? S.R.inv[a] : 1e30f;
  S.t0 = t0;
  S.t1 = t1;
  // positions as o + d * t (nanovdb::Ray::operator() calls fmaf: a libm call without -mfma)
  st.c[0] = floorToInt(o[0] + d[0] * t0);
  st.c[1] = floorToInt(o[1] + d[1] * t0);
  st.c[2] = floorToInt(o[2] + d[2] * t0);
  st.t = t0;
  st.t_skip = t0;
  st.armed = t0 > t_first + 1e-4f ? 1 : 0;  // entered the box from outside: nothing behind us
  st.resume = 0;
  st.brushes = 0;
  return true;
}

/// The march state of the ray (S, from setupRay) at the voxel it is in at index time t, as if it
/// had marched there: the voxel holding o + t d, entered at the last of its entry planes the ray
/// crosses. That is the time the march gives a voxel, since every boundary time is
/// (boundary - o) / d. The state is armed and has examined nothing yet. Returns false when that
/// voxel is not on the ray (t at an edge or a corner, within rounding): take another t.
/// A march started there lists the negative voxels that the march from the origin lists from that
/// voxel on, bit for bit (RaycastCpu.MarchRestartsAlongTheRay*). A candidate's outcome does not
/// depend on the candidates before it (only t_skip and the brush count carry over), so the lanes
/// of a warp can march consecutive segments of one slow ray. That was measured in sessions 17-18
/// (a warp per ray in the finish pass, its exit searches over the lanes too): exact on the GPU,
/// the slowest rays 16-30 % shorter, every cast slower; removed (docs/raycast.md).
/// Armed assumes the ray has passed a non-negative voxel (or a coarse step) before t; a ray from
/// inside the shell that is still unarmed there would list negative voxels the march does not.
VDBLOC_HOSTDEV VDBLOC_INLINE bool marchStateAt(const RaySetup& S, float t, MarchState& st) {
  float t_in = -3.0e38f, t_out = 3.0e38f;
  VDBLOC_UNROLL
  for (int a = 0; a < 3; ++a) {
    st.c[a] = floorToInt(S.R.o[a] + S.R.d[a] * t);
    if (!S.R.moving[a]) continue;
    const int s = S.R.s[a];
    const float e = crossAt(S.R.o, S.inv, a, st.c[a] + (s > 0 ? 0 : 1));
    const float x = crossAt(S.R.o, S.inv, a, st.c[a] + (s > 0 ? 1 : 0));
    t_in = e > t_in ? e : t_in;
    t_out = x < t_out ? x : t_out;
  }
  st.t = t_in;
  st.t_skip = t_in;
  st.armed = 1;
  st.resume = 0;
  st.brushes = 0;
  return t_in <= t_out && t_in > S.t0 && t_in < S.t1;
}

/// The march's loop structure (the steps and their order are the same either way): on a GPU one
/// step per iteration of a single loop, whatever the level, so the lanes of a warp at different
/// levels step together; on the CPU a level's steps run in a loop of their own (one thread over
/// hdl_map OS0-128 x 4 took ~6 % longer with the single loop).
#if defined(__CUDA_ARCH__)
constexpr bool kFlatMarch = true;
#else
constexpr bool kFlatMarch = false;
#endif

/// Marches the ray from state st to its next candidate: the first voxel with phi < 0 after a
/// non-negative one (or a coarse step) at a time >= st.t_skip. Returns true with st at that voxel
/// (st.c, st.t), false when the ray leaves its window.
///
/// The march is a hierarchical DDA in index space with exact integer stepping: empty or
/// non-negative nodes (lower 128^3, leaf 8^3, upper/background 4096^3) are crossed in one step,
/// leaves that may hold the shell voxel by voxel, reading values from the leaf (or bits of the
/// masks). Every boundary time is (boundary - o) / d, so fine and coarse levels agree exactly where
/// they meet. The candidates are the voxels nanovdb::HDDA with NanoVDB's getDim sizes visits (the
/// GLSL twin's march).
/// cur: the tree cursor (a cache of the nodes the ray is in; any state gives the same result), kept
/// by a caller that marches one ray in several calls.
template <typename AccT, bool Flat = kFlatMarch>
VDBLOC_HOSTDEV VDBLOC_INLINE bool marchRay(const AccT& /*acc: cur reads it*/, const RaySetup& S, MarchState& st,
                                           MarchCursor<AccT>& cur) {
  const MarchMasks* mm = cur.mm;
  const nanovdb::Vec3f& o = S.R.o;
  const nanovdb::Vec3f& d = S.R.d;
  const float* inv = S.inv;
  const int* s = S.R.s;
  const float t1 = S.t1;
  if (!(st.t_skip <= t1)) return false;  // no candidate can be taken any more (kMaxBrushes, or past the window)
  int c[3] = {st.c[0], st.c[1], st.c[2]};
  // Two DDAs share the boundary times: leaf-sized cells C (8^3 voxels: empty lower-node slots and
  // leaves with no negative value are one step each, no float-to-int per step) and voxels inside
  // leaves that may hold the shell. tc[a] = time the ray leaves cell C across axis a.
  int C[3];
  float tc[3];
  VDBLOC_UNROLL
  for (int a = 0; a < 3; ++a) {
    C[a] = c[a] >> 3;
    tc[a] = crossAt(o, inv, a, (C[a] + (s[a] > 0 ? 1 : 0)) * 8);
  }
  bool voxel_known = true;  // c is the voxel the ray is in (else: entered C across axis entry_axis)
  int entry_axis = 0;
  bool armed = st.armed != 0;
  bool skip_first = st.resume != 0;  // voxel c was examined before the ray stopped there
  const float t_skip = st.t_skip;
  float t = st.t;  // entry time of the cell / voxel
  // The level the ray is at (mode): kProbe looks up the node of cell C and picks the level, kVoxel
  // steps the voxels of a leaf that may hold the shell, kCell the cell DDA over the leaf-sized
  // cells of a lower node. With Flat (kFlatMarch: CUDA) each iteration of the loop takes one step: the
  // lanes of a warp are at different levels, and per-level inner loops ran one level's lanes while
  // the others waited for them (Nsight Compute, run 4: 5.0 of 32 threads active per issued
  // instruction in the fused kernel). The steps and their order are the same either way.
  enum : int { kProbe = 0, kVoxel = 1, kCell = 2 };
  int mode = kProbe;
  // kVoxel: the leaf's mask words and the word of the x-slab the ray is in (bits (y, z) of x & 7:
  // read again only when x changes, so a step along y or z is no memory access); tm = exit times
  // of voxel c along each axis
  const typename MarchCursor<AccT>::LeafT* leaf = nullptr;
  const uint64_t* lm = nullptr;
  const uint8_t* lv = nullptr;  // the leaf's voxel distances (MarchMasks::leaf_dist), null without them
  int wx = -1;
  uint64_t word = 0;
  float tm0 = 0.0f, tm1 = 0.0f, tm2 = 0.0f;
  // kCell: the lower node (l: its index per axis, 16^3 cells) and its cell distances (ld, null
  // without them). D: the Chebyshev distance of cell C from the nearest cell whose leaf may hold
  // the shell (0: this one). With the distances it is read from the table; without them only 0 or
  // 1 is known (the mask bit, else the leaf itself), so every step is one cell. From an empty cell
  // at D >= 2 the cube of cells within D - 1 (clipped to the node) is empty too, so the ray goes to
  // where it leaves that cube in one step. The cells it skips hold no candidate, as in the
  // one-cell steps; the cell it enters is found on the exit axis exactly and on the others from
  // the position there, kept inside the cube.
  const uint8_t* ld = nullptr;
  int l0 = 0, l1 = 0, l2 = 0;
  int D = 1;
  auto cellDist = [&]() -> int {
    if (ld) return ld[((C[0] & 15) << 8) | ((C[1] & 15) << 4) | (C[2] & 15)];
    const nanovdb::Coord q(C[0] * 8, C[1] * 8, C[2] * 8);
    if (cur.lo_mask) return maskBit(cur.lo_mask, cur.lo->CoordToOffset(q)) ? 0 : 1;
    const auto* next = cur.lo->probeChild(q);
    return next && next->minimum() < 0.0f ? 0 : 1;
  };
  for (int guard = 0; guard < (1 << 20); ++guard) {
    if (mode == kProbe) {
      int dim;
      leaf = cur.find(nanovdb::Coord(C[0] * 8, C[1] * 8, C[2] * 8), dim);
      if (leaf) {
        if (!voxel_known) {  // the entry voxel: on the entry face, the other axes from the position
          VDBLOC_UNROLL
          for (int k = 0; k < 3; ++k) {
            if (k == entry_axis) {
              c[k] = s[k] > 0 ? C[k] * 8 : C[k] * 8 + 7;
            } else {
              const int q = floorToInt(o[k] + d[k] * t);
              c[k] = q < C[k] * 8 ? C[k] * 8 : (q > C[k] * 8 + 7 ? C[k] * 8 + 7 : q);
            }
          }
          voxel_known = true;
        }
        lm = mm ? mm->leaf_neg + 8 * nodeIndex(leaf, mm->first_leaf) : nullptr;
        lv = (mm && mm->leaf_dist) ? mm->leaf_dist + 512 * nodeIndex(leaf, mm->first_leaf) : nullptr;
        wx = -1;
        tm0 = crossAt(o, inv, 0, c[0] + (s[0] > 0 ? 1 : 0));
        tm1 = crossAt(o, inv, 1, c[1] + (s[1] > 0 ? 1 : 0));
        tm2 = crossAt(o, inv, 2, c[2] + (s[2] > 0 ? 1 : 0));
        mode = kVoxel;
      } else {
        skip_first = false;
        armed = true;
        if (dim == 8) {  // leaf-sized cells of the current lower node: the cell DDA, one table or mask read per step
          l0 = C[0] >> 4;
          l1 = C[1] >> 4;
          l2 = C[2] >> 4;
          ld = (cur.lo_mask && mm->lower_dist) ? mm->lower_dist + 4096 * nodeIndex(cur.lo, mm->first_lower) : nullptr;
          D = ld ? cellDist() : 1;  // the cell the ray is in holds no shell (find gave dim 8)
          mode = kCell;
        } else {
          // a node-sized cell (empty or non-negative lower node, upper node, background): step over it
          // to the neighbour across the face the ray leaves by, then restart the cell DDA there
          const int bb[3] = {(C[0] * 8) & ~(dim - 1), (C[1] * 8) & ~(dim - 1), (C[2] * 8) & ~(dim - 1)};
          const int be[3] = {bb[0] + dim - 1, bb[1] + dim - 1, bb[2] + dim - 1};
          int a;
          if (!leaveBox(o, d, inv, s, bb, be, t1, t, a, c)) return false;
          VDBLOC_UNROLL
          for (int k = 0; k < 3; ++k) {
            C[k] = c[k] >> 3;
            tc[k] = crossAt(o, inv, k, (C[k] + (s[k] > 0 ? 1 : 0)) * 8);
          }
          voxel_known = true;
          continue;
        }
      }
    }
    if (mode == kVoxel) {
      int x = c[0], y = c[1], z = c[2];  // c again when the block is left
      do {
        int Dv = 1;  // Chebyshev distance of voxel (x, y, z) from the leaf's nearest negative voxel (>= 1: it is not one)
        if (skip_first) {
          skip_first = false;
        } else {
          const uint32_t off = (uint32_t(x & 7) << 6) | (uint32_t(y & 7) << 3) | uint32_t(z & 7);
          bool neg;
          if (lv) {
            Dv = lv[off];
            neg = Dv == 0;
          } else if (lm) {
            if ((x & 7) != wx) {
              wx = x & 7;
              word = lm[wx];
            }
            neg = ((word >> (off & 63u)) & 1u) != 0u;
          } else {
            neg = leaf->getValue(off) < 0.0f;
          }
          if (neg) {
            if (armed && t >= t_skip) {
              st.c[0] = x;
              st.c[1] = y;
              st.c[2] = z;
              st.t = t;
              st.armed = 1;
              return true;
            }
          } else {
            armed = true;
          }
        }
        int a;
        if (Dv >= 2) {
          // the cube of voxels within Dv - 1 (clipped to the leaf) holds no negative voxel: go to
          // where the ray leaves it, as the cell DDA does over empty cells
          const int vc[3] = {x, y, z};
          int lo_v[3], hi_v[3], e[3];
          VDBLOC_UNROLL
          for (int k = 0; k < 3; ++k) {
            const int b0 = vc[k] & ~7;
            lo_v[k] = vc[k] - (Dv - 1) < b0 ? b0 : vc[k] - (Dv - 1);
            hi_v[k] = vc[k] + (Dv - 1) > b0 + 7 ? b0 + 7 : vc[k] + (Dv - 1);
          }
          if (!leaveBox(o, d, inv, s, lo_v, hi_v, t1, t, a, e)) return false;
          x = e[0];
          y = e[1];
          z = e[2];
          tm0 = crossAt(o, inv, 0, x + (s[0] > 0 ? 1 : 0));
          tm1 = crossAt(o, inv, 1, y + (s[1] > 0 ? 1 : 0));
          tm2 = crossAt(o, inv, 2, z + (s[2] > 0 ? 1 : 0));
        } else {
          // step to the next voxel (HDDA's tie order); leaving the leaf steps the cell DDA too
          if (tm0 < tm1 && tm0 < tm2) {
            a = 0;
            t = tm0;
            x += s[0];
            tm0 = crossAt(o, inv, 0, x + (s[0] > 0 ? 1 : 0));
          } else if (tm1 < tm2) {
            a = 1;
            t = tm1;
            y += s[1];
            tm1 = crossAt(o, inv, 1, y + (s[1] > 0 ? 1 : 0));
          } else {
            a = 2;
            t = tm2;
            z += s[2];
            tm2 = crossAt(o, inv, 2, z + (s[2] > 0 ? 1 : 0));
          }
          if (!(t <= t1)) return false;
        }
        const int q = a == 0 ? x : (a == 1 ? y : z);
        withAxis(a, [&](auto A) {
          if ((q >> 3) != C[A]) {
            C[A] = q >> 3;
            tc[A] = crossAt(o, inv, A, (C[A] + (s[A] > 0 ? 1 : 0)) * 8);
            mode = kProbe;  // voxel c is known: the leaf (or cell) there is looked up next
          }
        });
      } while (!Flat && mode == kVoxel);
      c[0] = x;
      c[1] = y;
      c[2] = z;
    } else {
      do {
        int a;
        bool left = false;
        if (D <= 1) {
          a = (tc[0] < tc[1] && tc[0] < tc[2]) ? 0 : (tc[1] < tc[2] ? 1 : 2);
          t = a == 0 ? tc[0] : (a == 1 ? tc[1] : tc[2]);
          if (!(t <= t1)) return false;
          withAxis(a, [&](auto A) {
            C[A] += s[A];
            tc[A] = crossAt(o, inv, A, (C[A] + (s[A] > 0 ? 1 : 0)) * 8);
            left = (C[A] >> 4) != (A == 0 ? l0 : (A == 1 ? l1 : l2));
          });
        } else {
          const int nb[3] = {l0 * 16, l1 * 16, l2 * 16};  // first cell of the node per axis
          int lo_v[3], hi_v[3];  // the empty cube of cells within D - 1, clipped to the node, in voxels
          VDBLOC_UNROLL
          for (int k = 0; k < 3; ++k) {
            lo_v[k] = (C[k] - (D - 1) < nb[k] ? nb[k] : C[k] - (D - 1)) * 8;
            hi_v[k] = (C[k] + (D - 1) > nb[k] + 15 ? nb[k] + 15 : C[k] + (D - 1)) * 8 + 7;
          }
          // c: the voxel entered (not kept: voxel_known stays false, the probe finds it again)
          if (!leaveBox(o, d, inv, s, lo_v, hi_v, t1, t, a, c)) return false;
          VDBLOC_UNROLL
          for (int k = 0; k < 3; ++k) {
            C[k] = c[k] >> 3;
            tc[k] = crossAt(o, inv, k, (C[k] + (s[k] > 0 ? 1 : 0)) * 8);
          }
          left = (C[a] >> 4) != (a == 0 ? l0 : (a == 1 ? l1 : l2));
        }
        entry_axis = a;
        if (!left) D = cellDist();
        if (left || D == 0) {  // left the lower node, or a leaf that may hold the shell
          voxel_known = false;
          mode = kProbe;
        }
      } while (!Flat && mode == kCell);
    }
  }
  return false;
}

/// marchRay with a cursor of its own (one call per ray segment, as the CUDA passes do).
template <typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE bool marchRay(const AccT& acc, const RaySetup& S, MarchState& st,
                                           const MarchMasks* mm = nullptr) {
  MarchCursor<AccT> cur(&acc.root(), mm);
  return marchRay(acc, S, st, cur);
}

/// A candidate that did not end the ray, so the march goes on (resolveCandidate, resolveStart,
/// resolveGrazing): past a brush of the shell at index time tw, up to P.max_brushes (kMaxBrushes)
/// of them; or, without a crossing in the interpolated field, past what was searched.
VDBLOC_HOSTDEV VDBLOC_INLINE void marchOnAfterBrush(const CastParams& P, float tw, MarchState& st) {
  st.t_skip = ++st.brushes >= P.max_brushes ? 3.0e38f : tw + kBracketAhead + 1.0f;
  st.resume = 1;
}
VDBLOC_HOSTDEV VDBLOC_INLINE void marchOnPastSearch(MarchState& st) {
  st.t_skip = st.t + kBracketAhead;
  st.resume = 1;
}

/// Resolves the candidate the march stopped at (st): sub-voxel refinement of the shell crossing,
/// then the step back to the surface (surfaceHit). Returns true for a surface at t_m with normal n
/// (the ray ends there, whatever the range window: a surface closer than the minimum range blocks
/// it); false for a brush of the shell or no crossing in the interpolated field, with st set to go
/// on marching past what was searched. ExitBatch: the exit search's samples per memory round trip
/// (exitSearch; the same results).
template <int ExitBatch = 1, typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE bool resolveCandidate(const AccT& acc, const CastParams& P, const RaySetup& S,
                                                   MarchState& st, float& t_m, nanovdb::Vec3f& n) {
  nanovdb::Vec3f g(0.0f);
  if (!P.refine) return surfaceHit(acc, P, S.R, st.t, g, t_m, n, false);
  RayCell K;
  float tw;
  if (refineCrossing(acc, S.R, st.c[0], st.c[1], st.c[2], st.t, S.t0, K, tw, g)) {
    if (surfaceHit<kResolveWhole, ExitBatch>(acc, P, S.R, tw, g, t_m, n, true)) return true;
    marchOnAfterBrush(P, tw, st);  // a grazing brush of the shell: look further on
  } else {
    marchOnPastSearch(st);  // the interpolated field was searched up to here
  }
  return false;
}

/// resolveCandidate in two stages, so that the grazing crossings' exit search can run in a pass of
/// its own (the CUDA wavefront's exitq=1). resolveStart decides every candidate but a grazing
/// crossing: kResolvedHit (a surface at t_m with normal n) or kResolvedOn (st set to march on, as
/// resolveCandidate's false); for a grazing crossing it returns kResolvedGrazing with the crossing's
/// index time tw, normal n and incidence cosine c, st unchanged, and resolveGrazing (the same st)
/// ends it as resolveCandidate would have. The same steps in the same order: the same results.
enum : int { kResolvedOn = 0, kResolvedHit = 1, kResolvedGrazing = 2 };

template <typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE int resolveStart(const AccT& acc, const CastParams& P, const RaySetup& S, MarchState& st,
                                              float& t_m, nanovdb::Vec3f& n, float& tw, float& c) {
  nanovdb::Vec3f g(0.0f);
  if (!P.refine) return surfaceHit(acc, P, S.R, st.t, g, t_m, n, false) ? kResolvedHit : kResolvedOn;
  RayCell K;
  if (refineCrossing(acc, S.R, st.c[0], st.c[1], st.c[2], st.t, S.t0, K, tw, g))
    return surfaceHit<kResolveStart>(acc, P, S.R, tw, g, t_m, n, true, &c) ? kResolvedHit : kResolvedGrazing;
  marchOnPastSearch(st);  // no crossing
  return kResolvedOn;
}

template <int ExitBatch = 1, typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE bool resolveGrazing(const AccT& acc, const CastParams& P, const RaySetup& S, MarchState& st,
                                                 float tw, float c, float& t_m) {
  nanovdb::Vec3f n;  // resolveStart's normal stands
  if (surfaceHit<kResolveGrazing, ExitBatch>(acc, P, S.R, tw, nanovdb::Vec3f(0.0f), t_m, n, true, &c)) return true;
  marchOnAfterBrush(P, tw, st);  // a brush
  return false;
}

/// Casts one ray. o_w: origin [m]; d_w: direction (normalised here; zero/NaN never hits);
/// [tmin_m, tmax_m]: range window. On a hit returns true with t_m = range along the unit ray [m]
/// and n = unit normal (map frame) facing the ray origin. March and refinement alternate until a
/// surface or the end of the window (the CUDA wavefront runs the same two steps as separate passes).
template <int ExitBatch = 1, typename AccT>
VDBLOC_HOSTDEV VDBLOC_INLINE bool castRay(const AccT& acc, const CastParams& P, const nanovdb::Vec3f& o_w,
                                          nanovdb::Vec3f d_w, float tmin_m, float tmax_m, float& t_m,
                                          nanovdb::Vec3f& n, const MarchMasks* mm = nullptr) {
  RaySetup S;
  MarchState st;
  if (!setupRay(P, o_w, d_w, tmax_m, S, st)) return false;
  MarchCursor<AccT> cur(&acc.root(), mm);
  while (marchRay(acc, S, st, cur))
    if (resolveCandidate<ExitBatch>(acc, P, S, st, t_m, n)) return t_m >= tmin_m && t_m <= tmax_m;
  return false;
}

/// A ray parked between the passes of a wavefront cast (CUDA: a march pass and a refinement pass
/// over queues of rays): the march state beyond what setupRay recomputes from the ray. A parked
/// ray is armed (it stopped at a candidate).
struct ParkedRay {
  uint32_t ray;  ///< flat index over poses x rays
  int c[3];
  float t, t_skip;
  int brushes;
};

VDBLOC_HOSTDEV VDBLOC_INLINE ParkedRay parkRay(uint32_t ray, const MarchState& st) {
  ParkedRay e;
  e.ray = ray;
  e.c[0] = st.c[0];
  e.c[1] = st.c[1];
  e.c[2] = st.c[2];
  e.t = st.t;
  e.t_skip = st.t_skip;
  e.brushes = st.brushes;
  return e;
}

/// A grazing crossing that resolveStart leaves to resolveGrazing in a later pass (the CUDA
/// wavefront's exit queue, exitq=1; its CPU model in the tests): the ray parked at its candidate,
/// the crossing's index time tw, incidence cosine c and normal n.
struct ExitRay {
  ParkedRay e;
  float tw, c;
  nanovdb::Vec3f n;
};

/// The march state of a parked ray (st from setupRay of the same ray). examined: the ray's voxel
/// was a candidate already resolved as no surface (it goes back to the march, which steps on).
VDBLOC_HOSTDEV VDBLOC_INLINE void unparkRay(const ParkedRay& e, bool examined, MarchState& st) {
  st.c[0] = e.c[0];
  st.c[1] = e.c[1];
  st.c[2] = e.c[2];
  st.t = e.t;
  st.t_skip = e.t_skip;
  st.brushes = e.brushes;
  st.armed = 1;
  st.resume = examined ? 1 : 0;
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

/// The map-frame origin o and (unnormalised) direction d of sensor ray dir_s at pose T.
VDBLOC_HOSTDEV VDBLOC_INLINE void sensorRay(const Rigid3f& T, const float* dir_s, nanovdb::Vec3f& o, nanovdb::Vec3f& d) {
  o = nanovdb::Vec3f(T.m[3], T.m[7], T.m[11]);
  d = nanovdb::Vec3f(T.m[0] * dir_s[0] + T.m[1] * dir_s[1] + T.m[2] * dir_s[2],
                     T.m[4] * dir_s[0] + T.m[5] * dir_s[1] + T.m[6] * dir_s[2],
                     T.m[8] * dir_s[0] + T.m[9] * dir_s[1] + T.m[10] * dir_s[2]);
}

/// The voxel whose nearest map point a hit at out.p_map takes (the voxel centred nearest to it).
VDBLOC_HOSTDEV VDBLOC_INLINE nanovdb::Coord hitVoxel(const CastParams& P, const RayOut& out) {
  return nanovdb::Coord(floorToInt(out.p_map[0] * P.inv_voxel + 0.5f), floorToInt(out.p_map[1] * P.inv_voxel + 0.5f),
                        floorToInt(out.p_map[2] * P.inv_voxel + 0.5f));
}

/// The outputs of a hit of sensor ray dir_s (map-frame ray o + s d, from sensorRay) at range t [m]
/// with normal n, all but the map point.
VDBLOC_HOSTDEV VDBLOC_INLINE void sensorHit(const float* dir_s, const nanovdb::Vec3f& o, const nanovdb::Vec3f& d,
                                            float t, const nanovdb::Vec3f& n, RayOut& out) {
  const float sl = nanovdb::Vec3f(dir_s[0], dir_s[1], dir_s[2]).length();  // sensor-frame direction length
  const float ts = t / sl;
  out.hit = 1;
  out.range = t;
  VDBLOC_UNROLL
  for (int a = 0; a < 3; ++a) out.p_sensor[a] = dir_s[a] * ts;
  const float dl = d.length();
  VDBLOC_UNROLL
  for (int a = 0; a < 3; ++a) out.p_map[a] = o[a] + d[a] * (t / dl);
  out.n_map[0] = n[0];
  out.n_map[1] = n[1];
  out.n_map[2] = n[2];
}

/// sensorHit with the map point (iacc may be null: none), read through the float grid's leaf when
/// the masks allow it (MarchMasks::index_first_leaf; the same value as the index grid's accessor).
template <typename AccT, typename IAccT>
VDBLOC_HOSTDEV VDBLOC_INLINE void sensorHit(const AccT& acc, const IAccT* iacc, const MarchMasks* mm, const CastParams& P,
                                            const float* dir_s, const nanovdb::Vec3f& o, const nanovdb::Vec3f& d, float t,
                                            const nanovdb::Vec3f& n, RayOut& out) {
  sensorHit(dir_s, o, d, t, n, out);
  if (!iacc) return;
  const nanovdb::Coord c = hitVoxel(P, out);
  if (mm && mm->index_first_leaf) {
    const auto* leaf = acc.probeLeaf(c);
    if (leaf) {
      using ILeafT = typename std::remove_cv<typename std::remove_pointer<decltype(iacc->probeLeaf(c))>::type>::type;
      out.map_point = (static_cast<const ILeafT*>(mm->index_first_leaf) + nodeIndex(leaf, mm->first_leaf))->getValue(c);
      return;
    }
  }
  out.map_point = iacc->getValue(c);
}

/// One ray of a sensor at pose T (sensor -> map): direction dir_s (sensor frame, xyz), range window.
/// iacc may be null (no map-point lookup). ExitBatch: as resolveCandidate.
template <int ExitBatch = 1, typename GridT, typename AccT, typename IAccT>
VDBLOC_HOSTDEV VDBLOC_INLINE void castSensorRay(const GridT& grid, AccT& acc, const IAccT* iacc, const CastParams& P,
                                                int mode, const Rigid3f& T, const float* dir_s, float min_r,
                                                float max_r, RayOut& out, const MarchMasks* mm = nullptr) {
  out = RayOut();
  nanovdb::Vec3f o, d;
  sensorRay(T, dir_s, o, d);
  float t = 0.f;
  nanovdb::Vec3f n(0.f);
  bool hit;
  if (mode == kCastNaive) {
    const float len = d.length();
    hit = len > 1e-6f && len < 1e30f && castRayNaive(grid, acc, o, d * (1.0f / len), t) && t >= min_r && t <= max_r;
  } else {
    hit = castRay<ExitBatch>(acc, P, o, d, min_r, max_r, t, n, mm);
  }
  // the naive baseline reads the index grid as plain NanoVDB code would
  if (hit) sensorHit(acc, iacc, mode == kCastNaive ? nullptr : mm, P, dir_s, o, d, t, n, out);
}

}  // namespace vdbloc::kern
