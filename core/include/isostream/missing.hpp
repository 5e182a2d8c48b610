// missing.hpp: estimating missing samples so that a dropout is neither a hole
// in the surface nor a silent guess.
//
// Every sample has a state: measured (a sensor said so), held (its last
// measurement, kept for a while after it dropped out; daemon only), estimated
// (computed here from its neighbours and, in the daemon, its own history:
// sample_history.hpp), or missing (none of these: its cells are holes). Estimated and held samples take part in Marching Cubes and in
// the estimators but never count as data: vertices whose edge has such an
// endpoint are flagged (Mesh::flags).
//
// The rule (fill_missing): an outward, synchronous fill over at most
// `radius` rounds. In round r a sample with no value yet, with a 6-neighbour
// that got a value before round r, gets a value from the values set before
// round r only: the universal-kriging estimate (kriging.hpp) from those of
// its 32 taps (3x3x3 block, and distance 2 on the axes) that have one.
// It is exact on linear fields wherever the sample lies in the affine span
// of its taps (always, unless they all lie in one plane or line). Rounds
// read only values from earlier rounds, so the result does not depend on the
// visiting order, and the value at p depends only on data within Chebyshev
// distance 2 * radius of p (estimate_reach). That is what lets the daemon
// re-estimate a box exactly as a whole-grid pass would. docs/ALGORITHMS.md
// ("Missing samples") gives the measurements behind the rule.
#pragma once
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "isostream/bitmask.hpp"
#include "isostream/grid.hpp"
#include "isostream/kriging.hpp"

namespace isostream {

enum class MissingPolicy {
  Hole,      // a missing sample stays missing: its cells are holes (the paper's setting)
  Hold,      // daemon: keep the last measured value for --hold-ms, then estimate
  Estimate,  // estimate from neighbours within the radius (default)
};
std::string_view missing_policy_name(MissingPolicy p);
std::optional<MissingPolicy> parse_missing_policy(std::string_view name);
std::vector<std::string> missing_policy_names();

inline constexpr int kDefaultEstimateRadius = 2;
inline constexpr int kMaxEstimateRadius = 8;

// How far (Chebyshev, in samples) a change to `data` can move estimates:
// `radius` rounds, each reading up to 2 samples away (the kriging taps).
inline int estimate_reach(int radius) { return 2 * radius; }

// Recomputes `filled` for the points of `box`: where `data` is valid, its
// value; else the estimate if the fill reaches the point within `radius`
// rounds (estimated bit set); else invalid (NaN). Reads `data` within
// box + estimate_reach(radius). Every valid sample of `data` must be finite
// (LiveSurface's grid is; the whole-grid overload below makes the others
// missing first): values are read only where an estimate uses them.
// `model` is KrigingModel(data.spacing), built once by the caller (it
// inverts a 36 x 36 system). `filled` and `estimated`
// have the shape of `data`. Returns how many points of `box` changed value or
// validity in `filled`, and appends their linear indices to `changed_points`
// if given.
//
// `source`, if given, is where `data` changed since `filled` and `estimated`
// were last exact: then only the estimates of `box` that can depend on it
// (round r: within 2r of it) are recomputed, the rest kept — the same result
// as recomputing all of `box`, for less work (the daemon's frames).
//
// `estimated_change`, if given, gets how many more samples carry the
// estimated bit than before the call (negative for fewer).
//
// `history`, if given, has one packed history per sample of `data`
// (sample_history.hpp): a round-1 estimate (from data taps) at a point with
// one is the kriging estimate plus its residual (space-time estimation);
// later rounds, whose taps are estimates, and kNoHistory add nothing.
// It is part of the state the result depends on: a point whose history
// changed must be inside `source`.
std::size_t fill_missing(const Grid& data, const PointBox& box, int radius, const KrigingModel& model, Grid& filled,
                         BitMask& estimated, std::vector<std::size_t>* changed_points = nullptr,
                         const PointBox* source = nullptr, std::ptrdiff_t* estimated_change = nullptr,
                         const std::uint32_t* history = nullptr);

// The whole grid: a copy of `data` with missing samples estimated. A valid
// sample that is not finite counts as missing (and is estimated). Filled in
// slabs of z layers on up to `threads` threads; the result does not depend
// on the thread count.
Grid fill_missing(const Grid& data, int radius, BitMask* estimated = nullptr, int threads = 1,
                  const std::uint32_t* history = nullptr);

}  // namespace isostream
