// lsn.hpp (private to core/src): Locally Supported Normals in one place.
// First the rules that the per-vertex estimator (normals.cpp's lsn()) and
// the extraction sweep's per-cell terms share; both must give the same bits,
// so the rules live here once:
//   - face_neighbour: on a face containing the vertex's edge P -> Q, which of
//     the face's other edges holds W (step 1), from the corners' classes;
//   - isolates_above: whether an ambiguous face cuts off the not-below
//     corner, under the options' face rule (the asymptotic one from values);
//   - master_perp: the perps summed below and above P's point layer combined
//     and averaged (step 4), in the order the sweep meets the cells.
// Then the sweep's visitor, LsnCellTerms, and finish_lsn.
#pragma once
#include "isostream/normals.hpp"
#include "sweep_terms.hpp"

namespace isostream::detail {

// The face's edge holding W: from P to P + d, from Q to Q + d, or the far
// edge from P + d to Q + d.
enum class FaceEdge { NearP, NearQ, Far };

// Classes of the face's corners P, Q (the vertex's edge) and Pd, Qd (across
// it); `isolate_above` decides an ambiguous face (all four edges cut).
inline FaceEdge face_neighbour(bool bP, bool bQ, bool bPd, bool bQd, bool isolate_above) {
  const bool ip = bP != bPd, iq = bQ != bQd, ifar = bPd != bQd;
  if (ip && iq && ifar) {
    const bool useP = isolate_above ? !bP : bP;  // cut off whichever of P, Q is isolated
    return useP ? FaceEdge::NearP : FaceEdge::NearQ;
  }
  if (ip) return FaceEdge::NearP;
  if (iq) return FaceEdge::NearQ;
  return FaceEdge::Far;
}

// The face rule on an ambiguous face with values fP, fQ and (0 where it has
// none) vPd, vQd: isolate_above unless the rule says otherwise; asymptotic
// compares the bilinear saddle value with the isovalue.
inline bool isolates_above(LsnFaceRule rule, double fP, double fQ, double vPd, double vQd, float iso) {
  if (rule == LsnFaceRule::IsolateBelow) return false;
  if (rule == LsnFaceRule::Asymptotic) {
    const double den = fP + vQd - fQ - vPd;
    if (den != 0) return (fP * vQd - fQ * vPd) / den < iso;
  }
  return true;
}

// The vertex's normal from its perps summed below (nb cells) and above (na
// cells) P's point layer, each group from zero; degenerate perps count as
// cells but add nothing.
inline Vec3 master_perp(const Vec3& below, const Vec3& above, int nb, int na, LsnAverage average) {
  const Vec3 sum = nb && na ? below + above : (nb ? below : above);
  if (average == LsnAverage::Unit) return normalized(sum);
  const int n = nb + na;
  return n ? (1.0 / n) * sum : Vec3{};
}

}  // namespace isostream::detail

// ---- In the sweep ---------------------------------------------------------
namespace isostream {
namespace {

// LSN's face neighbours per cell case (spec §5.2 step 1): for each local
// edge e and each face of the cell that contains it (k = 0: along b, 1:
// along c), the cut edge holding W, under isolate_above (r = 0) and
// isolate_below (r = 1). The two differ exactly on ambiguous faces, where the
// asymptotic rule decides from the values. Entries of uncut edges are unused.
struct LsnFaces {
  std::int8_t w[12][2][2];
};

inline const std::array<LsnFaces, 256>& lsn_faces() {
  static const std::array<LsnFaces, 256> table = [] {
    std::array<LsnFaces, 256> t{};
    const auto& ec = edge_corners();
    for (int cs = 0; cs < 256; ++cs)
      for (int e = 0; e < 12; ++e)
        for (int k = 0; k < 2; ++k)
          for (int r = 0; r < 2; ++r) {
            const EdgeCorners& x = ec[std::size_t(e)];
            const int Pd = k ? x.Pc : x.Pb, Qd = k ? x.Qc : x.Qb;
            const detail::FaceEdge which = detail::face_neighbour((cs >> x.P) & 1, (cs >> x.Q) & 1, (cs >> Pd) & 1,
                                                                  (cs >> Qd) & 1, r == 0);
            const int w = which == detail::FaceEdge::NearP ? x.near_p[k]
                          : which == detail::FaceEdge::NearQ ? x.near_q[k]
                                                             : x.far[k];
            t[std::size_t(cs)].w[e][k][r] = std::int8_t(w);
          }
    return t;
  }();
  return table;
}

// The sweep's visitor for LSN (normals.cpp's lsn(), spec §5.2). In a cell
// with a surface, the virtual triangle at the vertex V on a cut edge is
// (V, W_b, W_c): W_d is the contour's other vertex on the cell's face along
// d that contains the edge, and lies on another of the cell's cut edges. So
// each cut edge's vertex is placed once per cell (as normals.cpp's
// block_vertex() places it, so the same bits), and each cut edge takes the
// perp of its triangle, flipped to point along the edge's rise, into the
// sums below or above its plane (as SplineCellTerms; lsn() adds them in the
// same order). `seen` counts the cells, so that finish_lsn() knows a vertex
// some of whose cells were not swept.
struct LsnCellTerms {
  static constexpr bool kCells = true, kVertices = false;
  const Grid& g;
  float iso;
  const NormalOptions& opt;
  const Mesh& out;
  CellTermSums& sums;
  double eps;     // a perp no longer than this is degenerate (lsn()'s)
  bool complete;  // every point of the box has a value
  const EdgeCorners* ec = edge_corners().data();
  const LsnFaces* faces = lsn_faces().data();

  void operator()(int X, int Y, int Z, int cs, const std::int32_t* vid) {
    grow_sums(sums, out);
    double f[8];
    const unsigned ok = load_corners(g, X, Y, Z, f, complete);
    const unsigned cut = mc_table().cases[std::size_t(cs)].edge_mask;
    // The cell's corner coordinates, as Grid::position computes them.
    const int at[3] = {X, Y, Z};
    double lo[3], hi[3];
    for (int d = 0; d < 3; ++d) {
      const int i = at[d] + g.first[std::size_t(d)];
      lo[d] = g.origin[std::size_t(d)] + i * g.spacing[std::size_t(d)];
      hi[d] = g.origin[std::size_t(d)] + (i + 1) * g.spacing[std::size_t(d)];
    }
    // The vertex on every cut edge whose ends have values (left
    // uninitialised elsewhere: clearing 12 of them per cell cost more than
    // placing the few that are used).
    double px[12], py[12], pz[12];
    unsigned placed = 0;
    for (unsigned m = cut; m; m &= m - 1) {
      const int e = __builtin_ctz(m);
      const EdgeCorners& x = ec[e];
      if (!((ok >> x.P) & (ok >> x.Q) & 1u)) continue;
      placed |= 1u << e;
      const double d = edge_t(float(f[x.P]), float(f[x.Q]), iso) * g.spacing[std::size_t(x.a)];
      const double bx = x.origin[0] ? hi[0] : lo[0], by = x.origin[1] ? hi[1] : lo[1], bz = x.origin[2] ? hi[2] : lo[2];
      px[e] = x.a == 0 ? bx + d : bx;
      py[e] = x.a == 1 ? by + d : by;
      pz[e] = x.a == 2 ? bz + d : bz;
    }
    const bool unit = opt.lsn_average == LsnAverage::Unit;
    const int rule = opt.lsn_face_rule == LsnFaceRule::IsolateBelow ? 1 : 0;
    const LsnFaces& cell = faces[cs];
    for (unsigned m = cut; m; m &= m - 1) {
      const int e = __builtin_ctz(m);
      const EdgeCorners& x = ec[e];
      const std::size_t id = std::size_t(vid[e]);
      if (!((placed >> e) & 1u) || f[x.P] == f[x.Q]) {
        sums.undefined[id] = 1;  // as lsn(): no estimate without two different edge values
        continue;
      }
      ++sums.seen[id];
      int w[2];
      for (int k = 0; k < 2; ++k) {
        w[k] = cell.w[e][k][rule];
        if (opt.lsn_face_rule == LsnFaceRule::Asymptotic && w[k] != cell.w[e][k][1]) w[k] = saddle_neighbour(x, e, k, cs, f, ok);
      }
      if (!((placed >> w[0]) & (placed >> w[1]) & 1u)) continue;
      // (W_i - V) x (W_{i+1} - V) with F_i, F_{i+1} in lsn()'s cyclic order (+b, +c, -b, -c).
      const int i = x.sb * x.sc > 0 ? w[0] : w[1], j = x.sb * x.sc > 0 ? w[1] : w[0];
      const Vec3 V{px[e], py[e], pz[e]};
      Vec3 n = cross(Vec3{px[i], py[i], pz[i]} - V, Vec3{px[j], py[j], pz[j]} - V);
      const double sigma = f[x.Q] > f[x.P] ? 1 : -1;
      if (sigma * n[x.a] < 0) n = -1.0 * n;
      const bool above = e < 4 || e >= 8;  // bottom-face and z edges: the cell lies above their plane
      ++(above ? sums.n_above[id] : sums.n_below[id]);
      const double len = norm(n);
      if (len <= eps) {
        sums.seen[id] = std::uint8_t(sums.seen[id] + 16);
        continue;
      }
      (above ? sums.above[id] : sums.below[id]) += unit ? (1.0 / len) * n : n;
    }
  }

  // The asymptotic rule on an ambiguous face along b (k = 0) or c (k = 1)
  // of edge e: the table's entry for the rule the saddle value picks.
  int saddle_neighbour(const EdgeCorners& x, int e, int k, int cs, const double* f, unsigned ok) const {
    const int Pd = k ? x.Pc : x.Pb, Qd = k ? x.Qc : x.Qb;
    const bool above = detail::isolates_above(LsnFaceRule::Asymptotic, f[x.P], f[x.Q], ((ok >> Pd) & 1u) ? f[Pd] : 0,
                                              ((ok >> Qd) & 1u) ? f[Qd] : 0, iso);
    return faces[cs].w[e][k][above ? 0 : 1];
  }
};

// The cells around grid edge `key` that lie in the grid (4, or 2 or 1 on its faces).
inline int cells_around(const Grid& g, std::uint64_t key) {
  const int a = key_axis(key);
  const Index3 P = g.coords(key_point(key));
  int n = 1;
  for (int d : {(a + 1) % 3, (a + 2) % 3}) n *= int(P[std::size_t(d)] > 0) + int(P[std::size_t(d)] + 1 < g.dims[std::size_t(d)]);
  return n;
}

// LSN's normal at vertex v (grid edge `key`) from its cells' perps, counted
// into st as lsn() counts. A vertex with fewer swept cells than the grid has
// around its edge is next to a cell with a corner of no class; lsn() still
// uses the two faces such a cell shares with the edge, so it answers.
inline Vec3 finish_lsn(const Grid& g, const Classes& cls, float iso, const NormalOptions& opt, const CellTermSums& s,
                std::size_t v, std::uint64_t key, NormalStats& st) {
  if (s.undefined[v]) {
    ++st.vertices;
    ++st.undefined;
    return {};
  }
  const int seen = s.seen[v] & 15;
  if (seen < 4 && seen < cells_around(g, key)) return estimate_normal(g, cls, iso, key, opt, &st);
  const int nb = s.n_below[v], na = s.n_above[v];
  st.cell_incidences += std::size_t(nb + na);
  st.zero_perps += std::size_t(s.seen[v] >> 4);
  const Vec3 r = detail::master_perp(s.below[v], s.above[v], nb, na, opt.lsn_average);
  ++st.vertices;
  if (!(dot(r, r) > 0) || !std::isfinite(r.x + r.y + r.z)) ++st.undefined;
  return r;
}

}  // namespace
}  // namespace isostream
