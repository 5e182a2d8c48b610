// mc_table.cpp: derivation of the Marching Cubes table, rotation classes and
// the tetrahedron-selection LUT. See mc_table.hpp for the rule; the unit
// tests in tests/test_mc_table.cpp check ALGORITHMS.md §2.2 step 4 (a)-(g).
#include "isostream/mc_table.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <stdexcept>
#include <vector>

#include "isostream/vec.hpp"

namespace isostream {
namespace {

Vec3 corner_pos(int c) { return {double(kCorner[c][0]), double(kCorner[c][1]), double(kCorner[c][2])}; }
Vec3 edge_mid(int e) { return 0.5 * (corner_pos(kEdge[e][0]) + corner_pos(kEdge[e][1])); }

struct Face {
  std::array<int, 4> corners;
  std::array<int, 4> edges;
  Vec3 outward;
};

std::array<Face, 6> make_faces() {
  std::array<Face, 6> faces{};
  int f = 0;
  for (int a = 0; a < 3; ++a)
    for (int s = 0; s < 2; ++s) {
      Face face{};
      int nc = 0, ne = 0;
      for (int c = 0; c < 8; ++c)
        if (kCorner[c][a] == s) face.corners[nc++] = c;
      for (int e = 0; e < 12; ++e)
        if (kCorner[kEdge[e][0]][a] == s && kCorner[kEdge[e][1]][a] == s) face.edges[ne++] = e;
      Vec3 n{};
      n[a] = s ? 1.0 : -1.0;
      face.outward = n;
      faces[f++] = face;
    }
  return faces;
}

bool edge_has_corner(int e, int c) { return kEdge[e][0] == c || kEdge[e][1] == c; }

bool share_face(const std::array<Face, 6>& faces, int e0, int e1) {
  for (const Face& f : faces) {
    const bool a = std::find(f.edges.begin(), f.edges.end(), e0) != f.edges.end();
    const bool b = std::find(f.edges.begin(), f.edges.end(), e1) != f.edges.end();
    if (a && b) return true;
  }
  return false;
}

// Smallest angle of triangle (a, b, c).
double min_angle(Vec3 a, Vec3 b, Vec3 c) {
  auto ang = [](Vec3 p, Vec3 q, Vec3 r) { return angle_between(q - p, r - p); };
  return std::min({ang(a, b, c), ang(b, c, a), ang(c, a, b)});
}

// Pass 1 of a case: which edges are cut, and the directed contour segment on
// every cube face (an ambiguous face isolates each below corner). Returns
// next[e] = the edge a segment from e leads to, -1 where none starts.
std::array<int, 12> contour_segments(int k, const std::array<Face, 6>& faces, McCase& out) {
  auto below = [k](int c) { return (k >> c) & 1; };
  std::array<int, 12> next;
  next.fill(-1);
  out.edge_mask = 0;
  for (int e = 0; e < 12; ++e)
    if (below(kEdge[e][0]) != below(kEdge[e][1])) out.edge_mask |= std::uint16_t(1u << e);
  out.ambiguous_faces = 0;

  auto add_segment = [&](int ea, int eb, Vec3 towards_below, Vec3 outward) {
    // Direction T = N x n_f keeps the below side on the left of travel as seen
    // along the surface normal N (towards below), which gives the winding.
    const Vec3 mid = 0.5 * (edge_mid(ea) + edge_mid(eb));
    const Vec3 t = cross(towards_below - mid, outward);
    if (dot(edge_mid(eb) - edge_mid(ea), t) < 0) std::swap(ea, eb);
    if (next[ea] != -1) throw std::logic_error("mc_table: vertex with two outgoing segments");
    next[ea] = eb;
  };

  for (const Face& f : faces) {
    std::vector<int> cut;
    for (int e : f.edges)
      if (out.edge_mask & (1u << e)) cut.push_back(e);
    if (cut.empty()) continue;
    if (cut.size() == 2) {
      Vec3 centroid{};
      int nb = 0;
      for (int c : f.corners)
        if (below(c)) { centroid += corner_pos(c); ++nb; }
      add_segment(cut[0], cut[1], (1.0 / nb) * centroid, f.outward);
    } else {  // ambiguous: isolate each below corner with its own segment
      ++out.ambiguous_faces;
      for (int c : f.corners) {
        if (!below(c)) continue;
        int ends[2], n = 0;
        for (int e : f.edges)
          if (edge_has_corner(e, c)) ends[n++] = e;
        add_segment(ends[0], ends[1], corner_pos(c), f.outward);
      }
    }
  }
  return next;
}

// Pass 2: chain the segments into loops and fan-triangulate each loop from
// the vertex whose fan has no same-face diagonal and the largest minimum angle.
std::vector<int> triangulate_loops(const std::array<int, 12>& next, std::uint16_t edge_mask,
                                   const std::array<Face, 6>& faces) {
  std::vector<int> tris;
  std::array<bool, 12> used{};
  for (int start = 0; start < 12; ++start) {
    if (!(edge_mask & (1u << start)) || used[start]) continue;
    std::vector<int> loop;
    for (int e = start; !used[e]; e = next[e]) {
      if (next[e] < 0) throw std::logic_error("mc_table: open loop");
      used[e] = true;
      loop.push_back(e);
    }
    const int n = int(loop.size());
    int best = -1;
    double best_angle = -1;
    bool best_clean = false;
    for (int s = 0; s < n; ++s) {
      // A fan diagonal joining two vertices of one cube face would lie in that
      // face without being a contour segment; the neighbouring cell may draw
      // the same chord, making a non-manifold edge. Prefer fans without one.
      bool clean = true;
      for (int i = 2; i + 1 < n; ++i)
        if (share_face(faces, loop[s], loop[(s + i) % n])) clean = false;
      if (best >= 0 && best_clean && !clean) continue;
      if (best >= 0 && clean && !best_clean) { best = -1; best_angle = -1; }
      double worst = 10;
      for (int i = 1; i + 1 < n; ++i)
        worst = std::min(worst, min_angle(edge_mid(loop[s]), edge_mid(loop[(s + i) % n]),
                                          edge_mid(loop[(s + i + 1) % n])));
      const bool better = worst > best_angle + 1e-9;
      const bool tie_lower = best >= 0 && std::abs(worst - best_angle) <= 1e-9 && loop[s] < loop[best];
      if (best < 0 || better || tie_lower) { best = s; best_angle = worst; best_clean = clean; }
    }
    for (int i = 1; i + 1 < n; ++i) {
      tris.push_back(loop[best]);
      tris.push_back(loop[(best + i) % n]);
      tris.push_back(loop[(best + i + 1) % n]);
    }
  }
  if (tris.size() > 15) throw std::logic_error("mc_table: more than 5 triangles");
  return tris;
}

// Pass 3 (§6.4): for a vertex on each cut edge, the corner tetrahedron (at
// P or Q) its triangles in this cell lie in, or Tie.
void select_tetrahedra(const std::vector<int>& tris, McCase& out) {
  // Tetrahedron selection (§6.4) for a vertex on each intersected edge.
  out.tet.fill(TetChoice::None);
  for (int e = 0; e < 12; ++e) {
    if (!(out.edge_mask & (1u << e))) continue;
    // P is the endpoint with the smaller coordinate along the edge axis.
    const int a = edge_axis(e);
    const int c0 = kEdge[e][0], c1 = kEdge[e][1];
    const int P = kCorner[c0][a] < kCorner[c1][a] ? c0 : c1;
    const int Q = P == c0 ? c1 : c0;
    auto tri_in = [&](int t, int apex) {
      for (int v = 0; v < 3; ++v)
        if (!edge_has_corner(tris[3 * t + v], apex)) return false;
      return true;
    };
    bool inP = false, inQ = false;
    std::set<std::pair<int, int>> edges;
    for (int t = 0; t < out.ntri; ++t) {
      if (tris[3 * t] != e && tris[3 * t + 1] != e && tris[3 * t + 2] != e) continue;
      inP |= tri_in(t, P);
      inQ |= tri_in(t, Q);
      for (int v = 0; v < 3; ++v) {
        int x = tris[3 * t + v], y = tris[3 * t + (v + 1) % 3];
        edges.insert({std::min(x, y), std::max(x, y)});
      }
    }
    if (inP != inQ) {
      out.tet[e] = inP ? TetChoice::P : TetChoice::Q;
      continue;
    }
    int nP = 0, nQ = 0;
    for (auto [x, y] : edges) {
      nP += edge_has_corner(x, P) && edge_has_corner(y, P);
      nQ += edge_has_corner(x, Q) && edge_has_corner(y, Q);
    }
    out.tet[e] = nP > nQ ? TetChoice::P : (nQ > nP ? TetChoice::Q : TetChoice::Tie);
  }
}

void build_case(int k, const std::array<Face, 6>& faces, McCase& out) {
  const std::array<int, 12> next = contour_segments(k, faces, out);
  const std::vector<int> tris = triangulate_loops(next, out.edge_mask, faces);
  out.ntri = std::uint8_t(tris.size() / 3);
  out.tri.fill(-1);
  std::copy(tris.begin(), tris.end(), out.tri.begin());
  select_tetrahedra(tris, out);
}

std::array<std::array<int, 8>, 24> make_rotations() {
  // Closure of the two quarter turns about x and y, acting on corners.
  auto corner_of = [](std::array<int, 3> o) {
    for (int c = 0; c < 8; ++c)
      if (kCorner[c] == o) return c;
    return -1;
  };
  auto apply = [&](const std::array<int, 8>& perm, int axis) {
    std::array<int, 8> out{};
    for (int c = 0; c < 8; ++c) {
      auto o = kCorner[perm[c]];
      std::array<int, 3> r = o;
      // quarter turn about `axis` on the unit cube: (u, v) -> (1 - v, u)
      const int u = axis == 0 ? 1 : 2, v = axis == 0 ? 2 : 0;
      r[u] = 1 - o[v];
      r[v] = o[u];
      out[c] = corner_of(r);
    }
    return out;
  };
  std::vector<std::array<int, 8>> all{{0, 1, 2, 3, 4, 5, 6, 7}};
  for (std::size_t i = 0; i < all.size(); ++i)
    for (int axis = 0; axis < 2; ++axis) {
      auto r = apply(all[i], axis);
      if (std::find(all.begin(), all.end(), r) == all.end()) all.push_back(r);
    }
  if (all.size() != 24) throw std::logic_error("mc_table: rotation group is not of order 24");
  std::array<std::array<int, 8>, 24> out{};
  std::copy(all.begin(), all.end(), out.begin());
  return out;
}

struct ClassName {
  int rep;
  const char* label;
};
// ALGORITHMS.md §2.4: Lorensen-Cline class k (<= 4 below) and its complement kc.
constexpr std::array<ClassName, 23> kClassNames = {{
    {0, "0"},    {1, "1"},    {3, "2"},    {5, "3"},    {20, "4"},   {7, "5"},
    {21, "6"},   {26, "7"},   {15, "8"},   {27, "9"},   {60, "10"},  {29, "11"},
    {30, "12"},  {90, "13"},  {23, "14"},  {255, "0c"}, {127, "1c"}, {63, "2c"},
    {95, "3c"},  {125, "4c"}, {31, "5c"},  {61, "6c"},  {91, "7c"}}};

McTable build_table() {
  McTable t{};
  const auto faces = make_faces();
  const auto& rot = cube_rotations();
  for (int k = 0; k < 256; ++k) {
    build_case(k, faces, t.cases[k]);
    int rep = 256;
    for (const auto& r : rot) {
      int m = 0;
      for (int c = 0; c < 8; ++c)
        if ((k >> c) & 1) m |= 1 << r[c];
      rep = std::min(rep, m);
    }
    int cls = -1;
    for (int i = 0; i < 23; ++i)
      if (kClassNames[i].rep == rep) cls = i;
    if (cls < 0) throw std::logic_error("mc_table: unexpected rotation class representative");
    t.cases[k].rotation_class = std::uint8_t(cls);
  }
  return t;
}

}  // namespace

int local_edge(int ox, int oy, int oz, int axis) {
  for (int e = 0; e < 12; ++e) {
    if (edge_axis(e) != axis) continue;
    const auto o = edge_origin(e);
    if (o[0] == ox && o[1] == oy && o[2] == oz) return e;
  }
  return -1;
}

const std::array<std::array<int, 8>, 24>& cube_rotations() {
  static const auto rotations = make_rotations();
  return rotations;
}

const McTable& mc_table() {
  static const McTable table = build_table();
  return table;
}

std::string rotation_class_label(int r) { return kClassNames.at(std::size_t(r)).label; }
int rotation_class_rep(int r) { return kClassNames.at(std::size_t(r)).rep; }

}  // namespace isostream
