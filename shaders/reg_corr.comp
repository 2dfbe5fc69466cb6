#version 450
// Nearest target point within max distance for every transformed source point, from a voxel
// grid of the target points with cell = max distance (27 cells hold every candidate, so the
// result is the exact nearest neighbour, as the CPU kd-tree gives). Held to the CPU by
// tests/test_registration_vulkan.cpp.
layout(local_size_x = 128) in;
layout(std430, set = 0, binding = 0) readonly buffer Src { vec4 src[]; };
layout(std430, set = 0, binding = 1) readonly buffer Tgt { vec4 tgt[]; };
layout(std430, set = 0, binding = 2) readonly buffer CellKeys { ivec4 cell_keys[]; };
layout(std430, set = 0, binding = 3) readonly buffer CellVals { int cell_vals[]; };
layout(std430, set = 0, binding = 4) readonly buffer CellStart { int cell_start[]; };
layout(std430, set = 0, binding = 5) readonly buffer CellPts { int cell_pts[]; };
layout(std430, set = 0, binding = 6) writeonly buffer Corr { int corr[]; };
layout(push_constant) uniform PC {
  vec4 r0; vec4 r1; vec4 r2;
  float inv_cell; float max_d2; uint n; uint mask;
} pc;

#extension GL_GOOGLE_include_directive : require
#include "reg_common.glsl"

void main() {
  const uint i = gl_GlobalInvocationID.x + gl_GlobalInvocationID.y * gl_NumWorkGroups.x * gl_WorkGroupSize.x;
  if (i >= pc.n) return;
  const vec3 p = src[i].xyz;
  const vec3 q = vec3(dot(pc.r0.xyz, p) + pc.r0.w, dot(pc.r1.xyz, p) + pc.r1.w, dot(pc.r2.xyz, p) + pc.r2.w);
  const ivec3 c = ivec3(floor(q * pc.inv_cell));
  float best = pc.max_d2;
  int best_i = -1;
  for (int dx = -1; dx <= 1; ++dx)
    for (int dy = -1; dy <= 1; ++dy)
      for (int dz = -1; dz <= 1; ++dz) {
        const int cell = tableLookup(c + ivec3(dx, dy, dz), pc.mask);
        if (cell < 0) continue;
        for (int k = cell_start[cell]; k < cell_start[cell + 1]; ++k) {
          const int j = cell_pts[k];
          const vec3 d = tgt[j].xyz - q;
          const float d2 = dot(d, d);
          if (d2 < best || (d2 == best && best_i >= 0 && j < best_i)) {
            best = d2;
            best_i = j;
          }
        }
      }
  corr[i] = best_i;
}
