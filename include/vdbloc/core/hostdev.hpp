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

/// One out-of-line copy in device code (a function of grid reads that many call sites would
/// otherwise each inline: the copies grow the kernels' code, and instruction fetches stall the
/// long rays' warps); inline on the host.
#if defined(__CUDA_ARCH__)
#define VDBLOC_DEVICE_NOINLINE __noinline__
#else
#define VDBLOC_DEVICE_NOINLINE inline
#endif
