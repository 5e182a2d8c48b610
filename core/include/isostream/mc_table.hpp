// mc_table.hpp: the 256-case Marching Cubes table, derived in code from one
// rule (ALGORITHMS.md §2.2): on an ambiguous face, isolate the *below*
// corners. Bit c of a case index is set iff corner c is below the isovalue
// (Paul Bourke's corner/edge numbering). Also derived here, because they
// depend on the triangulation: the rotation-class label of each case (§2.4)
// and the tetrahedron-selection LUT of the spline estimator (§6.4).
//
// Triangulation rule (version 1): each loop is fanned from one of its
// vertices, preferring fans with no diagonal between two vertices of the same
// cube face (such a chord could be drawn by the neighbour cell too and make a
// non-manifold edge), then the fan that maximises the minimum triangle angle
// (edge-midpoint positions), then the lowest edge id. Triangle winding: (v1-v0)x(v2-v0)
// points towards decreasing f.
#pragma once
#include <array>
#include <cstdint>
#include <string>

namespace isostream {

inline constexpr int kTableVersion = 1;

// Corner offsets (x, y, z) for corners 0..7 (Bourke).
inline constexpr std::array<std::array<int, 3>, 8> kCorner = {{
    {0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}, {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}}};
// Edge endpoints (corner ids) for edges 0..11 (Bourke).
inline constexpr std::array<std::array<int, 2>, 12> kEdge = {{
    {0, 1}, {1, 2}, {2, 3}, {3, 0}, {4, 5}, {5, 6}, {6, 7}, {7, 4}, {0, 4}, {1, 5}, {2, 6}, {3, 7}}};

// Axis of an edge and the offset of its lower endpoint inside the cell.
constexpr int edge_axis(int edge) { return edge >= 8 ? 2 : (edge % 2 == 0 ? 0 : 1); }
constexpr std::array<int, 3> edge_origin(int edge) {
  const auto& a = kCorner[std::size_t(kEdge[std::size_t(edge)][0])];
  const auto& b = kCorner[std::size_t(kEdge[std::size_t(edge)][1])];
  return {a[0] < b[0] ? a[0] : b[0], a[1] < b[1] ? a[1] : b[1], a[2] < b[2] ? a[2] : b[2]};
}
// Local edge id for (lower-endpoint offset, axis); -1 if that is not a cell edge.
int local_edge(int ox, int oy, int oz, int axis);

enum class TetChoice : std::uint8_t { P = 0, Q = 1, Tie = 2, None = 3 };

struct McCase {
  std::uint8_t ntri = 0;
  std::array<std::int8_t, 15> tri{};  // local edge ids, 3 per triangle
  std::uint16_t edge_mask = 0;        // intersected edges
  std::uint8_t rotation_class = 0;    // 0..22, see rotation_class_label()
  std::uint8_t ambiguous_faces = 0;
  // Tetrahedron choice for a vertex on each local edge (P = lower endpoint).
  std::array<TetChoice, 12> tet{};
};

struct McTable {
  std::array<McCase, 256> cases;
};

// The table, built once on first use and immutable afterwards.
const McTable& mc_table();

// Label of rotation class r (e.g. "5", "3c"; ALGORITHMS.md §2.4), and its smallest case.
std::string rotation_class_label(int r);
int rotation_class_rep(int r);
inline constexpr int kRotationClasses = 23;

// The 24 proper rotations of the cube as corner permutations: perm[r][c] is
// the corner that corner c moves to.
const std::array<std::array<int, 8>, 24>& cube_rotations();

}  // namespace isostream
