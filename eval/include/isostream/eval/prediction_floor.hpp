// prediction_floor.hpp: how well can any estimate of a missing sample from
// its neighbours do on a given volume? The streaming section's targets are
// only meaningful below that floor.
//
// The oracle: the least-squares linear predictor of a sample from its 32
// neighbours (the 26 of its 3x3x3 block and the 6 at distance 2 on the
// axes, the same reach as the fill's first round) plus a constant, fitted
// on the *complete* volume, so it knows the answers it is asked for; no
// linear rule on that neighbourhood can have a smaller mean squared error
// over the volume. It is also handed the true values of its taps, even of
// taps that dropped out too, so it bounds every linear rule that reads any
// subset of that neighbourhood, estimated or not. Run in place of our fill,
// it shows how much of the remaining loss (crossings, shading) is the
// rule's and how much is the data's: the part of each sample its
// neighbours do not predict (sensor noise, structure finer than the grid).
#pragma once
#include <array>
#include <cstddef>
#include <vector>

#include "isostream/grid.hpp"

namespace isostream::eval {

struct LinearPredictor {
  std::vector<std::array<int, 3>> taps;  // neighbour offsets
  std::vector<double> weights;           // one per tap, then the constant
  std::size_t samples = 0;               // points the fit used
};

// Fits the predictor on the interior points of `complete` whose taps are all
// valid, on a regular subset of at most `max_samples` of them.
LinearPredictor fit_linear_predictor(const Grid& complete, std::size_t max_samples = 200000);

// `fallback` with every sample missing in `dropped` replaced by the
// prediction from its taps' values in `complete` (the oracle's knowledge);
// samples whose taps leave the grid keep `fallback`'s value.
Grid apply_linear_predictor(const LinearPredictor& lp, const Grid& complete, const Grid& dropped, const Grid& fallback);

// The surface oracle: the same least-squares fit, but over only the
// interior samples of `complete` in `surface`, its samples on the surface
// at an isovalue (support_points of sparse.hpp: the endpoints of the edges
// the isosurface crosses). A lost sample changes the crossings only if it is
// one of those, so this predictor, which knows the isovalue and which
// samples they are, bounds any linear rule on the crossings that matter more
// tightly than the volume-wide fit (whose squared error is mostly that of
// flat regions). Its weights are empty when fewer surface samples than
// unknowns (33) have all their taps in the grid; apply_surface_predictor
// then changes nothing.
LinearPredictor fit_surface_predictor(const Grid& complete, const BitMask& surface, std::size_t max_samples = 200000);

// `fallback` with every sample missing in `dropped` that is in `surface`
// replaced by lp's prediction from its taps' true values (the other samples
// keep `fallback`'s value).
Grid apply_surface_predictor(const LinearPredictor& lp, const BitMask& surface, const Grid& complete, const Grid& dropped,
                             const Grid& fallback);

// The present-taps oracle, the fairest of the three where a lost sample's
// neighbours are lost too (a fifth of them at 20 %): each interior sample
// missing in `dropped` gets the least-squares prediction from exactly its
// taps that have data in `dropped` (and a constant), the normal equations
// taken from the complete volume's second moments (the same subset of at
// most max_samples points as fit_linear_predictor). It reads what our fill
// reads, plus the statistics of the complete volume. Samples without a tap
// with data keep `fallback`'s value. One small solve per sample: for
// measurement tools (bench/fill_rules.cpp), not the report.
Grid apply_present_tap_predictor(const Grid& complete, const Grid& dropped, const Grid& fallback,
                                 std::size_t max_samples = 200000);

// RMS of filled - complete over the samples missing in `dropped` that
// `filled` has a value for (data units); NaN when there are none.
double estimate_residual(const Grid& complete, const Grid& dropped, const Grid& filled);

}  // namespace isostream::eval
