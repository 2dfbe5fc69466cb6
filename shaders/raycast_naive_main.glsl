// Body of shaders/raycast_naive.comp and raycast_naive_one.comp (the buffer variants as in
// raycast_main.glsl). Naive baseline for the benchmarks: plain PNanoVDB zero crossing
// (pnanovdb_hdda_zero_crossing, the GLSL twin of nanovdb::ZeroCrossing) on the same grid;
// voxel-quantised, no normal, no refinement.
#include "raycast_common.glsl"

void main() {
  uint li;
  vec3 o, d;
  if (!invocationRay(li, o, d)) return;
  float t = 0.0;
  bool hit = false;
  const float len = length(d);
  if (len > 1e-6 && len < 1e30) {
    const vec3 du = d * (1.0 / len);
    // nanovdb Ray::worldToIndexF with the map's scale-only transform: index = world * inv_voxel,
    // direction normalised; t back to metres by the index-space length of the unit direction
    vec3 io = o * pc.inv_voxel;
    vec3 id = du * pc.inv_voxel;
    const float il = length(id);
    id /= il;
    float thit = 0.0, v = 0.0;
    if (pnanovdb_hdda_zero_crossing(GT, buf, acc, io, 0.0, id, 1.0e30, thit, v)) {
      t = thit / il;
      hit = t >= pc.min_r && t <= pc.max_r;
    }
  }
  if (!hit) t = 0.0;
  const vec3 pm = hit ? o + d * (t / len) : vec3(0.0);
  out0[li] = vec4(t, hit ? 1.0 : 0.0, intBitsToFloat(-1), 0.0);
  out1[li] = vec4(pm, hit ? 1.0 : 0.0);
  out2[li] = vec4(0.0);
}
