// sample_history.hpp: what a missing sample keeps of its own past, in 32
// bits, for space-time estimation (missing.hpp, docs/ALGORITHMS.md §8.1).
//
// A missing sample with a history is estimated as its round-1 kriging
// estimate from the data around it plus a residual d. When a measured
// sample drops out, d is set so that the estimate is its last measured
// value; each later frame that covers it while it is missing re-bases d so
// that the estimate moves by the kriging-weighted change of the data taps
// around it (LiveSurface, server/src/sample_histories.cpp). On a field that
// holds still that is its last value (to the packing's precision); on a
// moving one the neighbours carry the motion. The age counts the frames that
// covered the sample while it was missing; past a bound (history_frames) the
// history is dropped, leaving the spatial estimate.
//
// Packing: the residual as an IEEE float whose 8 low mantissa bits are cut
// (toward zero; 15 mantissa bits remain, a relative error below 2^-15 of the
// residual), and the age in those 8 bits, saturating at 255. kNoHistory (a
// NaN pattern no finite residual has) marks a sample without one.
#pragma once
#include <algorithm>
#include <bit>
#include <cstdint>
#include <limits>

namespace isostream {

inline constexpr std::uint32_t kNoHistory = 0xFFFFFFFFu;
inline constexpr unsigned kMaxHistoryAge = 255;

inline bool has_history(std::uint32_t h) { return h != kNoHistory; }

// Packs a residual (any double; clamped to the finite floats, NaN counts as 0)
// with an age (saturating at kMaxHistoryAge).
inline std::uint32_t pack_history(double residual, unsigned age) {
  if (!(residual == residual)) residual = 0;
  const double lim = double(std::numeric_limits<float>::max());
  const float r = float(std::clamp(residual, -lim, lim));
  return (std::bit_cast<std::uint32_t>(r) & 0xFFFFFF00u) | std::min(age, kMaxHistoryAge);
}

// The residual a history adds to the spatial estimate; 0 without history.
inline float history_residual(std::uint32_t h) {
  return has_history(h) ? std::bit_cast<float>(h & 0xFFFFFF00u) : 0.0f;
}

inline unsigned history_age(std::uint32_t h) { return has_history(h) ? (h & 0xFFu) : 0; }

// The same residual, one frame older (saturating).
inline std::uint32_t aged_history(std::uint32_t h) {
  return has_history(h) && (h & 0xFFu) < kMaxHistoryAge ? h + 1 : h;
}

}  // namespace isostream
