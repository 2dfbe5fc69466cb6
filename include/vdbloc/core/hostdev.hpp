/// @file hostdev.hpp
/// @brief VDBLOC_HOSTDEV marks per-element math shared verbatim by the CPU and CUDA paths.
#pragma once

#if defined(__CUDACC__)
#define VDBLOC_HOSTDEV __host__ __device__
#define VDBLOC_INLINE __forceinline__
#else
#define VDBLOC_HOSTDEV
#define VDBLOC_INLINE inline
#endif
