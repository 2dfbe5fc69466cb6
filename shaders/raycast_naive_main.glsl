// Body of shaders/raycast_naive.comp and raycast_naive_one.comp (the buffer variants as in
// raycast_main.glsl). Naive baseline for the benchmarks: plain PNanoVDB zero crossing
// (pnanovdb_hdda_zero_crossing, the GLSL twin of nanovdb::ZeroCrossing) on the same grid;
// voxel-quantised, no normal, no refinement.
#include "raycast_common.glsl"

void main() {
  const uint li = gl_GlobalInvocationID.x + gl_GlobalInvocationID.y * gl_NumWorkGroups.x * gl_WorkGroupSize.x;
  if (li >= pc.n_total) return;
  const uint gi = li + pc.ray_offset;
  const uint p = gi / pc.n_rays, k = gi - p * pc.n_rays;
  pnanovdb_grid_handle_t grid;
  grid.address.byte_offset = 0u;
  pnanovdb_root_handle_t root = pnanovdb_tree_get_root(buf, pnanovdb_grid_get_tree(buf, grid));
  pnanovdb_readaccessor_init(acc, root);
  const vec4 r0 = poses[3u * p], r1 = poses[3u * p + 1u], r2 = poses[3u * p + 2u];
  const vec3 ds = dirs[k].xyz;
  const vec3 o = vec3(r0.w, r1.w, r2.w);
  const vec3 d = vec3(r0.x * ds.x + r0.y * ds.y + r0.z * ds.z, r1.x * ds.x + r1.y * ds.y + r1.z * ds.z,
                      r2.x * ds.x + r2.y * ds.y + r2.z * ds.z);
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
