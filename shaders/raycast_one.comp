#version 450
// The refined virtual-LiDAR cast, grids in one storage buffer (shaders/raycast_main.glsl).
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#define VDBLOC_ONE_GRID_BUFFER
#include "raycast_main.glsl"
