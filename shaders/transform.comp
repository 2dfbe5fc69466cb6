#version 450
// GLSL twin of include/vdbloc/core/kernels/transform_math.hpp (kern::transformPoint).
layout(local_size_x = 256) in;
layout(std430, set = 0, binding = 0) readonly buffer In { vec4 pin[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Out { vec4 pout[]; };
layout(push_constant) uniform PC {
  vec4 r0; vec4 r1; vec4 r2;  // rows of [R | t]
  uint n;
} pc;
void main() {
  uint i = gl_GlobalInvocationID.x + gl_GlobalInvocationID.y * gl_NumWorkGroups.x * gl_WorkGroupSize.x;
  if (i >= pc.n) return;
  vec4 p = pin[i];
  // same operation order as the C++: m0*x + m1*y + m2*z + m3
  pout[i] = vec4(((pc.r0.x * p.x + pc.r0.y * p.y) + pc.r0.z * p.z) + pc.r0.w,
                 ((pc.r1.x * p.x + pc.r1.y * p.y) + pc.r1.z * p.z) + pc.r1.w,
                 ((pc.r2.x * p.x + pc.r2.y * p.y) + pc.r2.z * p.z) + pc.r2.w, p.w);
}
