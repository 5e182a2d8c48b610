// Missing-sample estimation (core/missing.hpp): the rule on hand-made grids,
// exactness on linear fields, how far the fill reaches, that a box
// re-estimated on its own equals a whole-grid pass, and that `auto` normals
// are always defined and exact where they should be.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "isostream/fields.hpp"
#include "isostream/missing.hpp"
#include "isostream/random.hpp"
#include "isostream/sparse.hpp"
#include "isostream/surface.hpp"

namespace iso {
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

TEST(FillMissing, UsesTheBestStencilPerAxisAndFavoursTheTangent) {
  // f = x^2: along x the data changes, along y and z it does not, so the
  // estimate comes from the y/z stencils: exactly x^2.
  Grid g = grid_of({9, 9, 9}, [](int x, int, int) { return double(x * x); });
  const std::size_t p = g.index(4, 4, 4);
  drop(g, p);
  BitMask est;
  Grid f = fill_missing(g, 1, &est);
  EXPECT_TRUE(est.get(p));
  EXPECT_FLOAT_EQ(f.values[p], 16.0f);
  EXPECT_EQ(est.count(), 1u);
  // Only x available, with all four neighbours: the cubic stencil,
  // (-f(-2) + 4 f(-1) + 4 f(+1) - f(+2)) / 6, exact for a cubic.
  Grid h = grid_of({9, 1, 1}, [](int x, int, int) { return 0.1 * x * x * x - x; });
  h.dims = {9, 1, 1};
  drop(h, 4);
  const Grid hf = fill_missing(h, 1);
  EXPECT_NEAR(hf.values[4], 0.1 * 64 - 4, 1e-5);
  // Only the +x side: linear extrapolation 2 f(+1) - f(+2).
  Grid e = grid_of({5, 1, 1}, [](int x, int, int) { return double(x * x); });
  drop(e, 0);
  EXPECT_FLOAT_EQ(fill_missing(e, 1).values[0], 2 * 1.0f - 4.0f);
  // Only a nearest neighbour: its value.
  Grid n = grid_of({2, 1, 1}, [](int x, int, int) { return 5.0 + x; });
  drop(n, 0);
  EXPECT_FLOAT_EQ(fill_missing(n, 1).values[0], 6.0f);
}

// Samples missing in a pattern where each has two values in line on some
// axis (isolated samples, pairs, and samples on the volume's faces).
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

TEST(FillMissing, ExactOnLinearFieldsWhereTwoValuesLieInLine) {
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

TEST(FillMissing, ABoxReestimatedAloneEqualsAWholeGridPass) {
  Grid data = dropout_d2(sample_field(Field::SixPeaks, 30), 0.3, 5);
  const int radius = 2, reach = estimate_reach(radius);
  BitMask est;
  Grid filled = fill_missing(data, radius, &est);
  for (std::uint64_t k = 0; k < 20; ++k) {
    // Change a few data samples, then re-estimate only the box they can reach.
    Index3 c;
    for (int a = 0; a < 3; ++a) c[a] = int(uniform01(9, std::uint64_t(a), k) * data.dims[a]);
    const std::size_t p = data.index(c[0], c[1], c[2]);
    if (uniform01(9, 5, k) < 0.5) drop(data, p);
    else { data.values[p] = float(uniform01(9, 6, k)); data.valid.set(p, true); }
    PointBox box;
    for (int a = 0; a < 3; ++a) {
      box.lo[a] = std::max(0, c[a] - reach);
      box.size[a] = std::min(data.dims[a], c[a] + reach + 1) - box.lo[a];
    }
    fill_missing(data, box, radius, filled, est);
    BitMask est_full;
    const Grid full = fill_missing(data, radius, &est_full);
    ASSERT_TRUE(full.valid == filled.valid) << "step " << k;
    ASSERT_TRUE(est_full == est) << "step " << k;
    for (std::size_t q = 0; q < data.size(); ++q) {
      if (full.valid.get(q)) {
        ASSERT_EQ(full.values[q], filled.values[q]) << "step " << k << " sample " << q;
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
}  // namespace iso
