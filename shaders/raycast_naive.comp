#version 450
// The naive baseline, grids split over up to four storage buffers (shaders/raycast_naive_main.glsl).
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#include "raycast_naive_main.glsl"
