// Internal: CUDA state of the AMCL measurement batch (kernels/twod_amcl.cu, VDBLOC_WITH_CUDA only).
#pragma once
#include <cstddef>
#include <cstdint>
#include <memory>

#include "vdbloc/twod/kernels/amcl_math.hpp"

namespace vdbloc::cuda {

/// The map of one Amcl on the device (cells and likelihood-field table, uploaded at construction)
/// with its own stream and grow-only buffers for the per-scan inputs: one object per filter, so
/// its device copy of the map is the filter's for its whole life (no cache keyed by host
/// addresses). Not thread-safe: the owner serialises calls. Throws std::runtime_error on CUDA errors.
class AmclDevice {
public:
  /// `g` points to host memory of `ncells` cells and table entries.
  AmclDevice(const twod::kern::GridView& g, std::size_t ncells);
  ~AmclDevice();
  AmclDevice(const AmclDevice&) = delete;
  AmclDevice& operator=(const AmclDevice&) = delete;

  /// Log-likelihood of every pose (x, y, theta triples, host memory) for one scan. model 0:
  /// likelihood field (a = ex, b = ey), 1: beam model (a = range, b = angle, is_max).
  void logLikelihoods(const twod::kern::BeamParams& p, int model, const float* poses3, std::size_t n, const float* a,
                      const float* b, const std::uint8_t* is_max, int nbeams, float* out);

private:
  struct State;
  std::unique_ptr<State> s_;
};

}  // namespace vdbloc::cuda
