// Shared by shaders/raycast.comp and shaders/raycast_naive.comp: bindings, push constants, the
// split-buffer PNanoVDB reader and leaf helpers. Include after #version.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
// The workgroup width is specialization constant 0 (64 unless the host sets it: VDBLOC_VK_RAYCAST_WG)
layout(local_size_x = 64, local_size_x_id = 0) in;

layout(std430, set = 0, binding = 0) readonly buffer G0 { uint g0[]; };
layout(std430, set = 0, binding = 1) readonly buffer G1 { uint g1[]; };
layout(std430, set = 0, binding = 2) readonly buffer G2 { uint g2[]; };
layout(std430, set = 0, binding = 3) readonly buffer G3 { uint g3[]; };
layout(std430, set = 0, binding = 4) readonly buffer Dirs { vec4 dirs[]; };
layout(std430, set = 0, binding = 5) readonly buffer Poses { vec4 poses[]; };  // 3 rows of [R | t] per pose
// Out0 and Out1 are read too by the second pass of a two-pass cast (shaders/raycast_main.glsl, kPass)
layout(std430, set = 0, binding = 6) buffer Out0 { vec4 out0[]; };  // range, hit, map_point (bits), steps (refined) / 0
layout(std430, set = 0, binding = 7) buffer Out1 { vec4 out1[]; };  // hit point, map frame
layout(std430, set = 0, binding = 8) writeonly buffer Out2 { vec4 out2[]; };  // normal, map frame
// March masks (kern::MarchMasks as 32-bit words, read when pc.use_masks != 0): 16 words per leaf
// (bit n of word 16 l + n / 32: value n of leaf l < 0), then from word pc.lower_base 128 words per
// lower node (bit n: child leaf n exists with minimum < 0), then from word pc.dist_base (where not
// 0) 1024 words per lower node: byte n (little-endian in its word) = kern::MarchMasks::lower_dist,
// and from word pc.vdist_base (where not 0) 128 words per leaf: byte n = kern::MarchMasks::leaf_dist.
// Node l = (byte offset - first node offset) / node size, the position in the grid's contiguous
// leaf / lower array.
layout(std430, set = 0, binding = 9) readonly buffer Masks { uint masks[]; };

layout(push_constant) uniform PC {
  float inv_voxel;
  float w_m;
  float min_cos;
  int refine;
  ivec4 bbox_min;
  ivec4 bbox_max;
  uint n_rays;      // rays per pose (direction table size)
  uint n_total;     // rays in this dispatch
  uint ray_offset;  // global index of this dispatch's first ray
  int mode;         // 0 shell march, 1 naive ZeroCrossing
  float min_r;
  float max_r;
  uint chunk_log2;
  uint igrid_offset;
  uint first_leaf;   // byte offset of the float grid's first leaf (masks only)
  uint first_lower;  // byte offset of its first lower node
  uint lower_base;   // word index of the lower-node masks in masks[]
  uint use_masks;    // 0: read leaf values / minima from the grid (same results)
  uint order;        // > 1: the slice's rays interleaved in this many groups (invocationRay)
  uint dist_base;    // word index of the cell distances in masks[] (1024 words per lower node); 0: none
  int max_brushes;   // CastParams::max_brushes (RaycastSettings; kern::kMaxBrushes = 8 by default)
  uint vdist_base;   // word index of the voxel distances in masks[] (128 words per leaf); 0: none
} pc;

#define PNANOVDB_GLSL
#define PNANOVDB_BUF_CUSTOM
struct pnanovdb_buf_t { uint unused; };
uint pnanovdb_buf_read_uint32(pnanovdb_buf_t buf, uint byte_offset) {
  const uint w = byte_offset >> 2u;
#ifdef VDBLOC_ONE_GRID_BUFFER
  return g0[w];  // the host binds this variant only when every grid byte is in binding 0
#else
  const uint c = w >> pc.chunk_log2;
  const uint r = w & ((1u << pc.chunk_log2) - 1u);
  if (c == 0u) return g0[r];
  if (c == 1u) return g1[r];
  if (c == 2u) return g2[r];
  return g3[r];
#endif
}
uvec2 pnanovdb_buf_read_uint64(pnanovdb_buf_t buf, uint byte_offset) {
  uvec2 ret;
  ret.x = pnanovdb_buf_read_uint32(buf, byte_offset + 0u);
  ret.y = pnanovdb_buf_read_uint32(buf, byte_offset + 4u);
  return ret;
}
#define pnanovdb_grid_type_t uint
#define PNANOVDB_GRID_TYPE_GET(grid_typeIn, nameIn) pnanovdb_grid_type_constants[grid_typeIn].nameIn
#include "nanovdb/PNanoVDB.h"

const uint GT = PNANOVDB_GRID_TYPE_FLOAT;
const uint GTI = PNANOVDB_GRID_TYPE_INT32;
// refinement constants: keep equal to raycast_math.hpp
const float kBracketBack = 1.0;
const int kBackSteps = 12;
const float kBracketAhead = 2.0;
const int kFalsiIters = 3;
const int kExitSteps = 16;
const float kExitStep = 1.0;
const int kMaxCells = 64;
const float kMidpointBelowCos = 0.3;

pnanovdb_buf_t buf;
pnanovdb_readaccessor_t acc;
pnanovdb_root_handle_t g_root;  // the float grid's root (invocationRay)

// ---- the ray of this invocation: slot li in the output slice, origin o and direction d (map
// frame) from its pose (3 rows of [R | t]) and sensor-frame direction; initialises acc. False past
// the slice's end. With pc.order = G > 1 the slice's rays are cut into G groups of m = ceil(n / G)
// consecutive rays and invocation j casts ray j / G of group j % G (the CUDA kernel's orderedRay):
// the lanes of a subgroup cast rays m apart, not neighbours of one beam (the host dispatches G m
// invocations).
bool invocationRay(out uint li, out vec3 o, out vec3 d) {
  li = gl_GlobalInvocationID.x + gl_GlobalInvocationID.y * gl_NumWorkGroups.x * gl_WorkGroupSize.x;
  if (pc.order > 1u) {
    const uint m = (pc.n_total + pc.order - 1u) / pc.order;
    if (li >= m * pc.order) return false;
    li = (li % pc.order) * m + li / pc.order;
  }
  if (li >= pc.n_total) return false;
  const uint gi = li + pc.ray_offset;
  const uint p = gi / pc.n_rays, k = gi - p * pc.n_rays;
  pnanovdb_grid_handle_t grid;
  grid.address.byte_offset = 0u;
  g_root = pnanovdb_tree_get_root(buf, pnanovdb_grid_get_tree(buf, grid));
  pnanovdb_readaccessor_init(acc, g_root);
  const vec4 r0 = poses[3u * p], r1 = poses[3u * p + 1u], r2 = poses[3u * p + 2u];
  const vec3 ds = dirs[k].xyz;
  o = vec3(r0.w, r1.w, r2.w);
  d = vec3(r0.x * ds.x + r0.y * ds.y + r0.z * ds.z, r1.x * ds.x + r1.y * ds.y + r1.z * ds.z,
           r2.x * ds.x + r2.y * ds.y + r2.z * ds.z);
  return true;
}

// ---- leaf helpers (NanoVDB's leaf->getValue(n) / leaf->minimum())
float leafValue(pnanovdb_leaf_handle_t leaf, uint n) {
  return pnanovdb_read_float(buf, pnanovdb_leaf_get_table_address(GT, buf, leaf, n));
}
float leafMin(pnanovdb_leaf_handle_t leaf) { return pnanovdb_read_float(buf, pnanovdb_leaf_get_min_address(GT, buf, leaf)); }
ivec3 leafOrigin(ivec3 ijk) { return ijk & ivec3(~7); }
uint leafOffset(ivec3 q) { return (uint(q.x & 7) << 6) | (uint(q.y & 7) << 3) | uint(q.z & 7); }
// ---- march masks (kern::MarchMasks / maskBit)
const uint kLeafBytes = PNANOVDB_GRID_TYPE_GET(GT, leaf_size);
const uint kLowerBytes = PNANOVDB_GRID_TYPE_GET(GT, lower_size);
bool maskBit(uint word0, uint n) { return ((masks[word0 + (n >> 5u)] >> (n & 31u)) & 1u) != 0u; }
uint leafMaskWord(pnanovdb_leaf_handle_t leaf) { return 16u * ((leaf.address.byte_offset - pc.first_leaf) / kLeafBytes); }
uint lowerNode(pnanovdb_lower_handle_t lower) { return (lower.address.byte_offset - pc.first_lower) / kLowerBytes; }
uint lowerMaskWord(pnanovdb_lower_handle_t lower) { return pc.lower_base + 128u * lowerNode(lower); }
uint lowerDistWord(pnanovdb_lower_handle_t lower) { return pc.dist_base + 1024u * lowerNode(lower); }

