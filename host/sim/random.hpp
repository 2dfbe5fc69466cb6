// Deterministic, platform-independent random numbers for the simulator (internal header).
// std:: distributions differ between standard libraries, so the simulator uses its own:
// splitmix64 streams and counter-based hashing (the value for (seed, stream, index) does not depend
// on evaluation order, which keeps TBB-parallel simulation deterministic).
#pragma once

#include <cmath>
#include <cstdint>

namespace vdbloc::sim::detail {

inline std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

/// Hash of (a, b, c) to 64 bits.
inline std::uint64_t hash3(std::uint64_t a, std::uint64_t b, std::uint64_t c) {
  return splitmix64(splitmix64(splitmix64(a) ^ b) ^ c);
}

/// Uniform in [0, 1) from 64 random bits (53-bit mantissa).
inline double toUnit(std::uint64_t bits) { return static_cast<double>(bits >> 11) * (1.0 / 9007199254740992.0); }

/// Sequential generator.
class Rng {
public:
  explicit Rng(std::uint64_t seed) : state_(splitmix64(seed ^ 0x5DEECE66Dull)) {}
  std::uint64_t next() {
    state_ += 0x9E3779B97F4A7C15ull;
    std::uint64_t z = state_;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  double uniform() { return toUnit(next()); }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  int integer(int lo, int hi_inclusive) {
    return lo + static_cast<int>(uniform() * static_cast<double>(hi_inclusive - lo + 1)) % (hi_inclusive - lo + 1);
  }
  bool chance(double p) { return uniform() < p; }
  double gaussian() {
    const double u1 = 1.0 - uniform(), u2 = uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
  }

private:
  std::uint64_t state_;
};

/// Counter-based: standard normal for (key, index).
inline double gaussianAt(std::uint64_t key, std::uint64_t index) {
  const std::uint64_t h1 = hash3(key, index, 1), h2 = hash3(key, index, 2);
  const double u1 = 1.0 - toUnit(h1), u2 = toUnit(h2);
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
}
/// Counter-based: uniform [0,1) for (key, index).
inline double uniformAt(std::uint64_t key, std::uint64_t index) { return toUnit(hash3(key, index, 3)); }

}  // namespace vdbloc::sim::detail
