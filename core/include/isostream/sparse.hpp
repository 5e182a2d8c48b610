// sparse.hpp: sparse conversion (ALGORITHMS.md §3) and the dropout / noise models of
// ALGORITHMS.md §10.5. All randomness is counter-based (random.hpp).
#pragma once
#include <cstdint>
#include <limits>

#include "isostream/grid.hpp"

namespace isostream {

// The grid and the classes an estimator sees after a conversion.
struct SparseGrid {
  Grid grid;        // removed samples: valid = 0, value = marker
  Classes classes;  // class of every sample, recorded at conversion time
};

// valid(p) = 1 iff p is an endpoint of an intersected edge for `iso`
// (§3). Removed samples get `marker` (NaN by default so stray reads are loud).
SparseGrid sparse_convert(const Grid& full, float iso, float marker = std::numeric_limits<float>::quiet_NaN());

// True where p is an endpoint of an intersected edge (the support set).
BitMask support_points(const Grid& full, const Classes& cls);

// Derives the class of every removed sample of a sparse grid from its valid
// neighbours (the §3 proof: a removed point shares its class with all six
// neighbours). Used to test that the recorded classes are redundant.
Classes derive_classes(const Grid& sparse, float iso);

// D1: drop each non-support sample with probability p; classes stay known.
SparseGrid dropout_d1(const Grid& full, float iso, double p, std::uint64_t seed);
// D2: drop any sample with probability p (sensor failures); its class is lost.
Grid dropout_d2(const Grid& full, double p, std::uint64_t seed);
// Additive Gaussian noise with sigma = fraction * (max - min) of valid values.
Grid add_noise(const Grid& full, double fraction, std::uint64_t seed);

}  // namespace isostream
