// Shared GLSL helpers of the registration shaders: the voxel hash table of
// kern::voxelLookup (include/vdbloc/registration/kernels/registration_math.hpp). The including
// shader declares cell_keys (ivec4) and cell_vals (int).
uint voxelHash(ivec3 c) {
  return (uint(c.x) * 73856093u) ^ (uint(c.y) * 19349669u) ^ (uint(c.z) * 83492791u);
}
int tableLookup(ivec3 c, uint mask) {
  uint h = voxelHash(c) & mask;
  for (uint probe = 0u; probe <= mask; ++probe) {
    const ivec4 key = cell_keys[h];
    if (key.w == 0) return -1;
    if (key.x == c.x && key.y == c.y && key.z == c.z) return cell_vals[h];
    h = (h + 1u) & mask;
  }
  return -1;
}
mat3 skew(vec3 v) {  // skew(v) * w = cross(v, w); mat3 takes columns
  return mat3(vec3(0.0, v.z, -v.y), vec3(-v.z, 0.0, v.x), vec3(v.y, -v.x, 0.0));
}
