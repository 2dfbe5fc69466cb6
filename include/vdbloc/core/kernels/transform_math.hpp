/// @file transform_math.hpp
/// @brief Per-point rigid transform, shared verbatim by the CPU and CUDA paths.
/// GLSL twin: shaders/transform.comp (held to this by tests/test_transform.cpp).
#pragma once

#include "vdbloc/core/hostdev.hpp"

namespace vdbloc::kern {

/// Row-major 3x4 rigid transform [R | t] in float.
struct Rigid3f {
  float m[12];
};

/// out = R * in + t, for a homogeneous point (x, y, z, 1); w is copied.
VDBLOC_HOSTDEV VDBLOC_INLINE void transformPoint(const Rigid3f& T, const float* in, float* out) {
  const float x = in[0], y = in[1], z = in[2];
  out[0] = T.m[0] * x + T.m[1] * y + T.m[2] * z + T.m[3];
  out[1] = T.m[4] * x + T.m[5] * y + T.m[6] * z + T.m[7];
  out[2] = T.m[8] * x + T.m[9] * y + T.m[10] * z + T.m[11];
  out[3] = in[3];
}

}  // namespace vdbloc::kern
