// Marching Cubes extraction over grids and boxes: vertex placement, the
// vertex set, threading and brick fragments.
#include <gtest/gtest.h>

#include <algorithm>
#include <set>

#include "isostream/fields.hpp"
#include "isostream/marching_cubes.hpp"
#include "isostream/io/volume_io.hpp"
#include "support/test_util.hpp"

namespace iso {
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
  // triangles this makes are kept (spec §2.3).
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
}  // namespace iso
