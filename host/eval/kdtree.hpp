// The kd-tree moved to core/kdtree.hpp (nanoflann-based, shared by every module).
#pragma once
#include "core/kdtree.hpp"
