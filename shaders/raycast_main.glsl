// Body of shaders/raycast.comp (the grid over up to four storage buffers) and
// shaders/raycast_one.comp (VDBLOC_ONE_GRID_BUFFER: the grids in binding 0 alone, no per-read
// buffer selection; lavapipe runs it 2.6x faster). Include after #version and the define.
//
// GLSL twin of include/vdbloc/raycast/kernels/raycast_math.hpp and map/kernels/level_set_math.hpp
// (castSensorRay / castRay / refineCrossing / findExit / surfaceHit / loadCorners + interpCorners), over the
// same NanoVDB bytes through PNanoVDB. Held to the CPU path by tests/test_raycast_vulkan.cpp.
//
// The grid bytes (FloatGrid at 0, Int32Grid at pc.igrid_offset) are split over up to four storage
// buffers of 2^pc.chunk_log2 words each, so maps larger than one binding's range (lavapipe: 128 MiB)
// work; pnanovdb_buf_read_uint32 picks the binding per word. The grid type is a compile-time
// constant (a runtime grid type makes lavapipe's JIT hang, see FINDINGS).
#include "raycast_common.glsl"

// loop iterations of this invocation's ray (march steps + refinement cells), reported in out0.w for
// VDBLOC_VK_RAYCAST_STATS (diagnostics of slow rays; no effect on the results)
uint g_steps = 0u;

// ---- level_set_math.hpp: loadCorners / interpCorners (sampleTrilinear = floor + both)
// The 8 corner values of cell ijk (c = dx + 2 dy + 4 dz): one tree descent per distinct leaf-sized
// region among the corners (a missing leaf means one tile value for the whole region).
// Corner values as two vec4 (c = 0..3, 4..7): written by selects, read by constant components, so
// they stay in registers (a float[8] indexed by the loop counter lives in memory: scratch on a GPU,
// per-lane gathers on lavapipe).
struct Corners {
  vec4 lo, hi;
};
// Specialization constant 1: the two-leaf corner reads below (the host turns them off for large
// dispatches, where the extra code costs more than the overlapped reads gain).
layout(constant_id = 1) const bool kStraddle = true;
// Corner dq of cell ijk when the cell straddles two leaves across axis e (a unit vector): from leaf
// b where dq steps across, else from leaf a.
float cornerValue(pnanovdb_leaf_handle_t a, pnanovdb_leaf_handle_t b, ivec3 ijk, ivec3 e, ivec3 dq) {
  const pnanovdb_leaf_handle_t lf = dot(e, dq) != 0 ? b : a;
  return leafValue(lf, leafOffset(ijk + dq));
}
void loadCorners(ivec3 ijk, out Corners vals) {
  // fast path, as the C++ loadCorners: a cell inside one leaf is one descent and 8 independent
  // reads (the loop below waits for each corner's read before the next one's)
  const bvec3 st = equal(ijk & ivec3(7), ivec3(7));  // the cell straddles the leaves along these axes
  const int n_st = int(st.x) + int(st.y) + int(st.z);
  if (n_st == 0) {
    uint level0 = 0u;
    pnanovdb_readaccessor_get_value_address_and_level(GT, buf, acc, ijk, level0);
    if (level0 == 0u) {
      const pnanovdb_leaf_handle_t lf = acc.leaf;
      const uint n = leafOffset(ijk);
      vals.lo = vec4(leafValue(lf, n), leafValue(lf, n + 64u), leafValue(lf, n + 8u), leafValue(lf, n + 72u));
      vals.hi = vec4(leafValue(lf, n + 1u), leafValue(lf, n + 65u), leafValue(lf, n + 9u), leafValue(lf, n + 73u));
      return;
    }
  } else if (kStraddle && n_st == 1) {
    // two leaves (a and b, across the one straddled axis e): two descents, then 8 independent reads
    const ivec3 e = ivec3(st);
    uint la = 0u, lb = 0u;
    pnanovdb_readaccessor_get_value_address_and_level(GT, buf, acc, ijk, la);
    const pnanovdb_leaf_handle_t a = acc.leaf;
    pnanovdb_readaccessor_get_value_address_and_level(GT, buf, acc, ijk + e, lb);
    const pnanovdb_leaf_handle_t b = acc.leaf;
    if (la == 0u && lb == 0u) {
      vals.lo = vec4(cornerValue(a, b, ijk, e, ivec3(0, 0, 0)), cornerValue(a, b, ijk, e, ivec3(1, 0, 0)),
                     cornerValue(a, b, ijk, e, ivec3(0, 1, 0)), cornerValue(a, b, ijk, e, ivec3(1, 1, 0)));
      vals.hi = vec4(cornerValue(a, b, ijk, e, ivec3(0, 0, 1)), cornerValue(a, b, ijk, e, ivec3(1, 0, 1)),
                     cornerValue(a, b, ijk, e, ivec3(0, 1, 1)), cornerValue(a, b, ijk, e, ivec3(1, 1, 1)));
      return;
    }
  }
  vals.lo = vec4(0.0);
  vals.hi = vec4(0.0);
  bool have = false;
  float tile = 0.0;
  pnanovdb_leaf_handle_t leaf;
  ivec3 cur_origin = ivec3(0x7fffffff);
  [[dont_unroll]] for (int c = 0; c < 8; ++c) {
    const ivec3 q = ivec3(ijk.x + (c & 1), ijk.y + ((c >> 1) & 1), ijk.z + (c >> 2));
    const ivec3 qo = leafOrigin(q);
    if (qo != cur_origin) {
      uint level = 0u;
      const pnanovdb_address_t a = pnanovdb_readaccessor_get_value_address_and_level(GT, buf, acc, q, level);
      have = level == 0u;
      leaf = acc.leaf;
      tile = pnanovdb_read_float(buf, a);
      cur_origin = qo;
    }
    const float v = have ? leafValue(leaf, leafOffset(q)) : tile;
    vals.lo = mix(vals.lo, vec4(v), equal(ivec4(c), ivec4(0, 1, 2, 3)));
    vals.hi = mix(vals.hi, vec4(v), equal(ivec4(c), ivec4(4, 5, 6, 7)));
  }
}
float interpCorners(Corners vals, vec3 l, bool want_grad, out vec3 grad) {
  const float u = l.x, v = l.y, w = l.z;
  const float v000 = vals.lo.x, v100 = vals.lo.y, v010 = vals.lo.z, v110 = vals.lo.w;
  const float v001 = vals.hi.x, v101 = vals.hi.y, v011 = vals.hi.z, v111 = vals.hi.w;
  const float a00 = v000 + u * (v100 - v000);
  const float a10 = v010 + u * (v110 - v010);
  const float a01 = v001 + u * (v101 - v001);
  const float a11 = v011 + u * (v111 - v011);
  const float b0 = a00 + v * (a10 - a00);
  const float b1 = a01 + v * (a11 - a01);
  grad = vec3(0.0);
  if (want_grad) {
    const float dx0 = (v100 - v000) + v * ((v110 - v010) - (v100 - v000));
    const float dx1 = (v101 - v001) + v * ((v111 - v011) - (v101 - v001));
    grad.x = dx0 + w * (dx1 - dx0);
    grad.y = (a10 - a00) + w * ((a11 - a01) - (a10 - a00));
    grad.z = b1 - b0;
  }
  return b0 + w * (b1 - b0);
}

// ---- raycast_math.hpp: RayCell (times / phi) and the in-cell falsi
struct Cell {
  ivec3 x;
  float t_in, t_out;
  int ax_in, ax_out;
};
// Per-axis helpers are called with .x, .y, .z (constant components: the vectors stay in registers;
// a loop over a runtime axis index puts them in memory, and spirv-opt leaves such loops rolled).
void cellTimesAxis(inout Cell K, int a, int x, float o, float inv, int s, bool moving) {
  if (!moving) return;
  const float lo = (float(x + (s < 0 ? 1 : 0)) - o) * inv;
  const float hi = (float(x + (s > 0 ? 1 : 0)) - o) * inv;
  if (lo > K.t_in) {
    K.t_in = lo;
    K.ax_in = a;
  }
  if (hi < K.t_out) {
    K.t_out = hi;
    K.ax_out = a;
  }
}
void cellTimes(inout Cell K, vec3 o, vec3 inv, ivec3 s, bvec3 moving) {
  K.t_in = -3.0e38;
  K.t_out = 3.0e38;
  K.ax_in = 0;
  K.ax_out = 0;
  cellTimesAxis(K, 0, K.x.x, o.x, inv.x, s.x, moving.x);
  cellTimesAxis(K, 1, K.x.y, o.y, inv.y, s.y, moving.y);
  cellTimesAxis(K, 2, K.x.z, o.z, inv.z, s.z, moving.z);
}
float cellPhi(Corners kv, ivec3 x, vec3 o, vec3 d, float t, bool want_grad, out vec3 grad) {
  const vec3 l = clamp(o + d * t - vec3(x), vec3(0.0), vec3(1.0));
  return interpCorners(kv, l, want_grad, grad);
}
float cellFalsi(Corners kv, ivec3 x, vec3 o, vec3 d, float ta, float fa, float tb, float fb, out vec3 grad) {
  int side = 0;
  grad = vec3(0.0);
  [[dont_unroll]] for (int it = 0; it < kFalsiIters; ++it) {
    const float tm = (fa * tb - fb * ta) / (fa - fb);
    vec3 g;
    const float fm = cellPhi(kv, x, o, d, tm, it + 1 == kFalsiIters, g);
    if (it + 1 == kFalsiIters) grad = g;
    if ((fm < 0.0) == (fa < 0.0)) {
      ta = tm;
      fa = fm;
      if (side == -1) fb *= 0.5;
      side = -1;
    } else {
      tb = tm;
      fb = fm;
      if (side == 1) fa *= 0.5;
      side = 1;
    }
  }
  return (fa * tb - fb * ta) / (fa - fb);
}

// ---- raycast_math.hpp
bool clipAxis(float o, float d, int lo, int hi, inout float t0, inout float t1) {
  const float l = float(lo) - 1.0, h = float(hi) + 2.0;
  if (d != 0.0) {
    const float inv = 1.0 / d;
    float ta = (l - o) * inv, tb = (h - o) * inv;
    if (ta > tb) {
      const float s = ta;
      ta = tb;
      tb = s;
    }
    t0 = ta > t0 ? ta : t0;
    t1 = tb < t1 ? tb : t1;
    return true;
  }
  return !(o < l || o > h);
}
bool clipToBox(vec3 o, vec3 d, inout float t0, inout float t1) {
  if (!clipAxis(o.x, d.x, pc.bbox_min.x, pc.bbox_max.x, t0, t1)) return false;
  if (!clipAxis(o.y, d.y, pc.bbox_min.y, pc.bbox_max.y, t0, t1)) return false;
  if (!clipAxis(o.z, d.z, pc.bbox_min.z, pc.bbox_max.z, t0, t1)) return false;
  return t0 <= t1;
}

// The C++ refineCrossing -> surfaceHit (-> findExit -> falsiSampled) chain as one state machine with
// a single loadCorners call site: the driver inlines every call site, so this keeps the shader (and
// lavapipe's JIT time) small. Each iteration loads one cell: the cell walk's next cell (P_CELL_*) or
// the cell holding a sample point (the other phases). The sequence of cells and samples and the
// arithmetic are those of the C++ functions.
const int P_CELL_BACK = 0, P_CELL_FWD = 1, P_EXIT = 2, P_FALSI_OUT = 3, P_VALIDATE = 4, P_VOXEL = 5;
// returns 0: no crossing (march on), 1: surface hit at t_m, 2: a brush of the shell (march on past tw_out)
int refineMachine(vec3 o, vec3 d, ivec3 cand, float tc, float t_lo, bool refine, out float t_m, out vec3 n, out float tw_out) {
  t_m = 0.0;
  n = vec3(0.0);
  tw_out = 0.0;
  const bvec3 moving = notEqual(d, vec3(0.0));
  const ivec3 s = ivec3(mix(vec3(1.0), vec3(-1.0), lessThan(d, vec3(0.0))));
  const vec3 inv = mix(vec3(0.0), vec3(1.0) / d, moving);  // 1/d on moving axes (the select drops 1/0)
  int phase = refine ? P_CELL_BACK : P_VOXEL;
  Cell K;
  K.x = cand;
  const float t_back = tc - (kBracketBack + float(kBackSteps));
  float ta = 0.0, fa = 0.0, tb = 0.0, fb = 0.0;
  int ncell = 0, it = 0, side = 0;
  float tw = 0.0, t = 0.0, c = 0.0;
  vec3 g = vec3(0.0);
  [[dont_unroll]] for (int guard = 0; guard < 256; ++guard) {
    ++g_steps;
    const bool cell_phase = phase == P_CELL_BACK || phase == P_CELL_FWD;
    float ts = 0.0;
    bool want_grad = false;
    if (phase == P_EXIT) {
      if (!(ta < tw + float(kExitSteps))) {  // no exit found: planar step, capped
        t = tw + pc.w_m * pc.inv_voxel / (c > pc.min_cos ? c : pc.min_cos);
        phase = P_VALIDATE;
      } else {
        tb = ta + kExitStep;
      }
    }
    if (phase == P_EXIT) {
      ts = tb;
    } else if (phase == P_FALSI_OUT) {
      ts = (fa * tb - fb * ta) / (fa - fb);
    } else if (phase == P_VALIDATE) {
      ts = t;
    } else if (phase == P_VOXEL) {
      ts = tc;
      want_grad = true;
    }
    const vec3 p = o + d * ts;
    const ivec3 cell = cell_phase ? K.x : ivec3(floor(p));
    Corners kv;
    loadCorners(cell, kv);
    bool normal_now = false;
    if (cell_phase) {
      cellTimes(K, o, inv, s, moving);
      vec3 gs;
      bool check_exit = false;
      if (phase == P_CELL_BACK) {
        ta = K.t_in > t_lo ? K.t_in : t_lo;
        fa = cellPhi(kv, K.x, o, d, ta, false, gs);
        if (fa < 0.0) {  // inside at the cell entry: the crossing is further back
          if (!(ta > t_lo) || !(ta > t_back) || ++ncell > kMaxCells) return 0;
          K.x -= ivec3(equal(ivec3(K.ax_in), ivec3(0, 1, 2))) * s;  // K.x[ax_in] -= s[ax_in]
        } else {
          check_exit = true;
        }
      } else {  // P_CELL_FWD: the cell after the previous one; ta is its entry
        fa = cellPhi(kv, K.x, o, d, ta, false, gs);
        if (fa < 0.0) {  // the crossing is on the shared face
          tw = ta;
          cellPhi(kv, K.x, o, d, ta, true, g);
          normal_now = true;
        } else {
          check_exit = true;
        }
      }
      if (check_exit) {
        tb = K.t_out;
        fb = cellPhi(kv, K.x, o, d, tb, false, gs);
        if (fb < 0.0) {
          tw = cellFalsi(kv, K.x, o, d, ta, fa, tb, fb, g);
          normal_now = true;
        } else {
          if (!(K.t_in < tc + kBracketAhead) || ++ncell > kMaxCells) return 0;
          K.x += ivec3(equal(ivec3(K.ax_out), ivec3(0, 1, 2))) * s;  // K.x[ax_out] += s[ax_out]
          ta = tb;
          phase = P_CELL_FWD;
        }
      }
    } else {
      vec3 gs;
      const float f = interpCorners(kv, p - vec3(cell), want_grad, gs);
      if (phase == P_EXIT) {
        fb = f;
        if (fb >= 0.0) {
          phase = P_FALSI_OUT;
          it = 0;
          side = 0;
        } else {
          ta = tb;
          fa = fb;
        }
      } else if (phase == P_FALSI_OUT) {
        if ((f < 0.0) == (fa < 0.0)) {
          ta = ts;
          fa = f;
          if (side == -1) fb *= 0.5;
          side = -1;
        } else {
          tb = ts;
          fb = f;
          if (side == 1) fa *= 0.5;
          side = 1;
        }
        ++it;
        if (it == kFalsiIters) {
          const float root = (fa * tb - fb * ta) / (fa - fb);
          t = 0.5 * (tw + root);
          phase = P_VALIDATE;
        }
      } else if (phase == P_VALIDATE) {
        const float u = f + pc.w_m;
        tw_out = tw;
        if (!(u < 0.5 * pc.w_m)) return 2;
        t_m = t / pc.inv_voxel;
        return 1;
      } else {  // P_VOXEL
        g = gs;
        tw = tc;
        normal_now = true;
      }
    }
    if (normal_now) {  // surfaceHit: normal from the gradient, then the step to the surface
      const float gl = length(g);
      n = gl > 0.0 ? g * (1.0 / gl) : -d;
      c = -dot(n, d);
      if (c < 0.0) {
        n = -n;
        c = -c;
      }
      if (!refine) {
        t_m = tw / pc.inv_voxel;
        return 1;
      }
      if (c >= kMidpointBelowCos) {
        t = tw + pc.w_m * pc.inv_voxel / c;
        t_m = t / pc.inv_voxel;
        return 1;
      }
      // findExit(tw, kExitStep): sample ahead from the entry, inside just past it
      ta = tw;
      fa = -1e-6;
      phase = P_EXIT;
    }
  }
  return 0;
}

// ---- raycast_math.hpp: MarchCursor (the nodes the ray is in, kept by key), leaveBox, marchRay
// The tree cursor: MarchCursor::find. The upper and lower node the march is in are kept by key, so
// a step to the next leaf-sized cell is one child-mask (or march-mask) test.
struct Cursor {
  ivec3 up_key, lo_key;
  bool up_valid, lo_valid, has_up, lo_neg;
  pnanovdb_upper_handle_t up;
  pnanovdb_lower_handle_t lo;
  uint lo_mask;  // masks: first word of lo's lower-node mask
  uint lo_dist;  // cell distances: first word of lo's 4096 distance bytes (0: none)
};
// The leaf at c (c: a leaf-aligned coordinate) if it may hold a negative voxel (returns 1), else
// the size of the aligned cell around c the march steps over (8, 128 or 4096).
int cursorFind(inout Cursor k, ivec3 c, out pnanovdb_leaf_handle_t leaf) {
  leaf.address.byte_offset = 0u;
  const ivec3 ku = c & ivec3(~4095);
  if (!k.up_valid || ku != k.up_key) {
    const pnanovdb_root_tile_handle_t tile = pnanovdb_root_find_tile(GT, buf, g_root, c);
    k.has_up = !pnanovdb_address_is_null(tile.address) && !pnanovdb_int64_is_zero(pnanovdb_root_tile_get_child(buf, tile));
    if (k.has_up) k.up = pnanovdb_root_get_child(GT, buf, g_root, tile);
    k.up_key = ku;
    k.up_valid = true;
    k.lo_valid = false;
  }
  if (!k.has_up) return 4096;
  const ivec3 kl = c & ivec3(~127);
  if (!k.lo_valid || kl != k.lo_key) {
    const uint n = pnanovdb_upper_coord_to_offset(c);
    const bool has = pnanovdb_upper_get_child_mask(buf, k.up, n);
    if (has) k.lo = pnanovdb_upper_get_child(GT, buf, k.up, n);
    k.lo_neg = has && pnanovdb_read_float(buf, pnanovdb_lower_get_min_address(GT, buf, k.lo)) < 0.0;
    k.lo_key = kl;
    k.lo_valid = true;
    if (k.lo_neg && pc.use_masks != 0u) {
      k.lo_mask = lowerMaskWord(k.lo);
      k.lo_dist = pc.dist_base != 0u ? lowerDistWord(k.lo) : 0u;
    }
  }
  if (!k.lo_neg) return 128;
  const uint n = pnanovdb_lower_coord_to_offset(c);
  if (pc.use_masks != 0u) {  // bit n: child leaf n exists and its minimum is < 0
    if (!maskBit(k.lo_mask, n)) return 8;
    leaf = pnanovdb_lower_get_child(GT, buf, k.lo, n);
    return 1;
  }
  if (!pnanovdb_lower_get_child_mask(buf, k.lo, n)) return 8;
  leaf = pnanovdb_lower_get_child(GT, buf, k.lo, n);
  return leafMin(leaf) < 0.0 ? 1 : 8;
}
// The Chebyshev distance in leaf cells from cell C of the cursor's lower node to the nearest cell
// that may hold the shell: the table (masks with distances), else only 0 or 1 is known.
int cellDist(Cursor k, ivec3 C) {
  if (k.lo_dist != 0u) {
    const uint i = (uint(C.x & 15) << 8) | (uint(C.y & 15) << 4) | uint(C.z & 15);
    return int((masks[k.lo_dist + (i >> 2u)] >> (8u * (i & 3u))) & 255u);
  }
  const uint n = pnanovdb_lower_coord_to_offset(C * 8);
  if (pc.use_masks != 0u) return maskBit(k.lo_mask, n) ? 0 : 1;
  if (!pnanovdb_lower_get_child_mask(buf, k.lo, n)) return 1;
  return leafMin(pnanovdb_lower_get_child(GT, buf, k.lo, n)) < 0.0 ? 0 : 1;
}
int argMin3(vec3 v) { return (v.x < v.y && v.x < v.z) ? 0 : (v.y < v.z ? 1 : 2); }
float comp3(vec3 v, int a) { return a == 0 ? v.x : (a == 1 ? v.y : v.z); }
// crossAt per axis: the time the ray crosses the planes x_a = b.
vec3 crossAt(vec3 o, vec3 inv, ivec3 b) { return (vec3(b) - o) * inv; }
// leaveBox: the step out of the box of voxels [lo, hi]: false when it leaves after t1; else t, the
// exit axis a and the voxel c entered (exact on the exit axis, from the position on the others).
bool leaveBox(vec3 o, vec3 d, vec3 inv, ivec3 s, ivec3 lo, ivec3 hi, float t1, out float t, out int a, out ivec3 c) {
  const bvec3 fwd = greaterThan(s, ivec3(0));
  const vec3 te = crossAt(o, inv, mix(lo, hi + 1, fwd));
  a = argMin3(te);
  t = comp3(te, a);
  c = ivec3(0);
  if (!(t <= t1)) return false;
  const ivec3 q = clamp(ivec3(floor(o + d * t)), lo, hi);
  c = mix(q, mix(lo - 1, hi + 1, fwd), equal(ivec3(a), ivec3(0, 1, 2)));
  return true;
}

// castRay: setupRay, then marchRay and resolveCandidate alternating, as one flat loop (one step of
// the march per iteration, whatever the level: kFlatMarch). The steps, their order and every
// boundary time ((boundary - o) / d, so fine and coarse levels agree where they meet) are those
// of the C++ march; a candidate (a voxel with phi < 0 after a non-negative one or a coarse step,
// at a time >= t_skip) is resolved by refineMachine where the march stands, which then goes on
// from the next voxel (the C++ march's resume).
const int M_PROBE = 0, M_VOXEL = 1, M_CELL = 2;
// Specialization constant 2, the pass. 0: the whole cast, march and refinement alternating. 1: the
// march to the ray's first candidate only, parked in the outputs (out0.y = -1, out1 = the voxel and
// its entry time); the march alone needs fewer registers, so more rays run at once. 2: the parked
// rays go on from there with the same steps (the march state at a first candidate is its voxel and
// time, armed, no brush yet). Passes 1 then 2 give the results of 0 bit for bit.
layout(constant_id = 2) const int kPass = 0;
bool g_parked = false;  // pass 1: the ray stopped at its first candidate ...
ivec3 g_c = ivec3(0);   // ... in this voxel (pass 2: where it goes on)
float g_t = 0.0;        // ... entered at this index time
bool castRay(vec3 o_w, vec3 d_w, float tmin_m, float tmax_m, out float t_m, out vec3 n) {
  t_m = 0.0;
  n = vec3(0.0);
  const float len = length(d_w);
  if (!(len > 1e-6) || !(len < 1e30)) return false;
  d_w = d_w * (1.0 / len);
  if (!(o_w.x == o_w.x) || !(o_w.y == o_w.y) || !(o_w.z == o_w.z)) return false;
  const vec3 o = o_w * pc.inv_voxel;
  const vec3 d = d_w;
  float t0 = 0.0, t1 = tmax_m * pc.inv_voxel;
  if (!(t1 >= 0.0)) return false;
  const float t_first = t0;
  if (!clipToBox(o, d, t0, t1)) return false;
  const bvec3 moving = notEqual(d, vec3(0.0));
  const ivec3 s = ivec3(mix(vec3(1.0), vec3(-1.0), lessThan(d, vec3(0.0))));
  const ivec3 sp = ivec3(greaterThan(s, ivec3(0)));  // 1 on an axis the ray steps up
  const vec3 inv = mix(vec3(1e30), vec3(1.0) / d, moving);  // never exits along a still axis
  ivec3 c = ivec3(floor(o + d * t0));
  float t = t0;
  float t_skip = t0;
  bool armed = t0 > t_first + 1e-4;  // entered the box from outside: nothing behind us
  int brushes = 0;                    // pc.max_brushes of them end the ray
  if (kPass == 2) {  // resume at the parked first candidate
    c = g_c;
    t = g_t;
    armed = true;
  }
  Cursor cur;
  cur.up_valid = false;
  cur.lo_valid = false;
  cur.has_up = false;
  cur.lo_neg = false;
  cur.lo_mask = 0u;
  cur.lo_dist = 0u;
  ivec3 C = c >> 3;  // the leaf-sized cell; tc: the times the ray leaves it per axis
  vec3 tc = crossAt(o, inv, (C + sp) * 8);
  bool voxel_known = true;  // c is the voxel the ray is in (else: it entered C across entry_axis)
  int entry_axis = 0;
  int mode = M_PROBE;
  pnanovdb_leaf_handle_t leaf;
  leaf.address.byte_offset = 0u;
  uint lm = 0u;   // masks: first word of the leaf's value mask
  uint lv = 0u;   // voxel distances: first word of the leaf's 512 distance bytes (0: none)
  vec3 tm = vec3(0.0);  // M_VOXEL: exit times of voxel c per axis
  ivec3 l = ivec3(0);   // M_CELL: the lower node (16^3 cells) per axis
  int D = 1;            // M_CELL: Chebyshev distance of C from the nearest cell that may hold the shell
  const bool use_masks = pc.use_masks != 0u;
  [[dont_unroll]] for (int guard = 0; guard < (1 << 20); ++guard) {
    ++g_steps;
    if (mode == M_PROBE) {
      const int dim = cursorFind(cur, C * 8, leaf);
      if (dim == 1) {
        if (!voxel_known) {  // the entry voxel: on the entry face, the other axes from the position
          const ivec3 q = clamp(ivec3(floor(o + d * t)), C * 8, C * 8 + 7);
          c = mix(q, C * 8 + 7 * (1 - sp), equal(ivec3(entry_axis), ivec3(0, 1, 2)));
          voxel_known = true;
        }
        if (use_masks) lm = leafMaskWord(leaf);
        lv = (use_masks && pc.vdist_base != 0u) ? pc.vdist_base + 8u * lm : 0u;  // lm = 16 words per leaf
        tm = crossAt(o, inv, c + sp);
        mode = M_VOXEL;
      } else {
        armed = true;
        if (dim == 8) {  // leaf-sized cells of the current lower node: the cell DDA
          l = C >> 4;
          D = cur.lo_dist != 0u ? cellDist(cur, C) : 1;
          mode = M_CELL;
        } else {  // a node-sized cell: step over it to the neighbour across the face the ray leaves by
          const ivec3 bb = (C * 8) & ivec3(~(dim - 1));
          int a;
          if (!leaveBox(o, d, inv, s, bb, bb + (dim - 1), t1, t, a, c)) return false;
          C = c >> 3;
          tc = crossAt(o, inv, (C + sp) * 8);
          voxel_known = true;
          continue;
        }
      }
    }
    if (mode == M_VOXEL) {
      const uint off = leafOffset(c);
      // Dv: the Chebyshev distance of c from the leaf's nearest negative voxel (MarchMasks::leaf_dist)
      const int Dv = lv != 0u ? int((masks[lv + (off >> 2u)] >> (8u * (off & 3u))) & 255u) : 1;
      const bool neg = lv != 0u ? Dv == 0 : (use_masks ? maskBit(lm, off) : leafValue(leaf, off) < 0.0);
      if (neg) {
        if (armed && t >= t_skip) {  // a candidate: resolveCandidate, then on from the next voxel
          if (kPass == 1) {  // park it for pass 2
            g_parked = true;
            g_c = c;
            g_t = t;
            return false;
          }
          float tw;
          const int r = refineMachine(o, d, c, t, t0, pc.refine != 0, t_m, n, tw);
          if (r == 1) return t_m >= tmin_m && t_m <= tmax_m;
          if (r == 2) {
            if (++brushes >= pc.max_brushes) return false;
            t_skip = tw + kBracketAhead + 1.0;
          } else if (pc.refine != 0) {
            t_skip = t + kBracketAhead;  // the interpolated field was searched up to here
          }
          t_m = 0.0;
          n = vec3(0.0);
        }
      } else {
        armed = true;
      }
      int a;
      if (Dv >= 2) {
        // the cube of voxels within Dv - 1 (clipped to the leaf) holds no negative voxel: out of it in one step
        const ivec3 b0 = c & ivec3(~7);
        if (!leaveBox(o, d, inv, s, max(c - (Dv - 1), b0), min(c + (Dv - 1), b0 + 7), t1, t, a, c)) return false;
        tm = crossAt(o, inv, c + sp);
      } else {
        // step to the next voxel (HDDA's tie order); leaving the leaf steps the cell DDA too
        a = argMin3(tm);
        const bvec3 sel1 = equal(ivec3(a), ivec3(0, 1, 2));
        t = comp3(tm, a);
        c += ivec3(sel1) * s;
        tm = mix(tm, crossAt(o, inv, c + sp), sel1);
        if (!(t <= t1)) return false;
      }
      const bvec3 sel = equal(ivec3(a), ivec3(0, 1, 2));
      const ivec3 Cn = c >> 3;
      if (Cn != C) {
        C = Cn;
        tc = mix(tc, crossAt(o, inv, (C + sp) * 8), sel);
        mode = M_PROBE;  // voxel c is known: the leaf (or cell) there is looked up next
      }
    } else {
      int a;
      if (D <= 1) {
        a = argMin3(tc);
        t = comp3(tc, a);
        if (!(t <= t1)) return false;
        const bvec3 sel = equal(ivec3(a), ivec3(0, 1, 2));
        C += ivec3(sel) * s;
        tc = mix(tc, crossAt(o, inv, (C + sp) * 8), sel);
      } else {
        // the empty cube of cells within D - 1 of C, clipped to the node: out of it in one step
        const ivec3 nb = l * 16;
        const ivec3 lo_v = max(C - (D - 1), nb) * 8, hi_v = min(C + (D - 1), nb + 15) * 8 + 7;
        if (!leaveBox(o, d, inv, s, lo_v, hi_v, t1, t, a, c)) return false;
        C = c >> 3;
        tc = crossAt(o, inv, (C + sp) * 8);
      }
      entry_axis = a;
      const bool left = (C >> 4) != l;
      if (!left) D = cellDist(cur, C);
      if (left || D == 0) {  // left the lower node, or a leaf that may hold the shell
        voxel_known = false;
        mode = M_PROBE;
      }
    }
  }
  return false;
}

void main() {
  uint li;
  vec3 o, d;
  if (!invocationRay(li, o, d)) return;
  if (kPass == 2) {
    const vec4 s0 = out0[li];
    if (s0.y != -1.0) return;  // ended in pass 1
    const vec4 s1 = out1[li];
    g_c = ivec3(s1.xyz);  // voxel coordinates as floats: exact below 2^24
    g_t = s1.w;
    g_steps = uint(s0.w);
  }
  float t = 0.0;
  vec3 n = vec3(0.0);
  const bool hit = castRay(o, d, pc.min_r, pc.max_r, t, n);
  if (kPass == 1 && g_parked) {
    out0[li] = vec4(0.0, -1.0, 0.0, float(g_steps));
    out1[li] = vec4(vec3(g_c), g_t);
    return;
  }
  int mp = -1;
  vec3 pm = vec3(0.0);
  if (hit) {
    const float dl = length(d);
    pm = o + d * (t / dl);
    if (pc.igrid_offset != 0u) {
      pnanovdb_grid_handle_t ig;
      ig.address.byte_offset = pc.igrid_offset;
      pnanovdb_root_handle_t iroot = pnanovdb_tree_get_root(buf, pnanovdb_grid_get_tree(buf, ig));
      pnanovdb_readaccessor_t iacc;
      pnanovdb_readaccessor_init(iacc, iroot);
      const ivec3 q = ivec3(floor(pm * pc.inv_voxel + vec3(0.5)));
      mp = pnanovdb_read_int32(buf, pnanovdb_readaccessor_get_value_address(GTI, buf, iacc, q));
    }
  } else {
    t = 0.0;
    n = vec3(0.0);
  }
  out0[li] = vec4(t, hit ? 1.0 : 0.0, intBitsToFloat(mp), float(g_steps));
  out1[li] = vec4(pm, hit ? 1.0 : 0.0);
  out2[li] = vec4(n, 0.0);
}
