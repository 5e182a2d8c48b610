// Orientation estimators: exactness properties, LSN failure cases, the
// spline's always-defined guarantee on sparse grids, and marker independence.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "isostream/extract_normals.hpp"
#include "isostream/fields.hpp"
#include "isostream/marching_cubes.hpp"
#include "isostream/normals.hpp"
#include "isostream/random.hpp"
#include "isostream/sparse.hpp"

namespace isostream {
namespace {

NormalOptions with(Estimator e) {
  NormalOptions o;
  o.method = e;
  return o;
}

TEST(Central, ReproducesTheGradientOfAQuadraticOnAFullGrid) {
  // Central differences of a quadratic are exact at grid points, and its
  // gradient is linear, so the edge interpolation is exact at the vertex.
  Grid g = make_grid({12, 10, 9}, {0.5, 0.25, 0.75}, {-2, -1, -3});
  auto f = [](Vec3 p) { return 0.5 * p.x * p.x + 1.5 * p.y * p.y - p.z * p.z + 0.3 * p.x * p.y + p.z; };
  auto grad = [](Vec3 p) { return Vec3{p.x + 0.3 * p.y, 3 * p.y + 0.3 * p.x, -2 * p.z + 1}; };
  for (std::size_t p = 0; p < g.size(); ++p) {
    const Index3 c = g.coords(p);
    g.values[p] = float(f(g.position(c[0], c[1], c[2])));
  }
  const float iso = 0.7f;
  const Classes cls = classify(g, iso);
  const Mesh m = extract(g, cls, iso);
  ASSERT_GT(m.vertex_count(), 50u);
  int checked = 0;
  for (std::size_t v = 0; v < m.vertex_count(); ++v) {
    const Vec3 n = estimate_normal(g, cls, iso, m.keys[v], with(Estimator::Central));
    if (norm(n) == 0) continue;  // boundary: undefined by design
    const Vec3 exact = grad(to_d(m.positions[v]));
    EXPECT_LT(angle_between(n, exact), 2e-5);
    EXPECT_NEAR(norm(n), norm(exact), 1e-4 * norm(exact) + 1e-5);
    ++checked;
  }
  EXPECT_GT(checked, int(m.vertex_count() / 2));
}

// Central differences written the plain way (ALGORITHMS.md §4): at both ends of the
// vertex's edge, (f(x + h e_d) - f(x - h e_d)) / 2h per axis, undefined when
// a needed sample is missing or off the grid; blended (1 - t, t).
Vec3 plain_central(const Grid& g, std::uint64_t key, float iso) {
  const std::size_t p = key_point(key);
  const int a = key_axis(key);
  const std::size_t q = p + g.stride(a);
  auto value = [&](Index3 x, double& f) {
    for (int d = 0; d < 3; ++d)
      if (x[d] < 0 || x[d] >= g.dims[d]) return false;
    const std::size_t i = g.index(x[0], x[1], x[2]);
    f = g.values[i];
    return g.valid.get(i) && std::isfinite(g.values[i]);
  };
  auto grad = [&](std::size_t at, Vec3& out) {
    const Index3 c = g.coords(at);
    for (int d = 0; d < 3; ++d) {
      Index3 lo = c, hi = c;
      --lo[d];
      ++hi[d];
      double flo, fhi;
      if (!value(lo, flo) || !value(hi, fhi)) return false;
      out[d] = (fhi - flo) / (2 * g.spacing[d]);
    }
    return true;
  };
  const double t = edge_t(g.values[p], g.values[q], iso);
  Vec3 n{}, gp{}, gq{};
  if (t < 1) { if (!grad(p, gp)) return {}; n += (1 - t) * gp; }
  if (t > 0) { if (!grad(q, gq)) return {}; n += t * gq; }
  return n;
}

TEST(Central, EveryVertexMatchesThePlainFormulaOnDropoutGrids) {
  // The batch pass over a whole mesh (threads, the gathered neighbourhood)
  // against the formula, at every vertex of full and dropout grids.
  for (double p : {0.0, 0.05, 0.2}) {
    Grid g = sample_field(Field::Flower, 33);
    g.spacing = {0.5, 0.75, 1.25};
    for (std::size_t i = 0; i < g.size(); ++i)
      if (uniform01(11, 1, i) < p) g.valid.set(i, false);
    const Classes cls = classify(g, 0);
    Mesh m = extract(g, cls, 0, 2);
    estimate_mesh_normals(g, cls, 0, m, with(Estimator::Central), 2);
    ASSERT_GT(m.vertex_count(), 1000u);
    std::size_t defined = 0;
    for (std::size_t v = 0; v < m.vertex_count(); ++v) {
      const Vec3 want = plain_central(g, m.keys[v], 0);
      const Vec3 got = to_d(m.normals[v]);
      if (norm(want) == 0) {
        EXPECT_EQ(norm(got), 0) << "p=" << p << " vertex " << v;
        continue;
      }
      ++defined;
      EXPECT_LT(angle_between(got, want), 1e-6) << "p=" << p << " vertex " << v;
    }
    EXPECT_GT(defined, 150u) << p;  // at 20 % dropouts most vertices lack one of their 12 samples
  }
}

// extract_with_normals against extract + the per-vertex path, on full,
// sparse (removed samples keep their class) and dropout grids (removed
// samples unknown, plus NaN data), every estimator and option variant, 1-3
// threads: the same mesh, the same zero set, the same stats; spline-type
// directions equal to float rounding, the others bit for bit; and
// bit-identical across thread counts.
// Spline and edge-trilinear with each of their options changed from the default once.
std::vector<NormalOptions> spline_type_variants() {
  std::vector<NormalOptions> variants;
  for (Estimator e : {Estimator::Spline, Estimator::EdgeTrilinear})
    for (int v = 0; v < 5; ++v) {
      NormalOptions o = with(e);
      o.tet_tie = v == 1 ? TetTie::Average : v == 2 ? TetTie::Lower : TetTie::Nearest;
      o.tet_derivative = v == 3 ? TetDerivative::Eq8 : TetDerivative::Exact;
      o.tet_unit_average = v == 4;
      variants.push_back(o);
    }
  return variants;
}

TEST(ExtractWithNormals, MatchesThePerVertexEstimatorsOnEveryGridAndOption) {
  std::vector<NormalOptions> variants = spline_type_variants();
  for (Estimator e : {Estimator::Central, Estimator::Auto})
    for (bool one_sided : {false, true}) {
      NormalOptions o = with(e);
      o.central_one_sided = one_sided;
      variants.push_back(o);
    }
  for (LsnFaceRule rule : {LsnFaceRule::IsolateAbove, LsnFaceRule::IsolateBelow, LsnFaceRule::Asymptotic})
    for (LsnAverage average : {LsnAverage::Unit, LsnAverage::Raw}) {
      NormalOptions o = with(Estimator::Lsn);
      o.lsn_face_rule = rule;
      o.lsn_average = average;
      variants.push_back(o);
    }
  for (int kind = 0; kind < 4; ++kind) {
    const Grid full = sample_field(kind == 1 ? Field::Flower : Field::MarschnerLobb, 37);
    Grid g;
    Classes c;
    if (kind == 0) {
      g = add_noise(full, 0.02, 5);  // a rough surface: ties and many case types
      c = classify(g, 0);
    } else if (kind == 3) {
      g = full;  // values on a coarse step, as 8-bit data: samples at the isovalue, degenerate perps
      for (float& v : g.values) v = std::round(v * 6) / 6;
      c = classify(g, 0);
    } else if (kind == 1) {
      SparseGrid sp = sparse_convert(full, 0);
      g = sp.grid;
      c = sp.classes;
    } else {
      SparseGrid sp = dropout_d1(full, 0, 0.1, 3);
      g = sp.grid;
      for (std::size_t p = 0; p < g.size(); p += 997) g.values[p] = std::nanf("");
      c = classify(g, 0);
      for (std::size_t p = 0; p < g.size(); ++p)
        if (!g.valid.get(p) && sp.classes.known.get(p) && p % 3 == 0) {  // some removed samples keep a class
          c.known.set(p, true);
          c.below.set(p, sp.classes.below.get(p));
        }
    }
    g.spacing = {0.5, 0.8, 1.3};
    const Mesh plain = extract(g, c, 0, 1);
    ASSERT_GT(plain.vertex_count(), 2000u);
    for (const NormalOptions& o : variants) {
      const std::string what = "kind " + std::to_string(kind) + " " + std::string(estimator_name(o.method)) +
                               " tie " + std::to_string(int(o.tet_tie)) + " eq8 " +
                               std::to_string(int(o.tet_derivative)) + " unit " + std::to_string(o.tet_unit_average) +
                               " lsn rule " + std::to_string(int(o.lsn_face_rule)) + " average " +
                               std::to_string(int(o.lsn_average));
      Mesh ref = plain;
      NormalStats want;
      estimate_mesh_normals(g, c, 0, ref, o, 1, &want);
      Mesh first;
      for (int threads : {1, 2, 3}) {
        Mesh m;
        ExtractNormalsBuffers buf;
        NormalStats got;
        ExtractStats es;
        extract_with_normals(g, c, 0, o, threads, m, buf, &es, &got);
        ASSERT_EQ(m.keys, plain.keys) << what;
        ASSERT_EQ(m.triangles, plain.triangles) << what;
        ASSERT_EQ(m.normals.size(), ref.normals.size()) << what;
        for (std::size_t v = 0; v < m.normals.size(); ++v) {
          const Vec3 a = to_d(m.normals[v]), b = to_d(ref.normals[v]);
          if (norm(b) == 0) {
            ASSERT_EQ(norm(a), 0) << what << " vertex " << v;
            continue;
          }
          ASSERT_LE(norm(a - b), 1e-6 * norm(b)) << what << " vertex " << v;
        }
        // Central, auto and LSN do the per-vertex arithmetic in its order: the same bits.
        if (!(o.method == Estimator::Spline || o.method == Estimator::EdgeTrilinear) && !m.normals.empty())
          EXPECT_EQ(std::memcmp(m.normals.data(), ref.normals.data(), m.normals.size() * sizeof(Vec3f)), 0) << what;
        EXPECT_EQ(got.spline_terms, want.spline_terms) << what;
        EXPECT_EQ(got.zero_perps, want.zero_perps) << what;
        if (kind == 3 && o.method == Estimator::Lsn) EXPECT_GT(want.zero_perps, 100u) << what;  // the case is met
        EXPECT_EQ(got.vertices, want.vertices) << what;
        EXPECT_EQ(got.undefined, want.undefined) << what;
        EXPECT_EQ(got.cell_incidences, want.cell_incidences) << what;
        EXPECT_EQ(got.ties, want.ties) << what;
        EXPECT_EQ(got.apex_fallbacks, want.apex_fallbacks) << what;
        EXPECT_EQ(got.axis_fallbacks, want.axis_fallbacks) << what;
        if (threads == 1) {
          first = m;
          // Boxes (the daemon's bricks), with one cache and workspace reused
          // across boxes: bit for bit what estimating every vertex gives.
          ExtractWorkspace ws;
          PointGradientCache cache;
          for (int b = 0; b < 5; ++b) {
            CellBox box{{3 * b, 2 * b, b}, {3 * b + 11 + b, 2 * b + 9, b + 13}};
            Mesh got_box, want_box;
            NormalStats sb, wb;
            extract_box_with_normals(g, c, 0, box, o, got_box, ws, cache, &sb);
            extract_box(g, c, 0, box, want_box, ws);
            want_box.normals.resize(want_box.keys.size());
            estimate_normals(g, c, 0, want_box.keys, want_box.normals, o, &wb);
            ASSERT_EQ(got_box.keys, want_box.keys) << what << " box " << b;
            ASSERT_EQ(got_box.normals.size(), want_box.normals.size()) << what << " box " << b;
            if (!got_box.normals.empty())
              EXPECT_EQ(std::memcmp(got_box.normals.data(), want_box.normals.data(),
                                    got_box.normals.size() * sizeof(Vec3f)), 0) << what << " box " << b;
            EXPECT_EQ(sb.vertices, wb.vertices) << what;
            EXPECT_EQ(sb.undefined, wb.undefined) << what;
            EXPECT_EQ(sb.spline_terms, wb.spline_terms) << what;
          }
        }
        else if (!m.normals.empty())
          EXPECT_EQ(std::memcmp(m.normals.data(), first.normals.data(), m.normals.size() * sizeof(Vec3f)), 0) << what;
      }
    }
  }
}

// On a grid whose samples all have values, the spline-type normals are
// computed by the last cell around each edge from its cells' tetrahedron
// choices; on any other grid, by per-vertex sums of cell terms. The two must
// give the same bits: one sample no vertex reads is taken away (so the grid
// is no longer complete and the sums run), which changes no normal. On 1-3
// threads, so vertices on the planes between slabs (pending, finished after
// the slabs' choices are merged) are covered, with every option variant.
TEST(ExtractWithNormals, SplineNormalsAreTheSameBitsWhetherOrNotTheGridIsComplete) {
  for (int kind = 0; kind < 2; ++kind) {
    Grid g = kind == 0 ? add_noise(sample_field(Field::MarschnerLobb, 37), 0.02, 5) : sample_field(Field::SixPeaks, 33);
    if (kind == 1)
      for (float& v : g.values) v = std::round(v * 6) / 6;  // coarse steps: ties in the tetrahedron choice
    g.spacing = {0.5, 0.8, 1.3};
    const Classes c = classify(g, 0);
    const Mesh plain = extract(g, c, 0, 1);
    ASSERT_GT(plain.vertex_count(), 2000u);
    // A point at Chebyshev distance >= 3 from every vertex's edge endpoints.
    std::vector<std::uint8_t> near(g.size(), 0);
    for (std::uint64_t key : plain.keys)
      for (std::size_t end : {key_point(key), key_point(key) + g.stride(key_axis(key))}) {
        const Index3 e = g.coords(end);
        for (int dz = -2; dz <= 2; ++dz)
          for (int dy = -2; dy <= 2; ++dy)
            for (int dx = -2; dx <= 2; ++dx) {
              const Index3 q{e[0] + dx, e[1] + dy, e[2] + dz};
              if (q[0] >= 0 && q[1] >= 0 && q[2] >= 0 && q[0] < g.dims[0] && q[1] < g.dims[1] && q[2] < g.dims[2])
                near[g.index(q[0], q[1], q[2])] = 1;
            }
      }
    const auto far = std::find(near.begin(), near.end(), 0);
    ASSERT_NE(far, near.end());
    Grid holed = g;
    holed.valid.set(std::size_t(far - near.begin()), false);
    const Classes hc = classify(holed, 0);
    const std::vector<NormalOptions> variants = spline_type_variants();
    for (std::size_t v = 0; v < variants.size(); ++v) {
      const NormalOptions& o = variants[v];
      for (int threads : {1, 2, 3}) {
        const std::string what = "kind " + std::to_string(kind) + " variant " + std::to_string(v) + " threads " +
                                 std::to_string(threads);
        Mesh complete, other;
        ExtractNormalsBuffers b1, b2;
        NormalStats s1, s2;
        extract_with_normals(g, c, 0, o, threads, complete, b1, nullptr, &s1);
        extract_with_normals(holed, hc, 0, o, threads, other, b2, nullptr, &s2);
        ASSERT_EQ(complete.keys, plain.keys) << what;
        ASSERT_EQ(other.keys, plain.keys) << what;
        ASSERT_EQ(complete.normals.size(), other.normals.size()) << what;
        EXPECT_EQ(std::memcmp(complete.normals.data(), other.normals.data(), other.normals.size() * sizeof(Vec3f)), 0)
            << what;
        EXPECT_EQ(s1.vertices, s2.vertices) << what;
        EXPECT_EQ(s1.undefined, s2.undefined) << what;
        EXPECT_EQ(s1.cell_incidences, s2.cell_incidences) << what;
        EXPECT_EQ(s1.ties, s2.ties) << what;
        if (kind == 1) EXPECT_GT(s1.ties, 100u) << what;  // the tie rules are met
      }
    }
  }
}

// A whole-grid call on several threads sweeps z slabs side by side and
// merges them: the vertices on the plane between two slabs are made by both
// and kept once, and spline-type choices or LSN sums given to them by the
// upper slab's cells are merged into the lower slab's. Slabs of one cell
// layer (more slabs than layers allow), rows of 1-130 cells around the
// 64-point word, and samples on the isovalue: every thread count gives the
// one-sweep mesh, normals and counts bit for bit, with buffers reused across
// the shapes and estimators.
TEST(ExtractWithNormals, EveryThreadCountGivesTheOneSweepBitsOnThinSlabsAndOddWidths) {
  std::vector<NormalOptions> variants = spline_type_variants();
  for (Estimator e : {Estimator::Central, Estimator::Auto, Estimator::Lsn}) variants.push_back(with(e));
  const Index3 shapes[] = {{63, 5, 3}, {64, 7, 4}, {65, 3, 6}, {130, 4, 2}, {2, 2, 9}, {9, 2, 5}, {17, 11, 12}};
  std::uint64_t seed = 40;
  Mesh reused;
  ExtractNormalsBuffers reused_buffers;
  ExtractBuffers reused_extract;
  for (const Index3& n : shapes) {
    Grid g = make_grid(n, {0.5, 0.8, 1.3}, {1, -2, 3});
    ++seed;
    for (std::size_t p = 0; p < g.size(); ++p) g.values[p] = float(std::round((uniform01(seed, 1, p) - 0.5) * 8) / 8);
    const Classes c = classify(g, 0);
    const std::string shape = std::to_string(n[0]) + "x" + std::to_string(n[1]) + "x" + std::to_string(n[2]);
    ExtractStats es1;
    const Mesh one = extract(g, c, 0, 1, &es1);
    ASSERT_GT(one.vertex_count(), 10u) << shape;
    for (int threads = 2; threads <= 5; ++threads) {
      ExtractStats es;
      extract(g, c, 0, threads, reused, reused_extract, &es);
      ASSERT_EQ(reused.keys, one.keys) << shape << " threads " << threads;
      ASSERT_EQ(reused.triangles, one.triangles) << shape << " threads " << threads;
      ASSERT_EQ(std::memcmp(reused.positions.data(), one.positions.data(), one.positions.size() * sizeof(Vec3f)), 0);
      EXPECT_EQ(es.active_cells, es1.active_cells) << shape;
    }
    for (std::size_t v = 0; v < variants.size(); ++v) {
      Mesh ref;
      ExtractNormalsBuffers rb;
      NormalStats want;
      extract_with_normals(g, c, 0, variants[v], 1, ref, rb, nullptr, &want);
      for (int threads = 2; threads <= 5; ++threads) {
        const std::string what = shape + " variant " + std::to_string(v) + " threads " + std::to_string(threads);
        NormalStats got;
        extract_with_normals(g, c, 0, variants[v], threads, reused, reused_buffers, nullptr, &got);
        ASSERT_EQ(reused.keys, one.keys) << what;
        ASSERT_EQ(reused.triangles, one.triangles) << what;
        ASSERT_EQ(reused.normals.size(), ref.normals.size()) << what;
        EXPECT_EQ(std::memcmp(reused.normals.data(), ref.normals.data(), ref.normals.size() * sizeof(Vec3f)), 0) << what;
        EXPECT_EQ(got.vertices, want.vertices) << what;
        EXPECT_EQ(got.undefined, want.undefined) << what;
        EXPECT_EQ(got.cell_incidences, want.cell_incidences) << what;
        EXPECT_EQ(got.ties, want.ties) << what;
        EXPECT_EQ(got.spline_terms, want.spline_terms) << what;
        EXPECT_EQ(got.zero_perps, want.zero_perps) << what;
      }
    }
  }
}

// A grid whose point layers are too large for the per-point gradient cache
// (two layers of 72^2 points take 415 KB, over the 256 KiB the sweep keeps):
// central and auto then compute each endpoint's gradient afresh, and must
// still give the per-vertex bits, in the whole-grid sweep on any number of
// threads and in a box of the same width.
TEST(ExtractWithNormals, CentralAndAutoOnWideLayersMatchThePerVertexBits) {
  const Grid full = add_noise(sample_field(Field::MarschnerLobb, 72), 0.02, 11);
  Grid g = dropout_d2(full, 0.1, 4);  // missing neighbours: central's undefined axes, auto's one-sided ones
  g.spacing = {0.7, 1.0, 1.2};
  const Classes c = classify(g, 0);
  const Mesh plain = extract(g, c, 0, 1);
  ASSERT_GT(plain.vertex_count(), 20000u);
  for (Estimator e : {Estimator::Central, Estimator::Auto})
    for (bool one_sided : {false, true}) {
      NormalOptions o = with(e);
      o.central_one_sided = one_sided;
      const std::string what = std::string(estimator_name(e)) + (one_sided ? " one-sided" : "");
      Mesh ref = plain;
      NormalStats want;
      estimate_mesh_normals(g, c, 0, ref, o, 1, &want);
      if (e == Estimator::Central) EXPECT_GT(want.undefined, 0u) << what;  // missing neighbours matter
      for (int threads : {1, 2}) {
        Mesh m;
        ExtractNormalsBuffers buf;
        NormalStats got;
        extract_with_normals(g, c, 0, o, threads, m, buf, nullptr, &got);
        ASSERT_EQ(m.keys, plain.keys) << what;
        ASSERT_EQ(m.normals.size(), ref.normals.size()) << what;
        EXPECT_EQ(std::memcmp(m.normals.data(), ref.normals.data(), m.normals.size() * sizeof(Vec3f)), 0) << what;
        EXPECT_EQ(got.vertices, want.vertices) << what;
        EXPECT_EQ(got.undefined, want.undefined) << what;
        EXPECT_EQ(got.spline_terms, want.spline_terms) << what;
      }
      // A box as wide as the grid (no cache) and a brick (cached), one workspace and cache for both.
      ExtractWorkspace ws;
      PointGradientCache cache;
      for (const CellBox& box : {CellBox{{0, 0, 20}, {71, 71, 40}}, CellBox{{16, 32, 16}, {32, 48, 32}}}) {
        Mesh got_box, want_box;
        extract_box_with_normals(g, c, 0, box, o, got_box, ws, cache);
        extract_box(g, c, 0, box, want_box, ws);
        ASSERT_GT(want_box.vertex_count(), 100u) << what;
        want_box.normals.resize(want_box.keys.size());
        estimate_normals(g, c, 0, want_box.keys, want_box.normals, o);
        ASSERT_EQ(got_box.keys, want_box.keys) << what;
        EXPECT_EQ(std::memcmp(got_box.normals.data(), want_box.normals.data(), got_box.normals.size() * sizeof(Vec3f)), 0)
            << what;
      }
    }
}

// Central and auto skip the per-neighbour validity lookups in a box whose
// points and the ring one step around them all have values. Missing samples
// only on that ring (just outside the box) must still be seen by the
// gradients of the box's boundary vertices; two steps out they do not
// matter. Each box's normals are the per-vertex bits either way.
TEST(ExtractWithNormals, CentralAndAutoSeeMissingSamplesJustOutsideTheBox) {
  const Grid full = add_noise(sample_field(Field::MarschnerLobb, 40), 0.02, 13);
  const CellBox box{{8, 9, 10}, {30, 28, 31}};  // points 8..30 x 9..28 x 10..31
  for (int ring = 0; ring <= 2; ++ring) {
    Grid g = full;
    if (ring > 0)  // every point at Chebyshev distance `ring` from the box's points
      for (int k = 0; k < g.dims[2]; ++k)
        for (int j = 0; j < g.dims[1]; ++j)
          for (int i = 0; i < g.dims[0]; ++i) {
            const int x[3] = {i, j, k};
            int d = 0;
            for (int a = 0; a < 3; ++a) d = std::max({d, box.lo[a] - x[a], x[a] - box.hi[a]});
            if (d != ring) continue;
            // Finite junk under a dropout (a NaN would make a wrongly read
            // neighbour look undefined anyway).
            g.valid.set(g.index(i, j, k), false);
            g.values[g.index(i, j, k)] = 50.0f + float(i);
          }
    const Classes c = classify(g, 0);
    for (Estimator e : {Estimator::Central, Estimator::Auto}) {
      const std::string what = std::string(estimator_name(e)) + " ring " + std::to_string(ring);
      const NormalOptions o = with(e);
      ExtractWorkspace ws;
      PointGradientCache cache;
      Mesh got, want;
      NormalStats sg, sw;
      extract_box_with_normals(g, c, 0, box, o, got, ws, cache, &sg);
      extract_box(g, c, 0, box, want, ws);
      ASSERT_GT(want.vertex_count(), 1000u) << what;
      want.normals.resize(want.keys.size());
      estimate_normals(g, c, 0, want.keys, want.normals, o, &sw);
      ASSERT_EQ(got.keys, want.keys) << what;
      EXPECT_EQ(std::memcmp(got.normals.data(), want.normals.data(), got.normals.size() * sizeof(Vec3f)), 0) << what;
      EXPECT_EQ(sg.undefined, sw.undefined) << what;
      EXPECT_EQ(sg.spline_terms, sw.spline_terms) << what;
      // The ring is read: central loses the vertices whose gradient needs it.
      if (e == Estimator::Central) EXPECT_EQ(sw.undefined > 0, ring == 1) << what;
    }
  }
}

// One Mesh and one ExtractNormalsBuffers reused across grids of other sizes
// and surfaces, estimators and thread counts (as the daemon and the
// benchmarks do): every call gives exactly what a fresh call gives.
TEST(ExtractWithNormals, ReusedOutputAndBuffersGiveAFreshCallsResult) {
  struct Step { Field field; int n; double dropout; int threads; Estimator e; };
  const Step steps[] = {{Field::MarschnerLobb, 41, 0, 2, Estimator::Spline},
                        {Field::Flower, 29, 0.1, 3, Estimator::Central},
                        {Field::MarschnerLobb, 41, 0, 3, Estimator::Auto},
                        {Field::SixPeaks, 53, 0.05, 2, Estimator::Spline},
                        {Field::Sphere, 12, 0, 2, Estimator::Lsn},
                        {Field::MarschnerLobb, 41, 0.02, 2, Estimator::Auto},
                        {Field::Flower, 29, 0, 3, Estimator::EdgeTrilinear}};
  Mesh reused;
  ExtractNormalsBuffers buffers;
  for (const Step& st : steps) {
    const Grid g = dropout_d2(sample_field(st.field, st.n), st.dropout, std::uint64_t(st.n));
    const Classes c = classify(g, 0);
    const NormalOptions o = with(st.e);
    reused.flags.assign(reused.keys.size() + 3, 1);  // as a caller that flagged the last mesh leaves it
    extract_with_normals(g, c, 0, o, st.threads, reused, buffers);
    Mesh fresh;
    ExtractNormalsBuffers fresh_buffers;
    extract_with_normals(g, c, 0, o, st.threads, fresh, fresh_buffers);
    const std::string what = std::string(field_info(st.field).name) + " " + std::string(estimator_name(st.e));
    ASSERT_GT(fresh.triangle_count(), 100u) << what;
    ASSERT_EQ(reused.keys, fresh.keys) << what;
    ASSERT_EQ(reused.triangles, fresh.triangles) << what;
    ASSERT_EQ(reused.positions.size(), fresh.positions.size()) << what;
    ASSERT_EQ(reused.normals.size(), fresh.normals.size()) << what;
    EXPECT_EQ(std::memcmp(reused.positions.data(), fresh.positions.data(), fresh.positions.size() * sizeof(Vec3f)), 0) << what;
    EXPECT_EQ(std::memcmp(reused.normals.data(), fresh.normals.data(), fresh.normals.size() * sizeof(Vec3f)), 0) << what;
    EXPECT_TRUE(reused.flags.empty()) << what;
  }
}

TEST(Central, UndefinedNextToAMissingSample) {
  Grid g = sample_field(Field::Sphere, 16);
  const Classes full = classify(g, 0);
  const Mesh m = extract(g, full, 0);
  const std::uint64_t key = m.keys[m.vertex_count() / 3];
  const Index3 P = g.coords(key_point(key));
  EXPECT_GT(norm(estimate_normal(g, full, 0, key, with(Estimator::Central))), 0);
  const int b = (key_axis(key) + 1) % 3;
  Index3 n = P;
  n[b] += 1;
  g.valid.set(g.index(n[0], n[1], n[2]), false);
  NormalStats st;
  EXPECT_EQ(norm(estimate_normal(g, classify(g, 0), 0, key, with(Estimator::Central), &st)), 0);
  EXPECT_EQ(st.undefined, 1u);
}

TEST(Spline, ExactForLinearFieldsUnderEverySelectionRule) {
  Grid g = make_grid({9, 8, 7}, {0.7, 1.1, 0.4}, {0, 0, 0});
  const Vec3 a{0.8, -1.3, 2.1};
  for (std::size_t p = 0; p < g.size(); ++p) {
    const Index3 c = g.coords(p);
    g.values[p] = float(dot(a, g.position(c[0], c[1], c[2])));
  }
  const float iso = 2.0f;
  const SparseGrid sp = sparse_convert(g, iso);
  const Mesh m = extract(sp.grid, sp.classes, iso);
  ASSERT_GT(m.vertex_count(), 20u);
  for (TetTie tie : {TetTie::Nearest, TetTie::Average, TetTie::Lower})
    for (Estimator e : {Estimator::Spline, Estimator::EdgeTrilinear})
      for (bool unit : {false, true}) {
        NormalOptions o = with(e);
        o.tet_tie = tie;
        o.tet_unit_average = unit;
        for (auto key : m.keys) {
          const Vec3 n = estimate_normal(sp.grid, sp.classes, iso, key, o);
          EXPECT_LT(angle_between(n, a), 1e-5);
          if (!unit) {
            EXPECT_NEAR(norm(n), norm(a), 1e-4 * norm(a));
          }
        }
      }
}

TEST(Spline, NeverUndefinedOnRandomSparseGridsAndFallbacksAreCounted) {
  // Small random grids, half of them 8-bit-like integers with the isovalue
  // equal to a sample value, so degenerate configurations are frequent.
  NormalStats spline_st, lsn_st;
  std::size_t vertices = 0;
  for (std::uint64_t seed = 1; seed <= 2000; ++seed) {
    Grid g = make_grid({6, 5, 5});
    const bool integer = seed % 2 == 0;
    for (std::size_t p = 0; p < g.size(); ++p) {
      const double u = uniform01(seed, 7, p);
      g.values[p] = integer ? float(std::floor(u * 5)) : float(u * 4);
    }
    const float iso = 2.0f;
    const SparseGrid sp = sparse_convert(g, iso);
    const Mesh m = extract(sp.grid, sp.classes, iso);
    vertices += m.vertex_count();
    for (auto key : m.keys) {
      const Vec3 n = estimate_normal(sp.grid, sp.classes, iso, key, with(Estimator::Spline), &spline_st);
      ASSERT_TRUE(std::isfinite(n.x) && std::isfinite(n.y) && std::isfinite(n.z)) << "seed " << seed;
      ASSERT_GT(norm(n), 0) << "seed " << seed << " key " << key;
      estimate_normal(sp.grid, sp.classes, iso, key, with(Estimator::Lsn), &lsn_st);
    }
  }
  EXPECT_GT(vertices, 100000u);
  EXPECT_EQ(spline_st.undefined, 0u);
  EXPECT_GT(spline_st.axis_fallbacks, 0u);
  EXPECT_GT(spline_st.apex_fallbacks, 0u);
  EXPECT_GT(spline_st.ties, 0u);
  // The paper's point: LSN does fail on such data.
  EXPECT_GT(lsn_st.undefined, 0u);
}

TEST(Sparse, ResultsDoNotDependOnTheMarkerValue) {
  const Grid g = sample_field(Field::Flower, 24);
  const SparseGrid a = sparse_convert(g, 0), b = sparse_convert(g, 0, 12345.0f);
  const Mesh ma = extract(a.grid, a.classes, 0), mb = extract(b.grid, b.classes, 0);
  ASSERT_EQ(ma.keys, mb.keys);
  for (Estimator e : {Estimator::Spline, Estimator::Lsn, Estimator::EdgeTrilinear, Estimator::Central}) {
    std::vector<Vec3f> na(ma.vertex_count()), nb(mb.vertex_count());
    estimate_normals(a.grid, a.classes, 0, ma.keys, na, with(e));
    estimate_normals(b.grid, b.classes, 0, mb.keys, nb, with(e));
    EXPECT_EQ(0, std::memcmp(na.data(), nb.data(), na.size() * sizeof(Vec3f))) << estimator_name(e);
  }
}

TEST(Sparse, RecordedClassesAreDerivableFromTheSparseGrid) {
  for (Field f : {Field::MarschnerLobb, Field::Genus3, Field::SixPeaks}) {
    const Grid g = sample_field(f, 32);
    const SparseGrid sp = sparse_convert(g, 0);
    const Classes derived = derive_classes(sp.grid, 0);
    // Derivation reaches every sample connected to a support point; where it
    // does, it must agree with the recorded class.
    std::size_t compared = 0;
    for (std::size_t p = 0; p < g.size(); ++p) {
      if (!derived.known.get(p)) continue;
      ++compared;
      ASSERT_EQ(derived.below.get(p), sp.classes.below.get(p)) << "sample " << p;
    }
    EXPECT_EQ(compared, g.size());
  }
}

// Fig. 2(b): the vertex sits on a grid point equal to the isovalue whose
// neighbours are all below: every virtual triangle is degenerate.
TEST(Lsn, ZeroNormalWhenTheVertexSitsOnAGridPointAtTheIsovalue) {
  Grid g = make_grid({3, 3, 3});
  std::fill(g.values.begin(), g.values.end(), -1.0f);
  g.values[g.index(1, 1, 1)] = 0.0f;
  const Classes c = classify(g, 0);
  const std::uint64_t key = vertex_key(g.index(1, 1, 1), 0);
  NormalStats st;
  EXPECT_EQ(norm(estimate_normal(g, c, 0, key, with(Estimator::Lsn), &st)), 0);
  EXPECT_EQ(st.undefined, 1u);
  EXPECT_EQ(st.zero_perps, 4u);
  const Vec3 s = estimate_normal(g, c, 0, key, with(Estimator::Spline));
  EXPECT_GT(norm(s), 0);
  EXPECT_LT(s.x, 0);  // f decreases from P (= iso) to Q (below)
}

// ALGORITHMS.md §5.2 step 4: with all four cells present the raw perp sum is the cross product
// of the virtual quad's diagonals, (W3 - W1) x (W4 - W2), independent of V.
TEST(Lsn, RawSumIsTheCrossProductOfTheVirtualQuadDiagonals) {
  Grid g = make_grid({10, 10, 10}, {1, 1, 1}, {0, 0, 0});
  for (std::size_t p = 0; p < g.size(); ++p) {
    const Index3 c = g.coords(p);
    g.values[p] = float(c[0] + 0.2 * std::sin(c[1] * 0.9) + 0.15 * std::cos(c[2] * 1.3));
  }
  const float iso = 4.5f;
  const Classes cls = classify(g, iso);
  NormalOptions raw = with(Estimator::Lsn);
  raw.lsn_average = LsnAverage::Raw;
  int checked = 0;
  for (int k = 1; k < 9; ++k)
    for (int j = 1; j < 9; ++j)
      for (int i = 0; i < 9; ++i) {
        const std::size_t p = g.index(i, j, k);
        if (cls.below.get(p) == cls.below.get(p + 1)) continue;
        // Every neighbouring x-edge is cut too (the surface is a wavy x-plane).
        auto W = [&](int dj, int dk) { return edge_vertex(g, g.index(i, j + dj, k + dk), 0, iso); };
        const Vec3 expect = cross(W(-1, 0) - W(1, 0), W(0, -1) - W(0, 1));
        const Vec3 got = estimate_normal(g, cls, iso, vertex_key(p, 0), raw);
        const Vec3 sum = 4.0 * got;
        EXPECT_NEAR(sum.x, expect.x, 1e-9);
        EXPECT_NEAR(sum.y, expect.y, 1e-9);
        EXPECT_NEAR(sum.z, expect.z, 1e-9);
        ++checked;
      }
  EXPECT_GT(checked, 40);
}

TEST(Fields, DualGradientsMatchCentralDifferences) {
  for (const auto& info : fields()) {
    for (int s = 0; s < 200; ++s) {
      Vec3 p;
      for (int a = 0; a < 3; ++a) p[a] = info.lo[a] + (info.hi[a] - info.lo[a]) * uniform01(3, a, std::uint64_t(s));
      const Vec3 g = field_gradient(info.id, p);
      const double h = 1e-6;
      for (int a = 0; a < 3; ++a) {
        Vec3 lo = p, hi = p;
        lo[a] -= h;
        hi[a] += h;
        const double fd = (field_value(info.id, hi) - field_value(info.id, lo)) / (2 * h);
        EXPECT_NEAR(g[a], fd, 1e-5 * (1 + norm(g))) << info.name << " axis " << a;
      }
    }
  }
}

TEST(Fields, SamplingUsesTheLongestAxisAndTheDomain) {
  const Grid g = sample_field(Field::Genus3, 131);
  EXPECT_EQ(g.dims[0], 131);
  EXPECT_NEAR(g.spacing[0], 13.0 / 130, 1e-12);
  EXPECT_EQ(g.dims[1], 81);
  EXPECT_NEAR(g.origin[1], -4.0, 1e-9);
}

}  // namespace
}  // namespace isostream
