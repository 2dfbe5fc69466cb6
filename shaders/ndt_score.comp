#version 450
// NDT score, gradient and Hessian of every source point, reduced per workgroup.
// GLSL twin of kern::ndtAccumulateVoxel + kern::ndtPointToSystem
// (include/vdbloc/registration/kernels/registration_math.hpp), in float; the host sums the
// per-group records in double. Held to the CPU by tests/test_registration_vulkan.cpp.
layout(local_size_x = 128) in;
layout(std430, set = 0, binding = 0) readonly buffer Src { vec4 src[]; };
layout(std430, set = 0, binding = 1) readonly buffer Means { vec4 means[]; };
layout(std430, set = 0, binding = 2) readonly buffer Icov { vec4 icov[]; };        // 3 rows per Gaussian
layout(std430, set = 0, binding = 3) readonly buffer CellKeys { ivec4 cell_keys[]; };
layout(std430, set = 0, binding = 4) readonly buffer CellVals { int cell_vals[]; };
layout(std430, set = 0, binding = 5) readonly buffer CellStart { int cell_start[]; };
layout(std430, set = 0, binding = 6) readonly buffer CellVox { int cell_vox[]; };
layout(std430, set = 0, binding = 7) writeonly buffer Out { float partial[]; };    // 32 per group (sumPartials layout)
layout(push_constant) uniform PC {
  vec4 r0; vec4 r1; vec4 r2;  // rows of [R | t]
  float d1; float d2; float inv_res; uint n;
  uint mask; uint want_hessian; uint pad0; uint pad1;
} pc;

#extension GL_GOOGLE_include_directive : require
#include "reg_common.glsl"

const uint NV = 31u;  // H upper triangle (21), b (6), e, inliers, r2, r2_euclid (rmse)
shared float sh[NV][128];

void main() {
  const uint lid = gl_LocalInvocationID.x;
  const uint group = gl_WorkGroupID.x + gl_WorkGroupID.y * gl_NumWorkGroups.x;
  // a 2D dispatch (more groups than maxWorkgroupCountX) rounds the group count up: the extra
  // groups would write records past the buffer (uniform per workgroup, before any barrier)
  if (group * 128u >= pc.n) return;
  const uint i = group * 128u + lid;
  float vals[NV];
  for (uint k = 0u; k < NV; ++k) vals[k] = 0.0;
  if (i < pc.n) {
    const vec3 p = src[i].xyz;
    const vec3 q = vec3(dot(pc.r0.xyz, p) + pc.r0.w, dot(pc.r1.xyz, p) + pc.r1.w, dot(pc.r2.xyz, p) + pc.r2.w);
    const ivec3 c = ivec3(floor(q * pc.inv_res));
    const int cell = tableLookup(c, pc.mask);
    if (cell >= 0) {
      float e = 0.0, r2 = 0.0, r2e = 0.0;
      vec3 g3 = vec3(0.0);
      mat3 M3 = mat3(0.0);
      bool hit = false, contributed = false;
      const int b0 = cell_start[cell], b1 = cell_start[cell + 1];
      for (int k = b0; k < b1; ++k) {
        const int v = cell_vox[k];
        hit = true;
        const vec3 x = q - means[v].xyz;
        const vec3 S0 = icov[3 * v].xyz, S1 = icov[3 * v + 1].xyz, S2 = icov[3 * v + 2].xyz;
        const vec3 Six = vec3(dot(S0, x), dot(S1, x), dot(S2, x));
        const float m = dot(x, Six);
        r2 += m;  // every term, before the cut (kern::ndtAccumulateVoxel)
        r2e += dot(x, x);
        if (pc.d2 * m * 0.5 > 18.0) continue;  // same cut as the C++ (e^-18)
        const float ex = exp(-pc.d2 * m * 0.5);
        e += pc.d1 * ex;
        const float cc = -pc.d1 * pc.d2 * ex;
        g3 += cc * Six;
        // icov is symmetric: the rows are the columns
        M3 += cc * (mat3(S0, S1, S2) - pc.d2 * outerProduct(Six, Six));
        contributed = true;
      }
      vals[27] = e;
      vals[28] = hit ? 1.0 : 0.0;
      vals[29] = r2;
      vals[30] = r2e;
      if (contributed) {
        const mat3 R = transpose(mat3(pc.r0.xyz, pc.r1.xyz, pc.r2.xyz));
        const vec3 u = transpose(R) * g3;
        const vec3 bt = u;
        const vec3 br = cross(p, u);
        vals[21] = bt.x; vals[22] = bt.y; vals[23] = bt.z;
        vals[24] = br.x; vals[25] = br.y; vals[26] = br.z;
        if (pc.want_hessian != 0u) {
          const mat3 Mp = transpose(R) * M3 * R;
          const mat3 P = skew(p);
          const mat3 Htr = -(Mp * P);
          mat3 Hrr = transpose(P) * Mp * P;
          const float up = dot(u, p);
          float H[36];
          for (int a = 0; a < 3; ++a)
            for (int b = 0; b < 3; ++b) {
              H[a * 6 + b] = Mp[b][a];           // row a, column b
              H[a * 6 + 3 + b] = Htr[b][a];
              float so = 0.5 * (u[b] * p[a] + u[a] * p[b]) - (a == b ? up : 0.0);
              H[(3 + a) * 6 + 3 + b] = Hrr[b][a] + so;
            }
          uint t = 0u;
          for (int a = 0; a < 6; ++a)
            for (int b = a; b < 6; ++b) vals[t++] = H[a * 6 + b];
        }
      }
    }
  }
  for (uint k = 0u; k < NV; ++k) sh[k][lid] = vals[k];
  barrier();
  for (uint stride = 64u; stride > 0u; stride >>= 1u) {
    if (lid < stride)
      for (uint k = 0u; k < NV; ++k) sh[k][lid] += sh[k][lid + stride];
    barrier();
  }
  if (lid == 0u)
    for (uint k = 0u; k < NV; ++k) partial[group * 32u + k] = sh[k][0];
}
