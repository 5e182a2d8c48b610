// spline.hpp (private to core/src): the tetrahedral spline (spline and
// edge-trilinear) in one place. First one cell's term at a vertex, the part
// that the per-vertex estimator (normals.cpp's spline()) and the extraction
// sweep share. The two gather the cell's samples differently (a 2x3x3
// neighbourhood around the edge vs the cell's eight corners), so each
// supplies the samples; the rules live here once:
//   - apex_difference: a transverse one-sided difference of the corner
//     tetrahedron with apex A, and §6.6's fallback to the other apex when the
//     sample beside A has no value;
//   - combine_tet_gradients: the options' use of the tetrahedra the MC table
//     names — one apex, both blended by t (edge-trilinear) or averaged on a
//     tie (--tet-tie average), the tie rule, and the literal Eq. 8 damping.
// Everything is always inlined: returned out of line, the arrays go through
// memory and stall on store forwarding (the hottest cost in both callers).
// Then the sweep's two visitors: SplineCellTerms (a grid with samples that
// have no value) and SplineLastCell (a complete grid).
#pragma once
#include <array>

#include "isostream/mc_table.hpp"
#include "isostream/normals.hpp"
#include "sweep_terms.hpp"

namespace isostream::detail {

// s (f_beside - f_apex) when the sample beside the apex has a value; else
// the same difference at the other apex (§6.6), counted as a fallback; else
// 0 (no transverse information on that side of the cell). Unscaled: the
// caller divides by the spacing.
[[gnu::always_inline]] inline double apex_difference(int s, bool has_beside, double f_beside, double f_apex,
                                                     bool has_other_beside, double f_other_beside, double f_other_apex,
                                                     NormalStats* st, bool& fell_back) {
  if (has_beside) return s * (f_beside - f_apex);
  fell_back = true;
  if (st) ++st->axis_fallbacks;
  return has_other_beside ? s * (f_other_beside - f_other_apex) : 0.0;
}

// The cell's term for a vertex at parameter t on an edge along axis A, given
// the table's choice `ch` and tet(ia), the gradient of the corner
// tetrahedron with apex P (ia = 0) or Q (ia = 1).
template <int A, class TetGradient>
[[gnu::always_inline]] inline std::array<double, 3> combine_tet_gradients(const NormalOptions& opt, TetChoice ch, double t,
                                                                          NormalStats* st, TetGradient&& tet) {
  constexpr int B = (A + 1) % 3, C = (A + 2) % 3;
  std::array<double, 3> gr;
  const bool both = opt.method == Estimator::EdgeTrilinear || (ch == TetChoice::Tie && opt.tet_tie == TetTie::Average);
  if (ch == TetChoice::Tie && st) ++st->ties;
  if (both) {
    const std::array<double, 3> gP = tet(0);
    const std::array<double, 3> gQ = tet(1);
    const double wq = opt.method == Estimator::EdgeTrilinear ? t : 0.5;
    for (int k = 0; k < 3; ++k) gr[std::size_t(k)] = (1 - wq) * gP[std::size_t(k)] + wq * gQ[std::size_t(k)];
  } else {
    if (ch == TetChoice::Tie) ch = (opt.tet_tie == TetTie::Lower || t <= 0.5) ? TetChoice::P : TetChoice::Q;
    const bool atP = ch == TetChoice::P;
    gr = tet(atP ? 0 : 1);
    if (opt.tet_derivative == TetDerivative::Eq8 && opt.method == Estimator::Spline) {
      // Literal Eq. 8: transverse terms damped by (1 - t_apex), factor 1/2.
      const double damp = 1 - (atP ? t : 1 - t);
      gr[B] *= damp;
      gr[C] *= damp;
      for (double& y : gr) y = 0.5 * y;
    }
  }
  return gr;
}

}  // namespace isostream::detail

// ---- In the sweep ---------------------------------------------------------
// The per-cell term (Wood & Newman, spec algorithms.md §6.2-6.6), for a
// vertex on the cut edge P -> Q = P + e_a of a cell that extends from the
// edge by sb e_b and sc e_c: the MC table names the corner tetrahedron
// (apex P or Q, ties by the tie rule) its triangles lie in; the gradient of
// the linear interpolant on that tetrahedron is (fQ - fP)/h_a along a and
// s (f(A + s e_d) - f(A))/h_d across (d = b, c), every sample a corner of the
// cell; a transverse sample without a value is taken from the other apex
// (§6.6), else that term is 0. edge-trilinear blends both apexes by t. The
// vertex's normal is the mean of its cells' terms, as normals.cpp's spline().

namespace isostream {
namespace {

// The sweep's visitor on a grid with samples that have no value (else
// SplineLastCell): adds each active cell's term to the vertices on its cut edges.
struct SplineCellTerms {
  static constexpr bool kCells = true, kVertices = false;
  const Grid& g;
  float iso;
  const NormalOptions& opt;
  const Mesh& out;  // the mesh the sweep appends to (for its vertex count)
  CellTermSums& sums;
  bool count;       // fill sums.stats
  bool complete;    // every point of the box has a value
  const EdgeCorners* ec = edge_corners().data();  // once per sweep: the table's guard is a call per use

  // One cell's term at the vertex on local edge x (axis A): the tetrahedron
  // gradient(s) and the options' combination, exactly as normals.cpp's
  // spline(). A is a template parameter: a Vec3 written through a run-time
  // axis index and then read whole stalls on store forwarding, which cost
  // more than the arithmetic.
  //
  // Scaled = false (every option but tet_unit_average): the divisions by the
  // spacing are left out and applied once per vertex in mean_term(), since
  // every term of a vertex divides component d by the same h_d.
  template <int A, bool Scaled>
  [[gnu::always_inline]] std::array<double, 3> term(const EdgeCorners& x, const double* f, unsigned ok, double fP, double fQ, double t,
                             TetChoice ch, NormalStats* st, bool& fell_back) const {
    constexpr int B = (A + 1) % 3, C = (A + 2) % 3;
    using D3 = std::array<double, 3>;
    // Always inlined (as term() and edges()): returned out of line, the
    // array goes through memory and stalls on store forwarding.
    auto tet = [&](int ia) __attribute__((always_inline)) {
      D3 r{0, 0, 0};
      auto per_h = [&](double v, int d) __attribute__((always_inline)) { return Scaled ? v / g.spacing[std::size_t(d)] : v; };
      r[A] = per_h(fQ - fP, A);
      const double fA = ia ? fQ : fP, fB = ia ? fP : fQ;
      auto across = [&](int s, int nA, int nB, int d) __attribute__((always_inline)) {
        return per_h(detail::apex_difference(s, (ok >> nA) & 1u, f[nA], fA, (ok >> nB) & 1u, f[nB], fB, st, fell_back), d);
      };
      r[B] = across(x.sb, ia ? x.Qb : x.Pb, ia ? x.Pb : x.Qb, B);
      r[C] = across(x.sc, ia ? x.Qc : x.Pc, ia ? x.Pc : x.Qc, C);
      return r;
    };
    return detail::combine_tet_gradients<A>(opt, ch, t, st, tet);
  }

  void operator()(int X, int Y, int Z, int cs, const std::int32_t* vid) {
    grow_sums(sums, out);
    double f[8];
    const unsigned ok = load_corners(g, X, Y, Z, f, complete);
    const McCase& mc = mc_table().cases[std::size_t(cs)];
    // Cut edges in groups of one axis and one side (Bourke: x edges 0 2 4 6,
    // y edges 1 3 5 7, z edges 8-11), so axis and side are constants in each
    // loop: branching on them per edge mispredicted. A vertex gets one term
    // per cell, so the order of the edges within a cell changes no sum.
    if (opt.tet_unit_average) all_edges<true>(mc, f, ok, vid);
    else all_edges<false>(mc, f, ok, vid);
  }

  // Bottom-face edges (0-3) lie below the cell (it is "above" their plane),
  // top-face edges (4-7) above it; z edges (8-11) count as above.
  template <bool Scaled>
  [[gnu::always_inline]] void all_edges(const McCase& mc, const double* f, unsigned ok, const std::int32_t* vid) {
    const unsigned m = mc.edge_mask;
    edges<0, Scaled, true>(mc, m & 0x005u, f, ok, vid);
    edges<1, Scaled, true>(mc, m & 0x00au, f, ok, vid);
    edges<0, Scaled, false>(mc, m & 0x050u, f, ok, vid);
    edges<1, Scaled, false>(mc, m & 0x0a0u, f, ok, vid);
    edges<2, Scaled, true>(mc, m & 0xf00u, f, ok, vid);
  }

  template <int A, bool Scaled, bool Above>
  [[gnu::always_inline]] void edges(const McCase& mc, unsigned mask, const double* f, unsigned ok, const std::int32_t* vid) {
    NormalStats* st = count ? &sums.stats : nullptr;
    for (unsigned m = mask; m; m &= m - 1) {
      const int e = __builtin_ctz(m);
      const EdgeCorners& x = ec[std::size_t(e)];
      const std::size_t id = std::size_t(vid[e]);
      if (!((ok >> x.P) & 1u) || !((ok >> x.Q) & 1u) || f[x.P] == f[x.Q]) {
        sums.undefined[id] = 1;  // as normals.cpp: no estimate without both edge values
        continue;
      }
      TetChoice ch = mc.tet[std::size_t(e)];
      if (ch == TetChoice::None) continue;
      const double fP = f[x.P], fQ = f[x.Q];
      // t only matters to a tie, edge-trilinear and Eq. 8: a division saved per term otherwise.
      const bool needs_t = ch == TetChoice::Tie || opt.method == Estimator::EdgeTrilinear ||
                           opt.tet_derivative == TetDerivative::Eq8;
      const double t = needs_t ? edge_t(float(fP), float(fQ), iso) : 0.0;
      bool fell_back = false;
      std::array<double, 3> gr = term<A, Scaled>(x, f, ok, fP, fQ, t, ch, st, fell_back);
      if (fell_back && st) ++st->apex_fallbacks;
      if constexpr (Scaled) {  // tet_unit_average
        const Vec3 u = normalized({gr[0], gr[1], gr[2]});
        gr = {u.x, u.y, u.z};
      }
      if (st) ++st->cell_incidences;
      Vec3& into = Above ? sums.above[id] : sums.below[id];
      into.x += gr[0];
      into.y += gr[1];
      into.z += gr[2];
      ++(Above ? sums.n_above[id] : sums.n_below[id]);
    }
  }
};

// Spline and edge-trilinear on a grid whose samples all have values (a
// complete volume, or one whose missing samples were all estimated): every
// cell around a cut edge is then swept (its corners all have a class, and P
// and Q differ), and a cell's term at a vertex needs only the tetrahedron
// the table names for it (§6.4) and samples next to the edge. So a cell
// records its choice, two bits in the vertex's byte (the cell's position
// around the edge: bit 0 for the +b side, bit 1 for +c), and the last cell
// swept around the edge, the one whose lower corner is P (it holds the edge
// as the local edge at its origin), computes the normal from the choices
// and the samples around P and Q while they are in cache. No sums per
// vertex and no pass over the mesh afterwards, which with the sums' scatter
// were most of SplineCellTerms' cost. The terms are SplineCellTerms'
// expressions added in its order
// (the cells below the vertex's plane, then those above; in each, the order
// the sweep visits them), so the same bits. A vertex some of whose cells lie
// outside the sweep box (on a slab's bottom or top plane, or on the grid's
// far faces, where there is no cell at P) is left pending and finished once
// the slabs' choices are merged.

// A cell's choice as two bits: 0 no term, else the TetChoice + 1.
constexpr unsigned choice_code(TetChoice c) { return (unsigned(c) + 1) & 3u; }

// Per case and local edge: the cell's choice for the vertex on that edge,
// shifted to the cell's position around the edge (0 for an edge not cut).
inline const std::array<std::array<std::uint8_t, 12>, 256>& choice_bits() {
  static const std::array<std::array<std::uint8_t, 12>, 256> table = [] {
    std::array<std::array<std::uint8_t, 12>, 256> t{};
    const McTable& mc = mc_table();
    for (std::size_t cs = 0; cs < 256; ++cs)
      for (int e = 0; e < 12; ++e) {
        if (!((mc.cases[cs].edge_mask >> e) & 1u)) continue;
        const EdgeCorners& x = edge_corners()[std::size_t(e)];
        const unsigned shift = 2u * (unsigned(x.sb > 0) | unsigned(x.sc > 0) << 1);
        t[cs][std::size_t(e)] = std::uint8_t(choice_code(mc.cases[cs].tet[std::size_t(e)]) << shift);
      }
    return t;
  }();
  return table;
}

// The spline normal at the vertex on the edge from grid point p along axis
// A, from the choices of its cells (2 bits at position (sb > 0) | (sc > 0) << 1).
template <int A, bool Scaled>
[[gnu::always_inline]] inline Vec3 spline_from_choices(const Grid& g, float iso, const NormalOptions& opt, std::size_t p,
                                                       unsigned choices, const double* inv_h, NormalStats* st) {
  constexpr int B = (A + 1) % 3, C = (A + 2) % 3;
  using D3 = std::array<double, 3>;
  const float* v = g.values.data();
  const std::size_t sA = g.stride(A), sB = g.stride(B), sC = g.stride(C);
  const double fP = v[p], fQ = v[p + sA];
  if (fP == fQ) return {};  // as SplineCellTerms: no estimate without two different edge values
  const bool has_tie = (choices & (choices >> 1) & 0x55u) != 0;  // a code of 3
  const bool needs_t = has_tie || opt.method == Estimator::EdgeTrilinear || opt.tet_derivative == TetDerivative::Eq8;
  const double t = needs_t ? edge_t(float(fP), float(fQ), iso) : 0.0;
  Vec3 sum[2] = {{}, {}};  // below, above
  int n[2] = {0, 0};
  auto add = [&](int pos, int above) __attribute__((always_inline)) {
    const unsigned code = (choices >> (2 * pos)) & 3u;
    if (!code) return;
    const int sb = pos & 1 ? 1 : -1, sc = pos & 2 ? 1 : -1;
    auto per_h = [&](double x, int d) __attribute__((always_inline)) { return Scaled ? x / g.spacing[std::size_t(d)] : x; };
    auto tet = [&](int ia) __attribute__((always_inline)) {
      const std::size_t apex = ia ? p + sA : p;
      const double fA = ia ? fQ : fP;
      D3 r;
      r[A] = per_h(fQ - fP, A);
      r[B] = per_h(sb * (double(v[sb > 0 ? apex + sB : apex - sB]) - fA), B);
      r[C] = per_h(sc * (double(v[sc > 0 ? apex + sC : apex - sC]) - fA), C);
      return r;
    };
    D3 gr = detail::combine_tet_gradients<A>(opt, TetChoice(code - 1), t, st, tet);
    if constexpr (Scaled) {  // tet_unit_average
      const Vec3 u = normalized({gr[0], gr[1], gr[2]});
      gr = {u.x, u.y, u.z};
    }
    if (st) ++st->cell_incidences;
    Vec3& into = sum[above];
    into.x += gr[0];
    into.y += gr[1];
    into.z += gr[2];
    ++n[above];
  };
  // Below the plane, then above; in each, the cells in the sweep's order (z, then y, then x).
  if constexpr (A == 0) {
    add(0, 0), add(1, 0), add(2, 1), add(3, 1);
  } else if constexpr (A == 1) {
    add(0, 0), add(2, 0), add(1, 1), add(3, 1);
  } else {
    add(0, 1), add(1, 1), add(2, 1), add(3, 1);
  }
  return mean_of_terms(sum[0], sum[1], n[0], n[1], Scaled ? nullptr : g.spacing.data(), inv_h);
}

// A vertex's normal into `into`, counted as finish_normals counts it.
[[gnu::always_inline]] inline void store_normal(const Vec3& m, Vec3f& into, NormalStats& st) {
  ++st.vertices;
  if (!(dot(m, m) > 0) || !std::isfinite(m.x + m.y + m.z)) ++st.undefined;
  into = direction_to_f(m);
}

// Finishes a vertex whose cells were not all swept before it (pending), from its key.
template <bool Scaled>
void finish_from_key(const Grid& g, float iso, const NormalOptions& opt, std::uint64_t key, unsigned choices,
                     const double* inv_h, NormalStats* st, Vec3f& into, NormalStats& counts) {
  const std::size_t p = key_point(key);
  Vec3 m;
  switch (key_axis(key)) {
    case 0: m = spline_from_choices<0, Scaled>(g, iso, opt, p, choices, inv_h, st); break;
    case 1: m = spline_from_choices<1, Scaled>(g, iso, opt, p, choices, inv_h, st); break;
    default: m = spline_from_choices<2, Scaled>(g, iso, opt, p, choices, inv_h, st); break;
  }
  store_normal(m, into, counts);
}

template <bool Scaled>
struct SplineLastCell {
  static constexpr bool kCells = true, kVertices = true;
  // Its samples beside P and Q are the cell's corners and points the sweep
  // has just passed, not the rows two on that central differences read.
  static constexpr bool kGradientRows = false;
  const Grid& g;
  float iso;
  const NormalOptions& opt;
  Mesh& out;
  SplineChoices& sc;
  CellBox box;
  bool count;            // fill sc.stats' per-term counters
  const double* inv_h;   // exact_inverse of the spacing
  // Once per sweep: the tables' guards are a call per use.
  const McCase* cases = mc_table().cases.data();
  const std::array<std::uint8_t, 12>* bits_of = choice_bits().data();

  // True when every cell around the edge from X along `axis` that lies in
  // the grid lies in the box, and the one at X (swept last) exists.
  [[gnu::always_inline]] bool finished_here(const Index3& X, int axis) const {
    for (int d : {(axis + 1) % 3, (axis + 2) % 3}) {
      const int x = X[std::size_t(d)];
      if (x == box.hi[d] || (x == box.lo[d] && x > 0)) return false;
    }
    return true;
  }

  void vertex(int X, int Y, int Z, int axis, std::size_t, double) {
    sc.choices.push_back(0);
    out.normals.emplace_back();
    if (!finished_here({X, Y, Z}, axis)) sc.pending.push_back(std::uint32_t(out.keys.size() - 1));
  }

  void operator()(int X, int Y, int Z, int cs, const std::int32_t* vid) {
    const McCase& mc = cases[cs];
    const std::uint8_t* bits = bits_of[cs].data();
    std::uint8_t* choices = sc.choices.data();
    for (unsigned m = mc.edge_mask; m; m &= m - 1) {
      const int e = __builtin_ctz(m);
      choices[vid[e]] |= bits[e];
    }
    // The edges from this cell's lower corner (Bourke 0, 3, 8): this cell is their last.
    static_assert(edge_axis(0) == 0 && edge_axis(3) == 1 && edge_axis(8) == 2 &&
                  edge_origin(0) == std::array<int, 3>{0, 0, 0} && edge_origin(3) == std::array<int, 3>{0, 0, 0} &&
                  edge_origin(8) == std::array<int, 3>{0, 0, 0});
    const unsigned mine = mc.edge_mask & 0x109u;
    if (!mine) return;
    const Index3 P{X, Y, Z};
    const std::size_t p = g.index(X, Y, Z);
    if (mine & 0x001u) finish<0>(P, p, vid[0]);
    if (mine & 0x008u) finish<1>(P, p, vid[3]);
    if (mine & 0x100u) finish<2>(P, p, vid[8]);
  }

  template <int A>
  [[gnu::always_inline]] void finish(const Index3& P, std::size_t p, std::int32_t id) {
    if (!finished_here(P, A)) return;  // pending
    const Vec3 m = spline_from_choices<A, Scaled>(g, iso, opt, p, sc.choices[std::size_t(id)], inv_h,
                                                  count ? &sc.stats : nullptr);
    store_normal(m, out.normals[std::size_t(id)], sc.stats);
  }
};

}  // namespace
}  // namespace isostream
