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

/// Unrolls the next loop in device code (short per-axis loops: their arrays then stay in registers
/// instead of the stack); nothing on the host.
#if defined(__CUDA_ARCH__)
#define VDBLOC_UNROLL _Pragma("unroll")
#else
#define VDBLOC_UNROLL
#endif
