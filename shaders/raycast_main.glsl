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
void loadCorners(ivec3 ijk, out Corners vals) {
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

// ---- nanovdb::HDDA (util/HDDA.h), ported operation by operation
struct Hdda {
  int dim;
  float t0, t1;
  ivec3 voxel, stp;
  vec3 delta, nxt;
};
void hddaInitAxis(float d, float inv, int voxel, float pos, float t0, int dim, out float nxt, out int stp, out float delta) {
  if (d == 0.0) {
    nxt = 3.402823466e+38;
    stp = 0;
    delta = 0.0;  // never read (the axis is never stepped)
  } else if (inv > 0.0) {
    stp = 1;
    nxt = t0 + (float(voxel + dim) - pos) * inv;
    delta = inv;
  } else {
    stp = -1;
    nxt = t0 + (float(voxel) - pos) * inv;
    delta = -inv;
  }
}
void hddaInit(inout Hdda h, vec3 o, vec3 d, vec3 inv, float t0, float t1, int dim) {
  h.dim = dim;
  h.t0 = t0;
  h.t1 = t1;
  const vec3 pos = o + d * t0;
  h.voxel = ivec3(floor(pos)) & ivec3(~(dim - 1));
  hddaInitAxis(d.x, inv.x, h.voxel.x, pos.x, h.t0, dim, h.nxt.x, h.stp.x, h.delta.x);
  hddaInitAxis(d.y, inv.y, h.voxel.y, pos.y, h.t0, dim, h.nxt.y, h.stp.y, h.delta.y);
  hddaInitAxis(d.z, inv.z, h.voxel.z, pos.z, h.t0, dim, h.nxt.z, h.stp.z, h.delta.z);
}
void hddaUpdateAxis(int stp, int voxel, float pos, float inv, float t0, int dim, inout float nxt) {
  if (stp == 0) return;
  nxt = t0 + (float(voxel) - pos) * inv;
  if (stp > 0) nxt += float(dim) * inv;
}
// Unlike nanovdb::HDDA::update, the voxel at the ray position is kept inside the cell the last step
// entered (h.voxel, aligned to the old dim), as the C++ march keeps its entry voxel inside the cell:
// on a face the ray crosses while moving down an axis, floor() of the position is the voxel being
// left, and HDDA's update then put the march back into the previous cell at the same t0. Where two
// faces meet (a ray through a voxel edge) probes there and back alternated dims forever: a ray from
// pose (0.5, 1, 0) of the hdl_map needed 9,293 such updates on lavapipe before rounding let it out,
// and with other rounding (FMA contraction on a GPU) it need not get out at all.
void hddaUpdate(inout Hdda h, vec3 o, vec3 d, vec3 inv, int dim) {
  if (h.dim == dim) return;
  const ivec3 cell = h.voxel;
  const int old_dim = h.dim;
  h.dim = dim;
  const vec3 pos = o + d * h.t0;
  h.voxel = clamp(ivec3(floor(pos)), cell, cell + ivec3(old_dim - 1)) & ivec3(~(dim - 1));
  hddaUpdateAxis(h.stp.x, h.voxel.x, pos.x, inv.x, h.t0, dim, h.nxt.x);
  hddaUpdateAxis(h.stp.y, h.voxel.y, pos.y, inv.y, h.t0, dim, h.nxt.y);
  hddaUpdateAxis(h.stp.z, h.voxel.z, pos.z, inv.z, h.t0, dim, h.nxt.z);
}
bool hddaStep(inout Hdda h) {
  int axis;
  if (h.nxt.x < h.nxt.y && h.nxt.x < h.nxt.z) axis = 0;
  else if (h.nxt.y < h.nxt.z) axis = 1;
  else axis = 2;
  // h.nxt[axis] += dim * delta[axis]; h.voxel[axis] += dim * stp[axis], by selects (a runtime
  // component index would put the vectors in memory)
  const bvec3 sel = equal(ivec3(axis), ivec3(0, 1, 2));
  h.t0 = axis == 0 ? h.nxt.x : (axis == 1 ? h.nxt.y : h.nxt.z);
  h.nxt = mix(h.nxt, h.nxt + float(h.dim) * h.delta, sel);
  h.voxel += ivec3(sel) * (h.dim * h.stp);
  return h.t0 <= h.t1;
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
  const vec3 inv = vec3(1.0 / d.x, 1.0 / d.y, 1.0 / d.z);
  ivec3 ijk = ivec3(floor(o + d * t0));
  pnanovdb_leaf_handle_t leaf;
  bool in_leaf = false;
  ivec3 leaf_origin = ivec3(0);
  uint leaf_words = 0u;  // masks: first word of the current leaf's value mask
  const bool use_masks = pc.use_masks != 0u;
  Hdda h;
  bool first = true, need_probe = true;
  bool armed = t0 > t_first + 1e-4;
  float t_skip = t0;
  int brushes = 0;  // kMaxBrushes ends the ray
  // the guard only bounds a pathological ray (the C++ march's 2^20); a ray crosses far fewer cells
  [[dont_unroll]] for (int guard = 0; guard < (1 << 20); ++guard) {
    ++g_steps;
    if (need_probe) {
      // one descent: the leaf at ijk, or the level of the tile that holds it (NanoVDB getDim:
      // lower tile 8, upper tile 128, root tile/background 4096). With masks, a cell of the lower
      // node the accessor holds whose mask bit is clear (no leaf, or a leaf with minimum >= 0: both
      // dim 8) takes no descent at all, and a leaf's minimum is its bit in the lower node's mask.
      int dim = 0;
      bool fast = false;
      if (use_masks && !first && !pnanovdb_address_is_null(acc.lower.address)) {
        const ivec3 dk = ijk ^ acc.key;
        if (((dk.x | dk.y | dk.z) & ~127) == 0 && !maskBit(lowerMaskWord(acc.lower), pnanovdb_lower_coord_to_offset(ijk))) {
          fast = true;
          dim = 8;
          in_leaf = false;
        }
      }
      if (!fast) {
        uint level = 0u;
        pnanovdb_readaccessor_get_value_address_and_level(GT, buf, acc, ijk, level);
        in_leaf = level == 0u;
        leaf = acc.leaf;
        leaf_origin = leafOrigin(ijk);
        if (in_leaf) {
          bool neg_min;
          if (use_masks) {
            neg_min = maskBit(lowerMaskWord(acc.lower), pnanovdb_lower_coord_to_offset(ijk));
            leaf_words = leafMaskWord(leaf);
          } else {
            neg_min = leafMin(leaf) < 0.0;
          }
          dim = neg_min ? 1 : 8;
        } else {
          dim = level == 1u ? 8 : (level == 2u ? 128 : 4096);
        }
      }
      if (first) hddaInit(h, o, d, inv, t0, t1, dim);
      else hddaUpdate(h, o, d, inv, dim);
      first = false;
    }
    if (h.dim == 1) {
      const ivec3 vx = h.voxel;
      bool neg;
      if (in_leaf && leafOrigin(vx) == leaf_origin)
        neg = use_masks ? maskBit(leaf_words, leafOffset(vx)) : leafValue(leaf, leafOffset(vx)) < 0.0;
      else
        neg = accValue(vx) < 0.0;
      if (neg) {
        if (armed && h.t0 >= t_skip) {
          float tw;
          const int r = refineMachine(o, d, vx, h.t0, t0, pc.refine != 0, t_m, n, tw);
          if (r == 1) return t_m >= tmin_m && t_m <= tmax_m;
          if (r == 2) {
            if (++brushes >= kMaxBrushes) return false;
            t_skip = tw + kBracketAhead + 1.0;
          }
          else if (r == 0 && pc.refine != 0) t_skip = h.t0 + kBracketAhead;
        }
      } else {
        armed = true;
      }
    } else {
      armed = true;
    }
    if (!hddaStep(h)) break;
    ijk = h.voxel;
    need_probe = !(h.dim == 1 && in_leaf && leafOrigin(ijk) == leaf_origin);
  }
  return false;
}

void main() {
  uint li;
  vec3 o, d;
  if (!invocationRay(li, o, d)) return;
  float t = 0.0;
  vec3 n = vec3(0.0);
  const bool hit = castRay(o, d, pc.min_r, pc.max_r, t, n);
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
