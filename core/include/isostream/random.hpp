// random.hpp: counter-based randomness (ALGORITHMS.md §10.5). Every draw is a pure
// function of (seed, stream, index), so results do not depend on the
// standard library, the platform, or the order samples are visited in.
#pragma once
#include <cmath>
#include <cstdint>

namespace isostream {

inline std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

inline std::uint64_t hash3(std::uint64_t seed, std::uint64_t stream, std::uint64_t index) {
  return splitmix64(splitmix64(seed ^ splitmix64(stream)) ^ index);
}

// Uniform in [0, 1) from the top 53 bits.
inline double uniform01(std::uint64_t seed, std::uint64_t stream, std::uint64_t index) {
  return double(hash3(seed, stream, index) >> 11) * 0x1.0p-53;
}

// Standard normal by Box-Muller from two independent uniforms.
inline double gaussian(std::uint64_t seed, std::uint64_t stream, std::uint64_t index) {
  const double u1 = 1.0 - uniform01(seed, stream, 2 * index);  // (0, 1]
  const double u2 = uniform01(seed, stream, 2 * index + 1);
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
}

}  // namespace isostream
