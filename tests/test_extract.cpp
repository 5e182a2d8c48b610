// Marching Cubes extraction over grids and boxes: vertex placement, the
// vertex set, threading and brick fragments.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <set>
#include <unordered_map>

#include "isostream/fields.hpp"
#include "isostream/huge_pages.hpp"
#include "isostream/marching_cubes.hpp"
#include "isostream/io/volume_io.hpp"
#include "isostream/random.hpp"
#include "isostream/sparse.hpp"
#include "support/test_util.hpp"

namespace isostream {
namespace {

std::set<std::uint64_t> intersected_edges(const Grid& g, const Classes& c) {
  std::set<std::uint64_t> out;
  for (int k = 0; k < g.dims[2]; ++k)
    for (int j = 0; j < g.dims[1]; ++j)
      for (int i = 0; i < g.dims[0]; ++i) {
        const int x[3] = {i, j, k};
        const std::size_t p = g.index(i, j, k);
        for (int a = 0; a < 3; ++a)
          if (x[a] + 1 < g.dims[a] && c.known.get(p) && c.known.get(p + g.stride(a)) &&
              c.below.get(p) != c.below.get(p + g.stride(a)))
            out.insert(vertex_key(p, a));
      }
  return out;
}

// The definition extract_box implements, written the plain way: cells of
// the box in z, y, x order; each cell's triangles in table order; a vertex
// created when a triangle first uses its edge, placed by edge_vertex(). The
// fast sweep must reproduce it exactly (order, bits and counts).
Mesh reference_extract(const Grid& g, const Classes& c, float iso, CellBox box, ExtractStats& st) {
  Mesh m;
  std::unordered_map<std::uint64_t, std::uint32_t> id;
  const McTable& table = mc_table();
  box = clamp_cells(g, box);
  for (int k = box.lo[2]; k < box.hi[2]; ++k)
    for (int j = box.lo[1]; j < box.hi[1]; ++j)
      for (int i = box.lo[0]; i < box.hi[0]; ++i) {
        const int cs = cell_case(g, c, i, j, k);
        if (cs < 0) {
          bool below = false, above = false;
          for (const auto& o : kCorner) {
            const std::size_t p = g.index(i + o[0], j + o[1], k + o[2]);
            if (c.known.get(p)) (c.below.get(p) ? below : above) = true;
          }
          st.hole_cells += below && above;
          continue;
        }
        if (cs == 0 || cs == 255) continue;
        ++st.active_cells;
        const McCase& mc = table.cases[std::size_t(cs)];
        for (int t = 0; t < 3 * mc.ntri; ++t) {
          const int e = mc.tri[std::size_t(t)];
          const auto o = edge_origin(e);
          const std::size_t p0 = g.index(i + o[0], j + o[1], k + o[2]);
          const std::uint64_t key = vertex_key(p0, edge_axis(e));
          auto [it, fresh] = id.emplace(key, std::uint32_t(m.keys.size()));
          if (fresh) {
            m.keys.push_back(key);
            m.positions.push_back(to_f(edge_vertex(g, p0, edge_axis(e), iso)));
          }
          m.triangles.push_back(it->second);
        }
      }
  return m;
}

void expect_identical(const Mesh& a, const Mesh& b, const std::string& what) {
  ASSERT_EQ(a.keys, b.keys) << what;
  ASSERT_EQ(a.triangles, b.triangles) << what;
  ASSERT_EQ(a.positions.size(), b.positions.size()) << what;
  if (!a.positions.empty())  // memcmp on an empty vector's null data() is undefined
    EXPECT_EQ(std::memcmp(a.positions.data(), b.positions.data(), a.positions.size() * sizeof(Vec3f)), 0) << what;
}

TEST(Extract, MatchesThePlainDefinitionOnRandomFullSparseAndDropoutGrids) {
  // Widths around the 64-point word size, boxes at unaligned x offsets,
  // samples on the isovalue, removed samples with and without a recorded class.
  std::uint64_t seed = 0;
  for (int nx : {2, 5, 63, 64, 65, 66, 130}) {
    for (int kind = 0; kind < 3; ++kind) {
      ++seed;
      const int ny = 3 + int(seed % 7), nz = 2 + int(seed % 5);
      Grid g = make_grid({nx, ny, nz}, {0.5, 1.25, 2.0}, {-3, 1, 7});
      for (std::size_t p = 0; p < g.size(); ++p) {
        const double u = uniform01(seed, 1, p);
        g.values[p] = u < 0.1 ? 0.0f : float(u - 0.5);  // 10 % exactly on the isovalue
      }
      Classes c;
      const std::string what = "nx=" + std::to_string(nx) + " kind=" + std::to_string(kind);
      if (kind == 0) {
        c = classify(g, 0);
      } else if (kind == 1) {  // sparse: removed samples keep their class
        for (std::size_t p = 0; p < g.size(); ++p)
          if (uniform01(seed, 2, p) < 0.3) { g.valid.set(p, false); g.values[p] = std::nanf(""); }
        c = classify(g, 0);
        for (std::size_t p = 0; p < g.size(); ++p)
          if (!g.valid.get(p)) { c.known.set(p, true); c.below.set(p, uniform01(seed, 3, p) < 0.5); }
      } else {  // dropouts: removed samples are unknown, plus NaN and infinity as data
        for (std::size_t p = 0; p < g.size(); ++p) {
          const double u = uniform01(seed, 2, p);
          if (u < 0.05) g.valid.set(p, false);
          else if (u < 0.07) g.values[p] = u < 0.06 ? std::nanf("") : -INFINITY;
        }
        c = classify(g, 0);
      }
      for (int threads : {1, 2, 3}) {
        ExtractStats got, want;
        const Mesh fast = extract(g, c, 0, threads, &got);
        const Mesh ref = reference_extract(g, c, 0, all_cells(g), want);
        expect_identical(fast, ref, what + " threads=" + std::to_string(threads));
        EXPECT_EQ(got.active_cells, want.active_cells) << what;
        EXPECT_EQ(got.hole_cells, want.hole_cells) << what;
      }
      ExtractWorkspace ws;  // reused across boxes of different shapes, as the daemon does
      for (int b = 0; b < 6; ++b) {
        CellBox box;
        for (int a = 0; a < 3; ++a) {
          box.lo[a] = int(hash3(seed, 10 + b, a) % std::uint64_t(g.dims[a]));
          box.hi[a] = box.lo[a] + 1 + int(hash3(seed, 20 + b, a) % std::uint64_t(g.dims[a]));
        }
        Mesh fast;
        ExtractStats got, want;
        extract_box(g, c, 0, box, fast, ws, &got);
        const Mesh ref = reference_extract(g, c, 0, box, want);
        expect_identical(fast, ref, what + " box " + std::to_string(b));
        EXPECT_EQ(got.hole_cells, want.hole_cells) << what;
      }
    }
  }
}

TEST(Extract, VertexSetEqualsIntersectedEdgesOnRealVolumes) {
  const auto dir = test::data_dir();
  struct Case { const char* file; float iso; };
  for (Case c : {Case{"lobster_kvs_120x120x34_uint8.nhdr", 60}, Case{"headsq_quarter_64x64x93_int16.nhdr", 500},
                 Case{"HeadMRVolume_48x62x42_uint8.nhdr", 40}}) {
    if (!std::filesystem::exists(dir / c.file)) GTEST_SKIP() << "shared data not found at " << dir;
    const Volume v = load_volume((dir / c.file).string());
    const Classes cls = classify(v.grid, c.iso);
    const Mesh m = extract(v.grid, cls, c.iso, 2);
    const std::set<std::uint64_t> keys(m.keys.begin(), m.keys.end());
    EXPECT_EQ(keys.size(), m.keys.size()) << "duplicate vertex keys in " << c.file;
    EXPECT_EQ(keys, intersected_edges(v.grid, cls)) << c.file;
    EXPECT_GT(m.triangle_count(), 1000u);
  }
}

TEST(Extract, VerticesUseStandardLinearInterpolation) {
  Grid g = make_grid({3, 2, 2}, {0.5, 2.0, 1.0}, {10, 20, 30});
  for (std::size_t p = 0; p < g.size(); ++p) g.values[p] = float(g.coords(p)[0]);  // f = i
  const Mesh m = extract(g, classify(g, 0.25f), 0.25f);
  ASSERT_EQ(m.vertex_count(), 4u);
  for (std::size_t v = 0; v < m.vertex_count(); ++v) {
    EXPECT_EQ(key_axis(m.keys[v]), 0);
    EXPECT_FLOAT_EQ(m.positions[v].x, 10 + 0.25f * 0.5f);
  }
  // Isovalue equal to a sample puts the vertex exactly on it; the degenerate
  // triangles this makes are kept (ALGORITHMS.md §2.3).
  const Mesh d = extract(g, classify(g, 1.0f), 1.0f);
  EXPECT_GT(d.triangle_count(), 0u);
  for (auto p : d.positions) EXPECT_FLOAT_EQ(p.x, 10.5f);
}

TEST(Extract, ThreadedEqualsSingleThreaded) {
  const Grid g = sample_field(Field::MarschnerLobb, 48);
  const Classes c = classify(g, 0);
  const Mesh a = extract(g, c, 0, 1), b = extract(g, c, 0, 3);
  ASSERT_EQ(a.vertex_count(), b.vertex_count());
  ASSERT_EQ(a.triangle_count(), b.triangle_count());
  auto tris = [](const Mesh& m) {
    std::multiset<std::array<std::uint64_t, 3>> s;
    for (std::size_t t = 0; t < m.triangle_count(); ++t)
      s.insert({m.keys[m.triangles[3 * t]], m.keys[m.triangles[3 * t + 1]], m.keys[m.triangles[3 * t + 2]]});
    return s;
  };
  EXPECT_EQ(tris(a), tris(b));
  const auto top = test::topology(b);
  EXPECT_EQ(top.nonmanifold_edges, 0u);
}

// The daemon and the benchmarks extract again and again into one Mesh with
// one ExtractBuffers: the output keeps its old arrays (resized, not
// cleared) and the slab-plane tables are reset entry by entry. Reused across
// grids of other sizes and surfaces, with the thread count changing, every
// call still gives exactly a fresh call's mesh.
TEST(Extract, ReusedOutputAndBuffersGiveAFreshCallsMesh) {
  struct Step { Field field; int n; double dropout; int threads; };
  const Step steps[] = {{Field::MarschnerLobb, 41, 0, 2}, {Field::Flower, 29, 0.1, 3}, {Field::MarschnerLobb, 41, 0, 3},
                        {Field::Sphere, 12, 0, 2},        {Field::SixPeaks, 53, 0.05, 2}, {Field::MarschnerLobb, 41, 0.02, 2}};
  Mesh reused;
  ExtractBuffers buffers;
  for (const Step& st : steps) {
    const Grid g = dropout_d2(sample_field(st.field, st.n), st.dropout, std::uint64_t(st.n));
    const Classes c = classify(g, 0);
    // As a caller that estimated normals for the last mesh and flagged it leaves it.
    reused.normals.assign(reused.keys.size(), Vec3f{1, 2, 3});
    reused.flags.assign(reused.keys.size() + 3, 1);
    extract(g, c, 0, st.threads, reused, buffers);
    const Mesh fresh = extract(g, c, 0, st.threads);
    const std::string what = std::string(field_info(st.field).name) + " " + std::to_string(st.n);
    ASSERT_GT(fresh.triangle_count(), 100u) << what;
    expect_identical(reused, fresh, what);
    EXPECT_TRUE(reused.normals.empty()) << what;
    EXPECT_TRUE(reused.flags.empty()) << what;
  }
}

// A one-shot extraction (no capacity to reuse) reserves its arrays from a
// count of the cut edges before it sweeps, so they are written once and
// never copied on growth. On a grid whose points all have classes that count
// is exact: the mesh's vertex arrays end with no spare room and no
// reallocation, whatever the row width against the 64-point word (the
// count reads the class bits shifted by 1, a row and a layer).
TEST(Extract, AOneShotExtractionOfACompleteGridReservesExactlyItsVertices) {
  std::uint64_t seed = 70;
  for (const Index3 n : {Index3{63, 5, 3}, Index3{64, 7, 4}, Index3{65, 3, 6}, Index3{130, 4, 2}, Index3{2, 2, 9},
                         Index3{9, 2, 5}, Index3{128, 128, 3}}) {
    Grid g = make_grid(n);
    ++seed;
    for (std::size_t p = 0; p < g.size(); ++p) g.values[p] = float(std::round((uniform01(seed, 1, p) - 0.5) * 8) / 8);
    const Classes c = classify(g, 0);
    const Mesh m = extract(g, c, 0, 1);
    const std::string what = std::to_string(n[0]) + "x" + std::to_string(n[1]) + "x" + std::to_string(n[2]);
    ASSERT_GT(m.vertex_count(), 10u) << what;
    EXPECT_EQ(m.keys.capacity(), m.keys.size()) << what;
    EXPECT_EQ(m.positions.capacity(), m.positions.size()) << what;
  }
}

// The whole-grid paths reserve their big arrays with huge-page advice: a
// vector grown that way keeps its elements and takes new ones (8 MiB here,
// past the advice threshold, at an unaligned heap address), and advice on
// small, null or already-touched memory changes nothing.
TEST(HugePages, AdvisedReserveKeepsElementsAndTakesNewOnes) {
  std::vector<std::uint64_t> v{1, 2, 3};
  const std::size_t n = (std::size_t(8) << 20) / sizeof(std::uint64_t);
  reserve_advised(v, n);
  ASSERT_GE(v.capacity(), n);
  EXPECT_EQ(v, (std::vector<std::uint64_t>{1, 2, 3}));
  for (std::size_t i = 3; i < n; ++i) v.push_back(i * 7);
  for (std::size_t i = 3; i < n; i += 4099) ASSERT_EQ(v[i], i * 7);
  advise_huge_pages(nullptr, n);
  advise_huge_pages(v.data() + 1, 100);
  advise_huge_pages(v.data(), v.size() * sizeof(std::uint64_t));  // touched already
  EXPECT_EQ(v[n - 1], (n - 1) * 7);
  reserve_advised(v, 10);  // never shrinks
  EXPECT_EQ(v.size(), n);
}

// all_set(p, n) against the bits one by one, on masks with sparse and
// dense clears, for runs that start and end inside, at and across words.
TEST(BitMask, AllSetIsTrueExactlyWhenEveryBitOfTheRunIsSet) {
  for (int trial = 0; trial < 40; ++trial) {
    const std::size_t n = 1 + std::size_t(hash3(7, 1, std::uint64_t(trial)) % 700);
    BitMask m(n, true);
    const std::uint64_t clears = trial % 4 == 0 ? 0 : 1 + hash3(7, 2, std::uint64_t(trial)) % 6;
    for (std::uint64_t c = 0; c < clears; ++c) m.set(std::size_t(hash3(7, 3, std::uint64_t(trial) * 16 + c) % n), false);
    for (std::size_t p = 0; p <= n; p += 1 + p % 5)
      for (std::size_t len = 0; p + len <= n; len += 1 + len % 7) {
        bool want = true;
        for (std::size_t i = p; i < p + len; ++i) want &= m.get(i);
        ASSERT_EQ(m.all_set(p, len), want) << "n " << n << " p " << p << " len " << len;
      }
    EXPECT_FALSE(m.all_set(n - 1, 2)) << "a run past the end";
  }
}

// set_bits(p, n, v) against set() bit by bit, for runs inside, at and
// across word boundaries, and reading them back with bits().
TEST(BitMask, SetBitsWritesExactlyTheRunAsSingleBitWritesWould) {
  for (int trial = 0; trial < 40; ++trial) {
    const std::size_t n = 1 + std::size_t(hash3(8, 1, std::uint64_t(trial)) % 300);
    BitMask a(n, trial % 2 == 0), b = a;
    for (int k = 0; k < 60; ++k) {
      const std::size_t p = std::size_t(hash3(8, 2, std::uint64_t(trial) * 64 + std::uint64_t(k)) % n);
      const int len = 1 + int(hash3(8, 3, std::uint64_t(trial) * 64 + std::uint64_t(k)) % std::min<std::size_t>(64, n - p));
      const std::uint64_t v = hash3(8, 4, std::uint64_t(trial) * 64 + std::uint64_t(k));
      a.set_bits(p, len, v);
      for (int i = 0; i < len; ++i) b.set(p + std::size_t(i), (v >> i) & 1u);
      ASSERT_EQ(a, b) << "n " << n << " p " << p << " len " << len;
      const std::uint64_t low = len == 64 ? ~std::uint64_t{0} : (std::uint64_t{1} << len) - 1;
      ASSERT_EQ(a.bits(p, len), v & low);
    }
  }
}

TEST(Extract, BrickFragmentsMergeToTheFullMesh) {
  const Grid g = sample_field(Field::Flower, 40);
  const Classes c = classify(g, 0);
  const Mesh full = extract(g, c, 0);
  Mesh merged;
  ExtractWorkspace ws;
  const int B = 8;
  for (int z = 0; z < g.dims[2]; z += B)
    for (int y = 0; y < g.dims[1]; y += B)
      for (int x = 0; x < g.dims[0]; x += B) {
        Mesh part;
        extract_box(g, c, 0, {{x, y, z}, {x + B, y + B, z + B}}, part, ws);
        append_merged(merged, part);
      }
  EXPECT_EQ(merged.vertex_count(), full.vertex_count());
  EXPECT_EQ(merged.triangle_count(), full.triangle_count());
  const auto top = test::topology(merged);
  EXPECT_EQ(top.boundary_edges, 0u);
  EXPECT_EQ(top.euler(), 2);
}

TEST(Extract, CellsWithUnknownCornersAreHolesNotGuesses) {
  Grid g = sample_field(Field::Sphere, 20);
  const Mesh full = extract(g, classify(g, 0), 0);
  // Drop one sample on the surface: the cells around it are skipped and counted.
  const std::size_t p = key_point(full.keys[full.vertex_count() / 2]);
  g.valid.set(p, false);
  ExtractStats st;
  const Mesh holed = extract(g, classify(g, 0), 0, 1, &st);
  EXPECT_LT(holed.triangle_count(), full.triangle_count());
  EXPECT_GT(st.hole_cells, 0u);
  EXPECT_LE(st.hole_cells, 8u);
}

}  // namespace
}  // namespace isostream
