// ALGORITHMS.md §2.2 step 4 (a)-(g) and the §2.4 class table.
#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <set>

#include "isostream/fields.hpp"
#include "isostream/marching_cubes.hpp"
#include "isostream/mc_table.hpp"
#include "isostream/random.hpp"
#include "support/test_util.hpp"

namespace isostream {
namespace {

using Seg = std::pair<int, int>;
Seg useg(int a, int b) { return {std::min(a, b), std::max(a, b)}; }
bool below(int k, int c) { return (k >> c) & 1; }
bool cut(int k, int e) { return below(k, kEdge[e][0]) != below(k, kEdge[e][1]); }
bool edge_has(int e, int c) { return kEdge[e][0] == c || kEdge[e][1] == c; }
Vec3 corner(int c) { return {double(kCorner[c][0]), double(kCorner[c][1]), double(kCorner[c][2])}; }
Vec3 mid(int e) { return 0.5 * (corner(kEdge[e][0]) + corner(kEdge[e][1])); }

// Face segments by the stated rule, computed independently of the table.
std::set<Seg> face_segments(int k) {
  std::set<Seg> out;
  for (int a = 0; a < 3; ++a)
    for (int s = 0; s < 2; ++s) {
      std::vector<int> cs, es;
      for (int c = 0; c < 8; ++c) if (kCorner[c][a] == s) cs.push_back(c);
      for (int e = 0; e < 12; ++e)
        if (kCorner[kEdge[e][0]][a] == s && kCorner[kEdge[e][1]][a] == s && cut(k, e)) es.push_back(e);
      if (es.size() == 2) out.insert(useg(es[0], es[1]));
      if (es.size() == 4)
        for (int c : cs) {
          if (!below(k, c)) continue;
          std::vector<int> inc;
          for (int e : es) if (edge_has(e, c)) inc.push_back(e);
          out.insert(useg(inc[0], inc[1]));
        }
    }
  return out;
}

TEST(McTable, BoundarySegmentsEqualFaceSegments) {  // (a)
  for (int k = 0; k < 256; ++k) {
    const McCase& c = mc_table().cases[k];
    std::map<Seg, int> uses;
    for (int t = 0; t < c.ntri; ++t)
      for (int v = 0; v < 3; ++v) ++uses[useg(c.tri[3 * t + v], c.tri[3 * t + (v + 1) % 3])];
    std::set<Seg> boundary;
    for (auto& [s, n] : uses) if (n == 1) boundary.insert(s);
    EXPECT_EQ(boundary, face_segments(k)) << "case " << k;
  }
}

TEST(McTable, InteriorEdgesUsedTwiceOppositeDirections) {  // (b)
  for (int k = 0; k < 256; ++k) {
    const McCase& c = mc_table().cases[k];
    std::map<Seg, int> directed;
    for (int t = 0; t < c.ntri; ++t)
      for (int v = 0; v < 3; ++v) ++directed[{c.tri[3 * t + v], c.tri[3 * t + (v + 1) % 3]}];
    const auto faces = face_segments(k);
    for (auto& [s, n] : directed) {
      EXPECT_EQ(n, 1) << "case " << k << " directed edge used twice";
      const bool reverse = directed.count({s.second, s.first}) > 0;
      if (faces.count(useg(s.first, s.second))) EXPECT_FALSE(reverse) << "case " << k;
      else EXPECT_TRUE(reverse) << "case " << k << " interior edge without its twin";
    }
  }
}

TEST(McTable, VerticesAreExactlyTheIntersectedEdges) {  // (c)
  for (int k = 0; k < 256; ++k) {
    const McCase& c = mc_table().cases[k];
    std::uint16_t used = 0;
    for (int t = 0; t < 3 * c.ntri; ++t) used |= std::uint16_t(1u << c.tri[t]);
    std::uint16_t expect = 0;
    for (int e = 0; e < 12; ++e) if (cut(k, e)) expect |= std::uint16_t(1u << e);
    EXPECT_EQ(used, expect) << "case " << k;
    EXPECT_EQ(c.edge_mask, expect);
  }
}

TEST(McTable, TriangleNormalsPointTowardsDecreasingF) {  // (d)
  for (int k = 1; k < 255; ++k) {
    const McCase& c = mc_table().cases[k];
    for (int t = 0; t < c.ntri; ++t) {
      const Vec3 a = mid(c.tri[3 * t]), b = mid(c.tri[3 * t + 1]), d = mid(c.tri[3 * t + 2]);
      const Vec3 n = cross(b - a, d - a);
      const Vec3 x = (1.0 / 3) * (a + b + d);
      // Trilinear interpolant of corner values -1 (below) / +1 and its gradient.
      Vec3 g{};
      for (int q = 0; q < 8; ++q) {
        const double f = below(k, q) ? -1 : 1;
        double w[3], dw[3];
        for (int ax = 0; ax < 3; ++ax) {
          w[ax] = kCorner[q][ax] ? x[ax] : 1 - x[ax];
          dw[ax] = kCorner[q][ax] ? 1 : -1;
        }
        g.x += f * dw[0] * w[1] * w[2];
        g.y += f * w[0] * dw[1] * w[2];
        g.z += f * w[0] * w[1] * dw[2];
      }
      EXPECT_LT(dot(n, g), 0) << "case " << k << " triangle " << t;
    }
  }
}

bool segment_hits_triangle(Vec3 p, Vec3 q, Vec3 a, Vec3 b, Vec3 c) {
  // Strict interior crossing (Moller-Trumbore) with a small tolerance.
  const double eps = 1e-9;
  const Vec3 d = q - p, e1 = b - a, e2 = c - a, h = cross(d, e2);
  const double det = dot(e1, h);
  if (std::abs(det) < eps) return false;
  const Vec3 s = p - a;
  const double u = dot(s, h) / det;
  const Vec3 qq = cross(s, e1);
  const double v = dot(d, qq) / det, t = dot(e2, qq) / det;
  return u > eps && v > eps && u + v < 1 - eps && t > eps && t < 1 - eps;
}

TEST(McTable, TrianglesDoNotIntersect) {  // (e)
  for (int k = 1; k < 255; ++k) {
    const McCase& c = mc_table().cases[k];
    for (int s = 0; s < c.ntri; ++s)
      for (int t = 0; t < c.ntri; ++t) {
        if (s == t) continue;
        const Vec3 a0 = mid(c.tri[3 * t]), a1 = mid(c.tri[3 * t + 1]), a2 = mid(c.tri[3 * t + 2]);
        for (int v = 0; v < 3; ++v) {
          const int e0 = c.tri[3 * s + v], e1 = c.tri[3 * s + (v + 1) % 3];
          EXPECT_FALSE(segment_hits_triangle(mid(e0), mid(e1), a0, a1, a2))
              << "case " << k << " triangles " << s << "," << t;
        }
      }
  }
}

TEST(McTable, ConsistentAcrossCellsOnRandomGrids) {  // (f)
  // Values +-1 never equal the isovalue 0, so every mesh edge that is not on
  // the volume boundary must be shared by exactly two triangles, and the two
  // cells of every interior face agree on its segments.
  for (std::uint64_t seed = 1; seed <= 20; ++seed) {
    Grid g = make_grid({9, 8, 7});
    for (std::size_t p = 0; p < g.size(); ++p) g.values[p] = uniform01(seed, 0, p) < 0.5 ? -1.f : 1.f;
    const Mesh m = extract(g, classify(g, 0), 0);
    std::map<std::pair<std::uint64_t, std::uint64_t>, int> uses;
    for (std::size_t t = 0; t < m.triangle_count(); ++t)
      for (int v = 0; v < 3; ++v) {
        std::uint64_t a = m.keys[m.triangles[3 * t + v]], b = m.keys[m.triangles[3 * t + (v + 1) % 3]];
        ++uses[{std::min(a, b), std::max(a, b)}];
      }
    auto on_boundary = [&](std::uint64_t key, int axis, int side) {
      const Index3 x = g.coords(key_point(key));
      if (key_axis(key) == axis) return false;
      return side == 0 ? x[axis] == 0 : x[axis] == g.dims[axis] - 1;
    };
    for (auto& [e, n] : uses) {
      bool boundary = false;
      for (int a = 0; a < 3; ++a)
        for (int s = 0; s < 2; ++s) boundary |= on_boundary(e.first, a, s) && on_boundary(e.second, a, s);
      // On the volume boundary a pair is a face segment (1 use) or, in a cell
      // with an ambiguous boundary face, an interior diagonal (2 uses).
      if (boundary) EXPECT_LE(n, 2);
      else EXPECT_EQ(n, 2) << "seed " << seed;
    }
  }
}

TEST(McTable, ClosedSurfacesHaveTheRightEulerCharacteristic) {  // (g)
  for (int n : {24, 41}) {
    const Grid g = sample_field(Field::Sphere, n);
    const Mesh m = extract(g, classify(g, 0), 0);
    const auto top = test::topology(m);
    EXPECT_EQ(top.boundary_edges, 0u);
    EXPECT_EQ(top.nonmanifold_edges, 0u);
    EXPECT_EQ(top.euler(), 2) << "sphere n=" << n;
  }
  const Grid g = sample_field(Field::Genus3, 96);
  const Mesh m = extract(g, classify(g, 0), 0);
  const auto top = test::topology(m);
  EXPECT_EQ(top.boundary_edges, 0u);
  EXPECT_EQ(top.euler(), -4);
}

TEST(McTable, RotationClassesMatchTheirTable) {
  // ALGORITHMS.md §2.4: (label, #cases, #triangles, #ambiguous faces)
  struct Row { const char* label; int cases, tri, amb; };
  const Row rows[] = {{"0", 1, 0, 0},   {"1", 8, 1, 0},   {"2", 12, 2, 0},  {"3", 12, 2, 1},
                      {"4", 4, 2, 0},   {"5", 24, 3, 0},  {"6", 24, 3, 1},  {"7", 8, 3, 3},
                      {"8", 6, 2, 0},   {"9", 8, 4, 0},   {"10", 6, 4, 2},  {"11", 12, 4, 0},
                      {"12", 24, 4, 2}, {"13", 2, 4, 6},  {"14", 12, 4, 0}, {"0c", 1, 0, 0},
                      {"1c", 8, 1, 0},  {"2c", 12, 2, 0}, {"3c", 12, 4, 1}, {"4c", 4, 2, 0},
                      {"5c", 24, 3, 0}, {"6c", 24, 5, 1}, {"7c", 8, 5, 3}};
  std::map<std::string, int> count;
  for (int k = 0; k < 256; ++k) {
    const McCase& c = mc_table().cases[k];
    const std::string label = rotation_class_label(c.rotation_class);
    ++count[label];
    const Row* row = nullptr;
    for (const Row& r : rows) if (label == r.label) row = &r;
    ASSERT_NE(row, nullptr);
    EXPECT_EQ(c.ntri, row->tri) << "case " << k;
    EXPECT_EQ(c.ambiguous_faces, row->amb) << "case " << k;
    EXPECT_GE(k, rotation_class_rep(c.rotation_class));
  }
  for (const Row& r : rows) EXPECT_EQ(count[r.label], r.cases) << r.label;
  EXPECT_EQ(count.size(), 23u);
}

TEST(McTable, TetLutCoversEveryIntersectedEdge) {
  int decided = 0, ties = 0;
  for (int k = 0; k < 256; ++k)
    for (int e = 0; e < 12; ++e) {
      const TetChoice ch = mc_table().cases[k].tet[e];
      EXPECT_EQ(ch == TetChoice::None, !cut(k, e));
      decided += ch == TetChoice::P || ch == TetChoice::Q;
      ties += ch == TetChoice::Tie;
    }
  EXPECT_EQ(decided + ties, 1536);  // ALGORITHMS.md §6.4: 1536 (case, intersected edge) pairs
  EXPECT_GT(ties, 0);
}

}  // namespace
}  // namespace isostream
