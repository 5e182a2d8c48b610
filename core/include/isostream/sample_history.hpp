// sample_history.hpp: what a missing sample keeps of its own past, in 32
// bits, for space-time estimation (missing.hpp).
//
// When a measured sample drops out it keeps its residual: its last measured
// value minus the spatial estimate of it from the data around it at that
// moment — the part of its value its neighbours did not predict. While it is
// missing it is estimated as the spatial estimate now plus that residual: its
// own last value, moved by as much as its neighbourhood's prediction moved
// since. On a field that holds still that is its last value (to the packing's
// precision); on a moving one the neighbours carry the motion. The age counts
// the frames that covered the sample while it was missing; past a bound
// (LiveSurface's history_frames) the residual no longer predicts and the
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
