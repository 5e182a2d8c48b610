// Missing-sample estimation (core/missing.hpp, core/kriging.hpp): the
// kriging weights against a from-scratch solve, the rule on hand-made grids,
// exactness on linear fields, how far the fill reaches, that a box
// re-estimated on its own equals a whole-grid pass, and that `auto` normals
// are always defined and exact where they should be.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <limits>
#include <optional>
#include <string>

#include "isostream/fields.hpp"
#include "isostream/kriging.hpp"
#include "isostream/missing.hpp"
#include "isostream/random.hpp"
#include "isostream/sparse.hpp"
#include "isostream/surface.hpp"

namespace isostream {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

Grid grid_of(Index3 dims, auto&& f) {
  Grid g = make_grid(dims);
  for (std::size_t p = 0; p < g.size(); ++p) {
    const Index3 c = g.coords(p);
    g.values[p] = float(f(c[0], c[1], c[2]));
  }
  return g;
}

void drop(Grid& g, std::size_t p) {
  g.valid.set(p, false);
  g.values[p] = kNaN;
}

// An independent reference for the rule: the universal-kriging system of the
// present taps built from its definition (kriging.hpp) and solved by plain
// elimination; false when it is singular with the full linear drift.
bool reference_weights(std::uint32_t present, const std::array<double, 3>& spacing,
                       std::array<double, kKrigingTaps>& w) {
  const auto& taps = kriging_taps();
  std::vector<int> S;
  for (int q = 0; q < kKrigingTaps; ++q)
    if ((present >> q) & 1u) S.push_back(q);
  const int ns = int(S.size()), n = ns + 4;
  std::vector<double> A(std::size_t(n) * n, 0), b(std::size_t(n), 0);
  for (int i = 0; i < ns; ++i) {
    const auto& ti = taps[std::size_t(S[std::size_t(i)])];
    for (int j = 0; j < ns; ++j) {
      const auto& tj = taps[std::size_t(S[std::size_t(j)])];
      double h2 = 0;
      for (int a = 0; a < 3; ++a) h2 += std::pow((ti[a] - tj[a]) * spacing[a], 2);
      A[std::size_t(i * n + j)] = std::pow(h2, kVariogramExponent / 2);
    }
    for (int k = 0; k < 4; ++k) {
      const double f = k == 0 ? 1.0 : ti[std::size_t(k - 1)];
      A[std::size_t(i * n + ns + k)] = A[std::size_t((ns + k) * n + i)] = f;
    }
    double h2 = 0;
    for (int a = 0; a < 3; ++a) h2 += std::pow(ti[a] * spacing[a], 2);
    b[std::size_t(i)] = std::pow(h2, kVariogramExponent / 2);
  }
  b[std::size_t(ns)] = 1;
  for (int c = 0; c < n; ++c) {
    int piv = c;
    for (int r = c + 1; r < n; ++r)
      if (std::abs(A[std::size_t(r * n + c)]) > std::abs(A[std::size_t(piv * n + c)])) piv = r;
    if (std::abs(A[std::size_t(piv * n + c)]) < 1e-9) return false;
    for (int k = 0; k < n; ++k) std::swap(A[std::size_t(c * n + k)], A[std::size_t(piv * n + k)]);
    std::swap(b[std::size_t(c)], b[std::size_t(piv)]);
    for (int r = 0; r < n; ++r) {
      if (r == c) continue;
      const double f = A[std::size_t(r * n + c)] / A[std::size_t(c * n + c)];
      for (int k = 0; k < n; ++k) A[std::size_t(r * n + k)] -= f * A[std::size_t(c * n + k)];
      b[std::size_t(r)] -= f * b[std::size_t(c)];
    }
  }
  w.fill(0);
  for (int i = 0; i < ns; ++i) w[std::size_t(S[std::size_t(i)])] = b[std::size_t(i)] / A[std::size_t(i * n + i)];
  return true;
}

// A random set of present taps: each present with a probability drawn from
// [min_keep, 1] for this k; k = 0 gives all of them.
std::uint32_t random_mask(std::uint64_t seed, std::uint64_t k, double min_keep) {
  if (k == 0) return 0xFFFFFFFFu;
  const double keep = min_keep + (1 - min_keep) * uniform01(seed, 0, k);
  std::uint32_t present = 0;
  for (int q = 0; q < kKrigingTaps; ++q)
    if (uniform01(seed, std::uint64_t(q + 1), k) < keep) present |= 1u << q;
  return present;
}

TEST(Kriging, WeightsAreTheSolutionOfThePresentTapsSystemForEveryMask) {
  // The model's fast path (a Schur complement of the full system's inverse)
  // against the system built and solved from scratch, on random masks from
  // nearly full to sparse, isotropic and anisotropic spacing.
  int compared = 0;
  for (const std::array<double, 3>& spacing : {std::array<double, 3>{1, 1, 1}, std::array<double, 3>{0.5, 1, 2.5}}) {
    const KrigingModel model(spacing);
    for (std::uint64_t k = 0; k < 1500; ++k) {
      const std::uint32_t present = random_mask(21, k, 0.3);
      std::array<double, kKrigingTaps> got{}, want{};
      if (!reference_weights(present, spacing, want)) continue;  // degenerate: the next test
      ASSERT_TRUE(model.weights(present, got));
      double sum = 0;
      for (int q = 0; q < kKrigingTaps; ++q) {
        ASSERT_NEAR(got[std::size_t(q)], want[std::size_t(q)], 1e-7) << "mask " << present << " tap " << q;
        if (!((present >> q) & 1u)) {
          ASSERT_EQ(got[std::size_t(q)], 0.0);
        }
        sum += got[std::size_t(q)];
      }
      EXPECT_NEAR(sum, 1.0, 1e-9);
      ++compared;
    }
  }
  EXPECT_GT(compared, 2500);
}

TEST(Kriging, AnEstimateAppliesTheWeightsAndIgnoresTheAbsentTaps) {
  // estimate() does not form the weights (it applies the Schur complement
  // directly, or a kept weight vector when at most two taps are absent); on
  // random masks, from full to a single tap, and random values, it must give
  // what the weights give, whatever the absent taps' entries hold.
  for (const std::array<double, 3>& spacing : {std::array<double, 3>{1, 1, 1}, std::array<double, 3>{0.5, 1, 2.5}}) {
    const KrigingModel model(spacing);
    for (std::uint64_t k = 0; k < 1500; ++k) {
      std::uint32_t present = random_mask(22, k, 0.02);
      if (present == 0) present = 1u << (k % 32);
      double values[kKrigingTaps], garbage[kKrigingTaps];
      double lo = INFINITY, hi = -INFINITY;
      for (int q = 0; q < kKrigingTaps; ++q) {
        values[q] = 100 * uniform01(22, std::uint64_t(40 + q), k) - 50;
        const bool has = (present >> q) & 1u;
        garbage[q] = has ? values[q] : (q % 2 ? std::numeric_limits<double>::quiet_NaN() : 1e300);
        if (has) lo = std::min(lo, values[q]), hi = std::max(hi, values[q]);
      }
      std::array<double, kKrigingTaps> w{};
      ASSERT_TRUE(model.weights(present, w));
      double want = 0;
      for (int q = 0; q < kKrigingTaps; ++q)
        if ((present >> q) & 1u) want += w[std::size_t(q)] * values[q];
      want = std::clamp(want, lo - (hi - lo), hi + (hi - lo));
      double got = 0, got_garbage = 0;
      ASSERT_TRUE(model.estimate(present, values, got));
      ASSERT_TRUE(model.estimate(present, garbage, got_garbage));
      EXPECT_NEAR(got, want, 1e-9 * 50) << "mask " << present;
      EXPECT_EQ(got, got_garbage) << "mask " << present;
    }
  }
}

TEST(Kriging, SymmetricTapsGetSymmetricWeightsAndSpacingWeighsTheNearAxes) {
  std::array<double, kKrigingTaps> w{};
  const auto& taps = kriging_taps();
  auto weight_of = [&](std::array<int, 3> o) {
    for (int q = 0; q < kKrigingTaps; ++q)
      if (taps[std::size_t(q)] == o) return w[std::size_t(q)];
    ADD_FAILURE();
    return 0.0;
  };
  ASSERT_TRUE(KrigingModel({1, 1, 1}).weights(0xFFFFFFFFu, w));
  EXPECT_NEAR(weight_of({1, 0, 0}), weight_of({-1, 0, 0}), 1e-12);
  EXPECT_NEAR(weight_of({1, 0, 0}), weight_of({0, 0, 1}), 1e-12);
  EXPECT_NEAR(weight_of({1, 1, 0}), weight_of({0, -1, -1}), 1e-12);
  EXPECT_GT(weight_of({1, 0, 0}), weight_of({1, 1, 0}));  // nearer taps count more
  // Samples 3x farther apart along z: the z neighbours count less.
  ASSERT_TRUE(KrigingModel({1, 1, 3}).weights(0xFFFFFFFFu, w));
  EXPECT_GT(weight_of({1, 0, 0}), 2 * weight_of({0, 0, 1}));
}

TEST(Kriging, AnySpacingAFileCanDeclareGivesARegularSystem) {
  // Spacing comes from volume headers: degenerate or extreme values must
  // neither throw nor give weights that do not reproduce a constant.
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  for (const std::array<double, 3>& sp : {std::array<double, 3>{1e-30, 1, 1}, std::array<double, 3>{1, 1, 1e30},
                                          std::array<double, 3>{0, nan, -1}, std::array<double, 3>{inf, 1, 1e-300}}) {
    std::optional<KrigingModel> model;
    ASSERT_NO_THROW(model.emplace(sp));
    for (std::uint32_t present : {0xFFFFFFFFu, 0x0000FFFFu, 0x00000001u}) {
      std::array<double, kKrigingTaps> w{};
      ASSERT_TRUE(model->weights(present, w));
      double sum = 0;
      for (double x : w) {
        ASSERT_TRUE(std::isfinite(x));
        sum += x;
      }
      EXPECT_NEAR(sum, 1, 1e-6);
    }
  }
}

TEST(Kriging, TapsInOnePlaneOrLineStillGiveAnUnbiasedEstimate) {
  // Only the taps of the plane z = 0 (a sample between two missing layers),
  // and only the +x line: the drift keeps the axes the taps determine, so
  // the weights sum to 1, reproduce the in-plane (in-line) linear terms, and
  // a lone tap gives its own value.
  const KrigingModel model({1, 1, 1});
  const auto& taps = kriging_taps();
  std::uint32_t plane = 0, line = 0;
  for (int q = 0; q < kKrigingTaps; ++q) {
    if (taps[std::size_t(q)][2] == 0) plane |= 1u << q;
    if (taps[std::size_t(q)][1] == 0 && taps[std::size_t(q)][2] == 0 && taps[std::size_t(q)][0] > 0) line |= 1u << q;
  }
  for (std::uint32_t present : {plane, line}) {
    std::array<double, kKrigingTaps> w{};
    ASSERT_TRUE(model.weights(present, w));
    double sum = 0, mx = 0, my = 0;
    for (int q = 0; q < kKrigingTaps; ++q) {
      sum += w[std::size_t(q)];
      mx += w[std::size_t(q)] * taps[std::size_t(q)][0];
      my += w[std::size_t(q)] * taps[std::size_t(q)][1];
      if (!((present >> q) & 1u)) {
        EXPECT_EQ(w[std::size_t(q)], 0.0);
      }
    }
    EXPECT_NEAR(sum, 1, 1e-9);
    EXPECT_NEAR(mx, 0, 1e-9);
    EXPECT_NEAR(my, 0, 1e-9);
  }
  // Values: f = 3 + 2x on the +x line is extrapolated to f(0) = 3.
  double values[kKrigingTaps] = {};
  for (int q = 0; q < kKrigingTaps; ++q) values[q] = 3 + 2 * taps[std::size_t(q)][0];
  double v = 0;
  ASSERT_TRUE(model.estimate(line, values, v));
  EXPECT_NEAR(v, 3, 1e-9);
  EXPECT_FALSE(model.estimate(0, values, v));
  Grid n = grid_of({2, 1, 1}, [](int x, int, int) { return 5.0 + x; });
  drop(n, 0);
  EXPECT_FLOAT_EQ(fill_missing(n, 1).values[0], 6.0f);
}

TEST(FillMissing, AnEstimateIsTheKrigingOfTheTapsThatHaveValues) {
  // A hand-made grid: one sample and some of its taps missing. The fill's
  // value is the reference system's weights applied to the taps with values.
  Grid g = grid_of({7, 7, 7}, [](int x, int y, int z) { return std::sin(0.7 * x) + 0.3 * y * y - 0.2 * x * z; });
  g.spacing = {1, 1, 1.5};
  const Index3 c{3, 3, 3};
  const auto& taps = kriging_taps();
  std::uint32_t present = 0xFFFFFFFFu;
  for (int q : {0, 4, 13, 29}) {  // corner, face, edge and an axis tap at distance 2
    const auto& o = taps[std::size_t(q)];
    drop(g, g.index(c[0] + o[0], c[1] + o[1], c[2] + o[2]));
    present &= ~(1u << q);
  }
  drop(g, g.index(c[0], c[1], c[2]));
  std::array<double, kKrigingTaps> w{};
  ASSERT_TRUE(reference_weights(present, g.spacing, w));
  double want = 0;
  for (int q = 0; q < kKrigingTaps; ++q)
    if ((present >> q) & 1u) {
      const auto& o = taps[std::size_t(q)];
      want += w[std::size_t(q)] * g.values[g.index(c[0] + o[0], c[1] + o[1], c[2] + o[2])];
    }
  BitMask est;
  const Grid f = fill_missing(g, 1, &est);
  EXPECT_TRUE(est.get(g.index(c[0], c[1], c[2])));
  EXPECT_NEAR(f.values[g.index(c[0], c[1], c[2])], want, 1e-5 * (1 + std::abs(want)));
  EXPECT_EQ(est.count(), 5u);
}

TEST(FillMissing, EstimatesStayFiniteForAnyFiniteData) {
  // A volume read offline may hold any finite float (the daemon caps frame
  // samples at 1e30): alternating +-3e38 takes the kriging sum out of float
  // range, which must not become an infinity.
  Grid g = grid_of({6, 6, 6}, [](int x, int y, int z) { return ((x + y + z) % 2 ? 3e38 : -3e38) * (x == 5 ? 1 : 0.9); });
  for (std::size_t p : {g.index(2, 2, 2), g.index(0, 3, 3), g.index(5, 5, 5), g.index(3, 3, 0)}) drop(g, p);
  BitMask est;
  const Grid f = fill_missing(g, 2, &est);
  EXPECT_EQ(est.count(), 4u);
  for (std::size_t p = 0; p < f.size(); ++p) ASSERT_TRUE(std::isfinite(f.values[p])) << p;
}

TEST(FillMissing, SmoothFieldsAreEstimatedFarBetterThanByTheMeanOfTheNeighbours) {
  // What the rule is for: on a smooth field with 5 % and 20 % dropouts, the
  // estimates' RMS error against the true values is a fraction of that of
  // the plain mean of the 6-neighbours with values.
  const Grid complete = sample_field(Field::SixPeaks, 48);
  for (double p : {0.05, 0.2}) {
    const Grid data = dropout_d2(complete, p, 3);
    const Grid f = fill_missing(data, 1);
    double ours = 0, mean6 = 0;
    std::size_t n = 0;
    for (std::size_t q = 0; q < data.size(); ++q) {
      if (data.valid.get(q) || !f.valid.get(q)) continue;
      const Index3 c = data.coords(q);
      double s = 0;
      int k = 0;
      for (int a = 0; a < 3; ++a)
        for (int off : {-1, 1}) {
          Index3 d = c;
          d[a] += off;
          if (d[a] < 0 || d[a] >= data.dims[a]) continue;
          const std::size_t r = data.index(d[0], d[1], d[2]);
          if (data.valid.get(r)) s += data.values[r], ++k;
        }
      ASSERT_GT(k, 0);
      ours += std::pow(f.values[q] - complete.values[q], 2);
      mean6 += std::pow(s / k - complete.values[q], 2);
      ++n;
    }
    ASSERT_GT(n, 1000u);
    EXPECT_LT(std::sqrt(ours / double(n)), 0.1 * std::sqrt(mean6 / double(n))) << "p " << p;
  }
}

// Samples missing in a pattern: isolated samples, pairs, and samples on the
// volume's faces (whose taps are one-sided).
Grid drop_pattern(Grid g) {
  for (std::size_t p = 0; p < g.size(); ++p) {
    const Index3 c = g.coords(p);
    const bool isolated = c[0] % 3 == 1 && c[1] % 3 == 1 && c[2] % 3 == 1;
    const bool pair = c[0] % 5 == 2 && c[1] % 4 == 0 && (c[2] % 6 == 3 || c[2] % 6 == 4);
    const bool face = c[0] == 0 && c[1] % 4 == 2;
    if (isolated || pair || face) drop(g, p);
  }
  return g;
}

TEST(FillMissing, ExactOnLinearFields) {
  auto lin = [](int x, int y, int z) { return 2.0 * x - 3.0 * y + 0.5 * z + 7; };
  const Grid g = drop_pattern(grid_of({14, 12, 10}, lin));
  BitMask est;
  const Grid f = fill_missing(g, 2, &est);
  std::size_t checked = 0;
  for (std::size_t q = 0; q < g.size(); ++q) {
    if (!est.get(q)) continue;
    const Index3 c = g.coords(q);
    EXPECT_NEAR(f.values[q], lin(c[0], c[1], c[2]), 1e-4) << "at " << c[0] << "," << c[1] << "," << c[2];
    ++checked;
  }
  EXPECT_EQ(checked, g.size() - g.valid.count());  // every one was estimated
}

TEST(FillMissing, FillsWithinTheRadiusAndLeavesTheRestMissing) {
  // A cube of 9^3 missing samples: after R rounds exactly the samples within
  // L1 distance R (6-neighbour steps) of the data have values.
  Grid g = grid_of({15, 15, 15}, [](int x, int y, int z) { return double(x + y + z); });
  for (int z = 3; z < 12; ++z)
    for (int y = 3; y < 12; ++y)
      for (int x = 3; x < 12; ++x) drop(g, g.index(x, y, z));
  for (int radius : {0, 1, 2, 3}) {
    BitMask est;
    const Grid f = fill_missing(g, radius, &est);
    for (int z = 3; z < 12; ++z)
      for (int y = 3; y < 12; ++y)
        for (int x = 3; x < 12; ++x) {
          // L1 distance to the nearest data sample outside the cube: the
          // distance to the nearest face, +1.
          const int d = 1 + std::min({x - 3, 11 - x, y - 3, 11 - y, z - 3, 11 - z});
          const std::size_t p = g.index(x, y, z);
          EXPECT_EQ(f.valid.get(p), d <= radius) << radius << " at " << x << "," << y << "," << z;
          EXPECT_EQ(est.get(p), d <= radius);
        }
  }
}

TEST(FillMissing, AValidSampleThatIsNotFiniteCountsAsMissing) {
  // A file may mark a NaN or an infinity as present. The fill takes it for
  // a missing sample: estimated like one, and the grid gives the same
  // result as the one where it is marked missing. Rows longer than 64
  // samples put some of them on either side of a word of validity bits.
  Grid marked = dropout_d2(grid_of({150, 24, 20}, [](int x, int y, int z) { return std::cos(0.1 * x) * y + 0.3 * z; }), 0.05, 3);
  Grid unmarked = marked;
  const float inf = std::numeric_limits<float>::infinity();
  std::size_t bad = 0;
  for (int z = 2; z < 20; z += 5)
    for (int y = 1; y < 24; y += 4)
      for (int x : {0, 62, 63, 64, 65, 127, 128, 149}) {
        const std::size_t p = marked.index(x, y, z);
        unmarked.values[p] = (x % 2) ? kNaN : -inf;
        unmarked.valid.set(p, true);
        drop(marked, p);
        ++bad;
      }
  BitMask est_marked, est_unmarked;
  const Grid a = fill_missing(marked, 2, &est_marked), b = fill_missing(unmarked, 2, &est_unmarked);
  ASSERT_TRUE(a.valid == b.valid);
  ASSERT_TRUE(est_marked == est_unmarked);
  for (std::size_t p = 0; p < a.size(); ++p)
    if (a.valid.get(p)) {
      ASSERT_EQ(a.values[p], b.values[p]) << p;
    }
  EXPECT_GE(est_unmarked.count(), bad);
}

TEST(FillMissing, ABoxReestimatedAloneEqualsAWholeGridPass) {
  // Two shapes: a cube, and one whose rows span three words of validity
  // bits (a frame's window there is longer than 64 samples).
  for (const Index3 dims : {Index3{30, 30, 30}, Index3{140, 11, 9}}) {
    Grid data = dropout_d2(sample_field(Field::SixPeaks, 30), 0.3, 5);
    if (dims[0] != 30) {
      data = grid_of(dims, [](int x, int y, int z) { return std::sin(0.15 * x) + 0.2 * y - 0.1 * z * z; });
      data = dropout_d2(data, 0.3, 6);
    }
    const int radius = 2, reach = estimate_reach(radius);
    BitMask est;
    Grid filled = fill_missing(data, radius, &est);
    for (std::uint64_t k = 0; k < 24; ++k) {
      // Change the data of a small box (a sample up to 4^3 samples), then
      // re-estimate only the box they can reach.
      Index3 c, size;
      for (int a = 0; a < 3; ++a) {
        size[a] = 1 + int(uniform01(9, std::uint64_t(10 + a), k) * (k % 3 ? 4 : 1));
        c[a] = int(uniform01(9, std::uint64_t(a), k) * (data.dims[a] - size[a] + 1));
      }
      for (int z = c[2]; z < c[2] + size[2]; ++z)
        for (int y = c[1]; y < c[1] + size[1]; ++y)
          for (int x = c[0]; x < c[0] + size[0]; ++x) {
            const std::size_t p = data.index(x, y, z);
            const double u = uniform01(9, 5, k * 1000 + p);
            if (u < 0.4) drop(data, p);
            else {
              data.values[p] = float(u);
              data.valid.set(p, true);
            }
          }
      PointBox box;
      for (int a = 0; a < 3; ++a) {
        box.lo[a] = std::max(0, c[a] - reach);
        box.size[a] = std::min(data.dims[a], c[a] + size[a] + reach) - box.lo[a];
      }
      // Half the steps say where the data changed (then only the estimates
      // that can depend on it are recomputed); the result must be the same,
      // and the points reported changed exactly those whose value or
      // validity changed.
      const PointBox source{c, size};
      // A box that holds only part of the source (or none of it): with and
      // without the source it must give the same result.
      {
        PointBox part = box;
        part.lo[0] = c[0] + int(k % 4) - 1;
        part.size[0] = std::max(1, box.lo[0] + box.size[0] - part.lo[0]);
        Grid a = filled, b = filled;
        BitMask ea = est, eb = est;
        std::vector<std::size_t> ca, cb;
        const KrigingModel model(data.spacing);
        fill_missing(data, part, radius, model, a, ea, &ca, &source);
        fill_missing(data, part, radius, model, b, eb, &cb, nullptr);
        ASSERT_TRUE(a.valid == b.valid && ea == eb) << "step " << k;
        for (std::size_t q = 0; q < data.size(); ++q)
          if (a.valid.get(q)) {
            ASSERT_EQ(a.values[q], b.values[q]) << "step " << k << " sample " << q;
          }
        std::sort(ca.begin(), ca.end());
        std::sort(cb.begin(), cb.end());
        EXPECT_EQ(ca, cb) << "step " << k;
      }
      const Grid before = filled;
      const std::size_t estimated_before = est.count();
      std::vector<std::size_t> changed;
      std::ptrdiff_t more_estimated = 0;
      fill_missing(data, box, radius, KrigingModel(data.spacing), filled, est, &changed, k % 2 ? &source : nullptr,
                   &more_estimated);
      EXPECT_EQ(std::ptrdiff_t(est.count()) - std::ptrdiff_t(estimated_before), more_estimated) << "step " << k;
      BitMask est_full;
      const Grid full = fill_missing(data, radius, &est_full);
      ASSERT_TRUE(full.valid == filled.valid) << "step " << k;
      ASSERT_TRUE(est_full == est) << "step " << k;
      std::vector<std::size_t> want;
      for (std::size_t q = 0; q < data.size(); ++q) {
        if (full.valid.get(q)) {
          ASSERT_EQ(full.values[q], filled.values[q]) << "step " << k << " sample " << q;
        }
        if (before.valid.get(q) != filled.valid.get(q) || (filled.valid.get(q) && before.values[q] != filled.values[q]))
          want.push_back(q);
      }
      std::sort(changed.begin(), changed.end());
      EXPECT_EQ(changed, want) << "step " << k;
    }
  }
}

// A frame's re-estimation (fill_missing told the source) takes a path of its
// own when every point without data near the source has data beside it:
// estimates straight from the grid, no window. It must give what the general
// path gives (the same call without the source) bit for bit: values,
// validity, estimated bits, the changed points, and the estimated count's
// change. Frames as the daemon's (12^3 boxes, re-estimated
// within the reach), at the grid's faces too, at dropout rates where that
// path is taken nearly always (5 %) and about half the time (25 %).
TEST(FillMissing, AFramesFastPathEqualsTheGeneralPath) {
  for (const double rate : {0.05, 0.25}) {
    const Index3 dims{40, 36, 33};
    Grid data = dropout_d2(grid_of(dims, [](int x, int y, int z) { return std::sin(0.3 * x) * std::cos(0.2 * y) + 0.03 * z * z; }),
                           rate, 21);
    const int radius = 2, reach = estimate_reach(radius);
    const KrigingModel model(data.spacing);
    BitMask est;
    Grid filled = fill_missing(data, radius, &est);
    for (std::uint64_t k = 0; k < 40; ++k) {
      PointBox source;
      for (int a = 0; a < 3; ++a) {
        source.size[a] = 12;
        source.lo[a] = int(uniform01(31, std::uint64_t(a), k) * (dims[a] + 8)) - 8;  // some past a face
      }
      for (int z = std::max(0, source.lo[2]); z < std::min(dims[2], source.lo[2] + 12); ++z)
        for (int y = std::max(0, source.lo[1]); y < std::min(dims[1], source.lo[1] + 12); ++y)
          for (int x = std::max(0, source.lo[0]); x < std::min(dims[0], source.lo[0] + 12); ++x) {
            const std::size_t p = data.index(x, y, z);
            const double u = uniform01(31, 7, k * 100000 + p);
            if (u < rate) drop(data, p);
            else {
              data.values[p] = float(std::sin(0.3 * x) * std::cos(0.2 * y) + 0.03 * z * z + 0.1 * u);
              data.valid.set(p, true);
            }
          }
      PointBox box;
      for (int a = 0; a < 3; ++a) {
        box.lo[a] = source.lo[a] - reach;
        box.size[a] = source.size[a] + 2 * reach;
      }
      Grid a = filled, b = filled;
      BitMask ea = est, eb = est;
      std::vector<std::size_t> ca, cb;
      std::ptrdiff_t da = 0, db = 0;
      const std::size_t na = fill_missing(data, box, radius, model, a, ea, &ca, &source, &da);
      const std::size_t nb = fill_missing(data, box, radius, model, b, eb, &cb, nullptr, &db);
      ASSERT_EQ(na, ca.size());
      ASSERT_EQ(nb, cb.size());
      // Without the source the general path rewrites the box's unchanged
      // estimates too (the same values), in the box's scan order: the
      // changed points are the same set.
      std::sort(ca.begin(), ca.end());
      std::sort(cb.begin(), cb.end());
      ASSERT_EQ(ca, cb) << "rate " << rate << " frame " << k;
      ASSERT_EQ(da, db) << "rate " << rate << " frame " << k;
      ASSERT_TRUE(a.valid == b.valid && ea == eb) << "rate " << rate << " frame " << k;
      for (std::size_t q = 0; q < data.size(); ++q)
        if (a.valid.get(q)) {
          ASSERT_EQ(std::bit_cast<std::uint32_t>(a.values[q]), std::bit_cast<std::uint32_t>(b.values[q]))
              << "rate " << rate << " frame " << k << " sample " << q;
        }
      filled = std::move(a);
      est = std::move(ea);
    }
    BitMask est_full;
    const Grid full = fill_missing(data, radius, &est_full);
    ASSERT_TRUE(full.valid == filled.valid && est_full == est) << "rate " << rate;
  }
}

// The whole-grid fill runs in slabs of z layers, on several threads: the
// result must be that of one box over the whole grid, bit for bit, whatever
// the slab count, the thread count or where the slabs' 64-sample alignment
// puts their boundaries; with dropouts dense enough that chains of rounds 2
// and 3 cross those boundaries.
TEST(FillMissing, TheWholeGridFilledInSlabsOnAnyThreadCountEqualsOneBoxOverIt) {
  // Layers of 128 samples (slabs of 32 layers), 143 (64) and 63 (64, with a
  // last slab of 2 layers).
  for (const Index3 dims : {Index3{16, 8, 75}, Index3{13, 11, 75}, Index3{9, 7, 130}})
    for (const double p : {0.3, 0.6})
      for (const int radius : {1, 2, 3}) {
        const Grid data = dropout_d2(
            grid_of(dims, [](int x, int y, int z) { return std::sin(0.4 * x) * std::cos(0.3 * y) + 0.05 * z + 0.001 * z * z; }),
            p, 11);
        Grid one = data;
        BitMask est_one(data.size(), false);
        fill_missing(data, PointBox{{0, 0, 0}, data.dims}, radius, KrigingModel(data.spacing), one, est_one);
        ASSERT_GT(est_one.count(), 0u);
        for (const int threads : {1, 2, 3}) {
          BitMask est;
          const Grid slabs = fill_missing(data, radius, &est, threads);
          const std::string what = "dims " + std::to_string(dims[0]) + "x" + std::to_string(dims[1]) + "x" +
                                   std::to_string(dims[2]) + " p " + std::to_string(p) + " radius " +
                                   std::to_string(radius) + " threads " + std::to_string(threads);
          ASSERT_TRUE(slabs.valid == one.valid) << what;
          ASSERT_TRUE(est == est_one) << what;
          for (std::size_t q = 0; q < data.size(); ++q)
            if (one.valid.get(q)) {
              ASSERT_EQ(std::bit_cast<std::uint32_t>(slabs.values[q]), std::bit_cast<std::uint32_t>(one.values[q]))
                  << what << " sample " << q;
            }
        }
      }
}

TEST(FillMissing, PolicyNamesRoundTrip) {
  for (const std::string& n : missing_policy_names()) EXPECT_EQ(missing_policy_name(*parse_missing_policy(n)), n);
  EXPECT_FALSE(parse_missing_policy("guess"));
}

TEST(Auto, NeverUndefinedOnRandomGridsWithDropoutsAndTies) {
  // Thousands of small grids of 8-bit-like values (many exact ties with each
  // other and with the isovalue), D2 dropouts, holes or estimates: every
  // vertex gets a normal.
  std::size_t vertices = 0, spline_terms = 0;
  for (std::uint64_t seed = 1; seed <= 1500; ++seed) {
    Grid g = make_grid({6, 5, 5});
    for (std::size_t p = 0; p < g.size(); ++p) g.values[p] = float(int(uniform01(seed, 1, p) * 4));
    g = dropout_d2(g, 0.05 + 0.3 * uniform01(seed, 2, 0), seed);
    for (MissingPolicy policy : {MissingPolicy::Hole, MissingPolicy::Estimate}) {
      SurfaceOptions so;
      so.missing = policy;
      SurfaceStats st;
      const Mesh m = extract_surface(g, 1.0f + (seed % 3 == 0 ? 0.5f : 0.0f), so, &st);
      vertices += m.vertex_count();
      spline_terms += st.normals.spline_terms;
      ASSERT_EQ(st.normals.undefined, 0u) << "seed " << seed << " policy " << missing_policy_name(policy);
    }
  }
  EXPECT_GT(vertices, 10000u);
  // Sparse grids: the spline term is what keeps auto defined.
  for (std::uint64_t seed = 1; seed <= 300; ++seed) {
    const SparseGrid sp = sparse_convert(sample_field(Field::Genus3, 12 + int(seed % 5)), 0);
    const Mesh m = extract(sp.grid, sp.classes, 0);
    NormalOptions o;
    o.method = Estimator::Auto;
    NormalStats st;
    for (auto k : m.keys) estimate_normal(sp.grid, sp.classes, 0, k, o, &st);
    ASSERT_EQ(st.undefined, 0u) << "seed " << seed;
    spline_terms += st.spline_terms;
  }
  EXPECT_GT(spline_terms, 0u);
}

TEST(Auto, EveryEstimatorAndTheEstimatesAreExactOnALinearField) {
  const Vec3 grad{0.8, -0.5, 0.3};
  Grid g = make_grid({16, 14, 12}, {0.5, 0.7, 0.6});
  for (std::size_t p = 0; p < g.size(); ++p) {
    const Index3 c = g.coords(p);
    g.values[p] = float(dot(grad, g.position(c[0], c[1], c[2])));
  }
  const Grid dropped = drop_pattern(g);
  for (Estimator e : kEstimators) {
    SurfaceOptions so;
    so.normals.method = e;
    so.estimate_radius = 3;
    SurfaceStats st;
    const Mesh m = extract_surface(dropped, 1.0f, so, &st);
    ASSERT_GT(m.vertex_count(), 100u);
    EXPECT_GT(st.estimated, 0u);
    std::size_t checked = 0;
    for (std::size_t v = 0; v < m.vertex_count(); ++v) {
      const Vec3 n = to_d(m.normals[v]);
      if (norm(n) == 0) continue;  // central at the volume boundary
      EXPECT_LT(angle_between(n, grad), 1e-4) << estimator_name(e) << " vertex " << v;
      ++checked;
    }
    if (e == Estimator::Central) EXPECT_GT(checked, m.vertex_count() * 7 / 10);  // undefined at the boundary only
    else EXPECT_EQ(checked, m.vertex_count()) << estimator_name(e);
  }
}

TEST(Surface, EstimationKeepsTheSurfaceThatHolesLose) {
  const Grid full = sample_field(Field::SixPeaks, 48);
  const Grid dropped = dropout_d2(full, 0.05, 7);
  SurfaceOptions hole, est;
  hole.missing = MissingPolicy::Hole;
  SurfaceStats sh, se;
  const Mesh mh = extract_surface(dropped, 0, hole, &sh);
  const Mesh me = extract_surface(dropped, 0, est, &se);
  const Mesh mf = extract_surface(full, 0, est);
  EXPECT_LT(mh.triangle_count(), mf.triangle_count() * 8 / 10);  // holes
  EXPECT_GT(sh.extract.hole_cells, 100u);
  EXPECT_EQ(se.extract.hole_cells, 0u);
  EXPECT_NEAR(double(me.triangle_count()), double(mf.triangle_count()), 0.01 * double(mf.triangle_count()));
  std::size_t flagged = 0;
  for (auto f : me.flags) flagged += f & kVertexInferred;
  EXPECT_GT(flagged, 0u);
  EXPECT_LT(flagged, me.vertex_count() / 2);
  EXPECT_TRUE(mf.flags.empty());  // nothing inferred on complete data
}

}  // namespace
}  // namespace isostream
