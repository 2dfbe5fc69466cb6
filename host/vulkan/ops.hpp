// Internal: Vulkan implementations of vdbloc operations (one function per shader family).
#pragma once
#include <cstddef>

#include "vdbloc/core/kernels/transform_math.hpp"

namespace vdbloc::vk {

void transformPoints(const float* in_xyzw, float* out_xyzw, std::size_t n, const kern::Rigid3f& T);

}  // namespace vdbloc::vk
