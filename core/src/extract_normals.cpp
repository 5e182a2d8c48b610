// extract_normals.cpp: Marching Cubes with the spline-type normals computed in
// the extraction sweep (see extract_normals.hpp).
//
// The per-cell term (Wood & Newman, spec algorithms.md §6.2-6.6), for a
// vertex on the cut edge P -> Q = P + e_a of a cell that extends from the
// edge by sb e_b and sc e_c: the MC table names the corner tetrahedron
// (apex P or Q, ties by the tie rule) its triangles lie in; the gradient of
// the linear interpolant on that tetrahedron is (fQ - fP)/h_a along a and
// s (f(A + s e_d) - f(A))/h_d across (d = b, c), every sample a corner of the
// cell; a transverse sample without a value is taken from the other apex
// (§6.6), else that term is 0. edge-trilinear blends both apexes by t. The
// vertex's normal is the mean of its cells' terms, as normals.cpp's spline().
// This file evaluates exactly the same expressions (tests compare the two).
#include "isostream/extract_normals.hpp"
#include "isostream/huge_pages.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include "isostream/mc_table.hpp"
#include "isostream/mesh.hpp"
#include "isostream/parallel.hpp"
#include "mc_sweep.hpp"
#include "lsn_rules.hpp"
#include "spline_term.hpp"

namespace isostream {

void CellTermSums::resize(std::size_t n) {
  below.resize(n);
  above.resize(n);
  n_below.resize(n);
  n_above.resize(n);
  undefined.resize(n);
  if (counts_cells) seen.resize(n);
}

void CellTermSums::reserve(std::size_t n) {
  reserve_advised(below, n);
  reserve_advised(above, n);
  n_below.reserve(n);
  n_above.reserve(n);
  undefined.reserve(n);
  if (counts_cells) seen.reserve(n);
}

namespace {
bool cell_terms(const NormalOptions& opt) {
  return opt.method == Estimator::Spline || opt.method == Estimator::EdgeTrilinear || opt.method == Estimator::Lsn;
}
}  // namespace

namespace {

// Per local edge: its axes, the corners at P and Q and their neighbours
// across b and c inside the cell, and the side the cell lies on.
struct EdgeCorners {
  int a, b, c;
  int P, Q, Pb, Pc, Qb, Qc;
  int sb, sc;
  // The other edges of the cell's faces along b (k = 0) and c (k = 1) that
  // contain this one: from P to Pd, from Q to Qd, and from Pd to Qd (LSN).
  int near_p[2], near_q[2], far[2];
  std::array<int, 3> origin;  // the edge's lower corner P within the cell
};

const std::array<EdgeCorners, 12>& edge_corners() {
  static const std::array<EdgeCorners, 12> table = [] {
    auto corner = [](std::array<int, 3> o) {
      for (int k = 0; k < 8; ++k)
        if (kCorner[std::size_t(k)][0] == o[0] && kCorner[std::size_t(k)][1] == o[1] && kCorner[std::size_t(k)][2] == o[2])
          return k;
      return -1;
    };
    std::array<EdgeCorners, 12> t{};
    for (int e = 0; e < 12; ++e) {
      EdgeCorners& x = t[std::size_t(e)];
      x.a = edge_axis(e);
      x.b = (x.a + 1) % 3;
      x.c = (x.a + 2) % 3;
      const std::array<int, 3> p = edge_origin(e);
      std::array<int, 3> q = p;
      q[std::size_t(x.a)] = 1;
      auto flip = [](std::array<int, 3> o, int d) { o[std::size_t(d)] ^= 1; return o; };
      x.P = corner(p);
      x.Q = corner(q);
      x.Pb = corner(flip(p, x.b));
      x.Pc = corner(flip(p, x.c));
      x.Qb = corner(flip(q, x.b));
      x.Qc = corner(flip(q, x.c));
      x.sb = p[std::size_t(x.b)] == 0 ? 1 : -1;
      x.sc = p[std::size_t(x.c)] == 0 ? 1 : -1;
      x.origin = p;
      // The cell edge from corner u to corner u + e_d or u - e_d.
      auto edge_from = [](std::array<int, 3> u, int d) {
        u[std::size_t(d)] = 0;
        return local_edge(u[0], u[1], u[2], d);
      };
      for (int k = 0; k < 2; ++k) {
        const int d = k ? x.c : x.b;
        x.near_p[k] = edge_from(p, d);
        x.near_q[k] = edge_from(q, d);
        x.far[k] = edge_from(flip(p, d), x.a);
      }
    }
    return t;
  }();
  return table;
}

// The cell visitors' sums, grown geometrically ahead of the vertex count:
// one resize per new vertex would cost five calls and five single-element
// fills per cell.
[[gnu::always_inline]] inline void grow_sums(CellTermSums& sums, const Mesh& out) {
  if (sums.below.size() >= out.keys.size()) return;
  std::size_t n = std::max<std::size_t>({out.keys.size(), 2 * sums.below.size(), 4096});
  if (sums.below.capacity() >= out.keys.size()) n = std::min(n, sums.below.capacity());  // stay in the reserve
  sums.resize(n);
}

// True when every grid point within `ring` steps of the box's points
// (clamped to the grid) has a value: its valid and known bits are set, and a
// sample that is valid and known is finite (grid.hpp). The visitors then
// skip their per-sample validity lookups, which on a 256^3 grid are cache
// misses in a 2 MB mask (docs/PERFORMANCE.md, "Session 15"). Word tests over
// whole rows, a layer at a time when the box spans the grid's rows: for a
// 256^3 grid one pass over its two masks' 2 x 256 Ki words, per sweep.
bool box_has_values(const Grid& g, const Classes& cls, const CellBox& box, int ring) {
  Index3 lo, hi;  // points, inclusive
  for (std::size_t a = 0; a < 3; ++a) {
    lo[a] = std::max(0, box.lo[a] - ring);
    hi[a] = std::min(g.dims[a] - 1, box.hi[a] + ring);
  }
  auto run = [&](std::size_t p, std::size_t n) { return g.valid.all_set(p, n) && cls.known.all_set(p, n); };
  const std::size_t nx = std::size_t(hi[0] - lo[0] + 1), ny = std::size_t(hi[1] - lo[1] + 1);
  const bool whole_rows = lo[0] == 0 && hi[0] + 1 == g.dims[0];
  for (int z = lo[2]; z <= hi[2]; ++z) {
    if (whole_rows) {
      if (!run(g.index(0, lo[1], z), nx * ny)) return false;
      continue;
    }
    for (int y = lo[1]; y <= hi[1]; ++y)
      if (!run(g.index(lo[0], y, z), nx)) return false;
  }
  return true;
}

// The values of cell (X, Y, Z)'s corners (Bourke order) into f; returns the
// corners with a value as bits. In a complete box (box_has_values) that is
// all eight, and the validity words, another cache line per corner row on a
// large grid, are not read.
[[gnu::always_inline]] inline unsigned load_corners(const Grid& g, int X, int Y, int Z, double* f, bool complete) {
  const std::size_t s1 = g.stride(1), s2 = g.stride(2);
  const std::size_t p0 = g.index(X, Y, Z);
  const std::size_t q[8] = {p0, p0 + 1, p0 + s1 + 1, p0 + s1, p0 + s2, p0 + s2 + 1, p0 + s2 + s1 + 1, p0 + s2 + s1};
  const float* v = g.values.data();
  if (complete) {
    for (int k = 0; k < 8; ++k) f[k] = v[q[k]];
    return 0xffu;
  }
  const std::uint64_t* valid = g.valid.words().data();
  unsigned ok = 0;
  for (int k = 0; k < 8; ++k) {
    const float x = v[q[k]];
    f[k] = x;
    ok |= (unsigned((valid[q[k] >> 6] >> (q[k] & 63)) & 1u) & finite_bit(x)) << k;
  }
  return ok;
}

// LSN's face neighbours per cell case (spec §5.2 step 1): for each local
// edge e and each face of the cell that contains it (k = 0: along b, 1:
// along c), the cut edge holding W, under isolate_above (r = 0) and
// isolate_below (r = 1). The two differ exactly on ambiguous faces, where the
// asymptotic rule decides from the values. Entries of uncut edges are unused.
struct LsnFaces {
  std::int8_t w[12][2][2];
};

const std::array<LsnFaces, 256>& lsn_faces() {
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

// The mean of a vertex's cell terms from the sums below and above its plane
// (below first, as one sweep adds them). `h`: the spacing when the terms
// were summed unscaled, else null.
// The divisions are the costliest arithmetic here, so the two that can be
// products with the same bits are: 1.0 / n is taken from a table of the
// same quotients, and a spacing that is a power of two divides as a product
// by its exact inverse (inv_h[d] != 0, see exact_inverse).
[[gnu::always_inline]] inline Vec3 mean_of_terms(const Vec3& below, const Vec3& above, int nb, int na, const double* h,
                                                 const double* inv_h) {
  static constexpr double kInverse[9] = {0, 1.0 / 1, 1.0 / 2, 1.0 / 3, 1.0 / 4, 1.0 / 5, 1.0 / 6, 1.0 / 7, 1.0 / 8};
  const int n = nb + na;
  if (n == 0) return {};
  const Vec3 sum = nb && na ? below + above : (nb ? below : above);
  const Vec3 m = (n <= 8 ? kInverse[n] : 1.0 / n) * sum;
  if (!h) return m;
  return {inv_h[0] != 0 ? m.x * inv_h[0] : m.x / h[0], inv_h[1] != 0 ? m.y * inv_h[1] : m.y / h[1],
          inv_h[2] != 0 ? m.z * inv_h[2] : m.z / h[2]};
}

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
// were most of SplineCellTerms' cost (docs/PERFORMANCE.md, "Session 16"). The terms are SplineCellTerms' expressions added in its order
// (the cells below the vertex's plane, then those above; in each, the order
// the sweep visits them), so the same bits. A vertex some of whose cells lie
// outside the sweep box (on a slab's bottom or top plane, or on the grid's
// far faces, where there is no cell at P) is left pending and finished once
// the slabs' choices are merged.

// A cell's choice as two bits: 0 no term, else the TetChoice + 1.
constexpr unsigned choice_code(TetChoice c) { return (unsigned(c) + 1) & 3u; }

// Per case and local edge: the cell's choice for the vertex on that edge,
// shifted to the cell's position around the edge (0 for an edge not cut).
const std::array<std::array<std::uint8_t, 12>, 256>& choice_bits() {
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
      lo[d] = g.origin[std::size_t(d)] + at[d] * g.spacing[std::size_t(d)];
      hi[d] = g.origin[std::size_t(d)] + (at[d] + 1) * g.spacing[std::size_t(d)];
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
int cells_around(const Grid& g, std::uint64_t key) {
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
Vec3 finish_lsn(const Grid& g, const Classes& cls, float iso, const NormalOptions& opt, const CellTermSums& s,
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

// The sweep's visitor for central and auto: each vertex's normal as it is
// created, (1 - t) g(P) + t g(Q) from per-point gradients. Per axis d at a
// point, with lo/hi its neighbours along d (each with a value or not):
//   auto:    (f(hi) - f(lo)) / 2h, else (f(hi) - f) / h, else (f - f(lo)) / h;
//            along the edge this is exactly normals.cpp's rule, since the
//            other endpoint always has a value; across it, no neighbour
//            means the spline term, so such a vertex goes to the per-vertex
//            path, as does one whose blend vanishes or is not finite.
//   central: (f(hi) - f(lo)) / 2h, else (one-sided option) the one-sided
//            difference where the missing neighbour is off the grid, else
//            undefined, and the normal is zero.
// The expressions are normals.cpp's, so the normals are bit-identical.
struct PointGradientNormals {
  static constexpr bool kCells = false, kVertices = true;

  const Grid& g;
  const Classes& cls;
  float iso;
  const NormalOptions& opt;
  Mesh& out;
  bool complete;                      // every point the box's gradients read has a value (box_has_values)
  PointGradient* cache;               // 2 point layers of the box, px * py each; null: none
  Index3 lo;                          // the box's first point
  std::size_t px, py;
  std::uint64_t sweep;                // this sweep's number, << 32
  NormalStats* st;                    // null: no stats
  std::vector<std::uint8_t>* marks;   // with st: per vertex, undefined | spline_terms << 1

  bool has_value(std::size_t q) const {
    return ((g.valid.words()[q >> 6] >> (q & 63)) & 1u) && finite_bit(g.values[q]);
  }

  // The gradient at grid point X (index p): kept for the other cut edges
  // that end there (1.7-1.9 per point) when the sweep has a cache, else
  // computed afresh into `scratch` for each (see point_gradient_visitor).
  // Computed in place and always inlined, as before the cache became
  // optional: a result returned out of line goes through memory and stalls
  // on store forwarding.
  [[gnu::always_inline]] const PointGradient& at(const Index3& X, std::size_t p, PointGradient& scratch) {
    if (!cache) {
      gradient(X, p, scratch);
      return scratch;
    }
    PointGradient& e = cache[(std::size_t(X[2] & 1) * py + std::size_t(X[1] - lo[1])) * px + std::size_t(X[0] - lo[0])];
    const std::uint64_t stamp = sweep | std::uint64_t(std::uint32_t(X[2]));
    if (e.stamp == stamp) return e;
    e.stamp = stamp;
    gradient(X, p, e);
    return e;
  }

  [[gnu::always_inline]] void gradient(const Index3& X, std::size_t p, PointGradient& e) const {
    e.undefined = 0;
    const double self = g.values[p];
    const bool automatic = opt.method == Estimator::Auto;
    for (int d = 0; d < 3; ++d) {
      const std::size_t sd = g.stride(d);
      const bool lo_in = X[std::size_t(d)] > 0, hi_in = X[std::size_t(d)] + 1 < g.dims[std::size_t(d)];
      // In a complete box every neighbour inside the grid has a value.
      const bool lo = lo_in && (complete || has_value(p - sd)), hi = hi_in && (complete || has_value(p + sd));
      const double flo = lo ? double(g.values[p - sd]) : 0, fhi = hi ? double(g.values[p + sd]) : 0;
      const double h = g.spacing[std::size_t(d)];
      double v = 0;
      if (lo && hi) v = (fhi - flo) / (2 * h);
      else if (automatic ? hi : (opt.central_one_sided && hi && !lo_in)) v = (fhi - self) / h;
      else if (automatic ? lo : (opt.central_one_sided && lo && !hi_in)) v = (self - flo) / h;
      else e.undefined |= std::uint8_t(1u << d);
      e.g[d] = v;
    }
  }

  void vertex(int X, int Y, int Z, int axis, std::size_t p0, double t) {
    const std::size_t q0 = p0 + g.stride(axis);
    Vec3 n{};
    bool per_vertex = false;
    if ((!complete && (!has_value(p0) || !has_value(q0))) || g.values[p0] == g.values[q0]) {
      n = {};  // as normals.cpp: no estimate without two different edge values
    } else {
      const Index3 P{X, Y, Z};
      Index3 Q = P;
      ++Q[std::size_t(axis)];
      bool undefined = false;
      if (1 - t > 0) {
        PointGradient scratch;
        const PointGradient& a = at(P, p0, scratch);
        undefined |= a.undefined != 0;
        n += (1 - t) * Vec3{a.g[0], a.g[1], a.g[2]};
      }
      if (t > 0) {
        PointGradient scratch;
        const PointGradient& b = at(Q, q0, scratch);
        undefined |= b.undefined != 0;
        n += t * Vec3{b.g[0], b.g[1], b.g[2]};
      }
      // dot > 0 exactly when norm = sqrt(dot) > 0, without the square root.
      if (opt.method == Estimator::Auto) per_vertex = undefined || !(dot(n, n) > 0) || !std::isfinite(n.x + n.y + n.z);
      else if (undefined) n = {};
    }
    NormalStats one;
    if (per_vertex) n = estimate_normal(g, cls, iso, vertex_key(p0, axis), opt, st ? &one : nullptr);
    out.normals.push_back(direction_to_f(n));
    if (st) {
      if (!per_vertex) {
        one.vertices = 1;
        one.undefined = !(dot(n, n) > 0) || !std::isfinite(n.x + n.y + n.z);
      }
      st->add(one);
      // What this vertex counted, so a copy made by two slabs can be taken back.
      marks->push_back(std::uint8_t(one.undefined | one.spline_terms << 1));
    }
  }
};

// The largest gradient cache a sweep keeps. A daemon's brick keeps two
// layers of 17^2 points (23 KB): they stay in cache, and each gradient is
// computed once instead of 1.7-1.9 times. A whole 256^2 grid would keep 5 MB
// which, on Marschner-Lobb (whose surface lies along the layers), was all in
// use at once: its misses cost more than the gradients it saved. In one
// process, alternating, with the same normals: Marschner-Lobb 256^3 central
// 57 -> 39 ms (median) at 1 thread and 58 -> 40 ms at 2 (with the cache,
// two threads were no faster than one); mri_head 105 -> 89 and 77 -> 75 ms;
// the sphere 30 -> 28 and 22 -> 19 ms.
constexpr std::size_t kMaxGradientCacheBytes = std::size_t(256) << 10;

// The visitor for one sweep over `box`, with the worker's cache if it fits.
PointGradientNormals point_gradient_visitor(const Grid& g, const Classes& cls, float iso, const NormalOptions& opt,
                                            const CellBox& box, Mesh& out, PointGradientCache& cache,
                                            NormalStats* st, std::vector<std::uint8_t>* marks) {
  const std::size_t px = std::size_t(box.hi[0] - box.lo[0] + 1), py = std::size_t(box.hi[1] - box.lo[1] + 1);
  const bool complete = box_has_values(g, cls, box, 1);  // a gradient reads one step out
  if (2 * px * py * sizeof(PointGradient) > kMaxGradientCacheBytes)
    return PointGradientNormals{g, cls, iso, opt, out, complete, nullptr, box.lo, px, py, 0, st, marks};
  if (cache.entries.size() < 2 * px * py) cache.entries.resize(2 * px * py, PointGradient{{0, 0, 0}, ~std::uint64_t{0}, 0});
  const std::uint64_t sweep = ++cache.sweeps << 32;
  return PointGradientNormals{g, cls, iso, opt, out, complete, cache.entries.data(), box.lo, px, py, sweep, st, marks};
}

// 1 / x when x is a power of two whose inverse is a normal double (then
// y * (1 / x) == y / x bit for bit, for every y), else 0.
double exact_inverse(double x) {
  int e = 0;
  if (!(x > 0) || !std::isnormal(x) || std::frexp(x, &e) != 0.5) return 0;
  const double r = 1 / x;
  return std::isnormal(r) ? r : 0;
}

// The mean of a vertex's cell terms, below-plane sum first (mean_of_terms).
Vec3 mean_term(const CellTermSums& s, std::size_t v, const double* h, const double* inv_h) {
  if (s.undefined[v]) return {};
  return mean_of_terms(s.below[v], s.above[v], s.n_below[v], s.n_above[v], h, inv_h);
}

void clear_sums(CellTermSums& s) {
  s.resize(0);
  s.stats = NormalStats{};
}

// out.normals from per-vertex sums, finish(sums, v, key, stats) giving each
// vertex's normal and counting it into the stats.
template <class Finish>
void finish_normals(const CellTermSums& sums, Mesh& out, int threads, NormalStats* st, Finish&& finish) {
  const std::size_t n = out.keys.size(), chunk = 16384;
  out.normals.resize(n);
  const std::size_t chunks = (n + chunk - 1) / chunk;
  std::vector<NormalStats> part(chunks);
  parallel_for(chunks, threads, [&](std::size_t c, int) {
    NormalStats local;  // stored once: the counters of two workers share a line
    for (std::size_t v = c * chunk; v < std::min(n, (c + 1) * chunk); ++v)
      out.normals[v] = direction_to_f(finish(sums, v, out.keys[v], local));
    part[c] = local;
  });
  if (st)
    for (const NormalStats& p : part) st->add(p);
}

}  // namespace

namespace {

// Central and auto: the sweep computes every vertex's normal as it creates
// the vertex (PointGradientNormals); slabs are merged with their normals.
void point_gradient_normals(const Grid& grid, const Classes& cls, float iso, const NormalOptions& opt, int threads,
                            Mesh& out, ExtractNormalsBuffers& buffers, ExtractStats* extract_stats,
                            NormalStats* normal_stats) {
  const CellBox all = all_cells(grid);
  ExtractBuffers& eb = buffers.extract;
  const int slabs = all.empty() ? 1 : detail::slab_count(threads, all.hi[2]);
  const int workers = std::max(1, threads);
  eb.workspaces.resize(std::size_t(workers));
  buffers.point_gradients.resize(std::size_t(workers));
  // Each slab counts into its own lines (cache_line.hpp): the visitor adds to
  // them per vertex, while the next slab's worker adds to its own.
  std::vector<OwnLines<NormalStats>> part_stats(static_cast<std::size_t>(slabs));
  std::vector<OwnLines<std::vector<std::uint8_t>>> marks(normal_stats ? std::size_t(slabs) : 0);
  auto visitor = [&](std::size_t s, int worker, const CellBox& box, Mesh& mesh) {
    return point_gradient_visitor(grid, cls, iso, opt, box, mesh, buffers.point_gradients[std::size_t(worker)],
                                  normal_stats ? &part_stats[s] : nullptr, normal_stats ? &marks[s] : nullptr);
  };
  if (slabs == 1) {
    out.clear();
    if (all.empty()) return;
    detail::reserve_for_sweep(grid, cls, all, out, true);
    detail::sweep_cells(grid, cls, iso, all, out, eb.workspaces[0], extract_stats, visitor(0, 0, all, out));
  } else {
    detail::extract_slabs(grid, cls, iso, threads, slabs, eb, true, [&](std::size_t s, int worker, const CellBox& b) {
      return visitor(s, worker, b, eb.parts[s]);
    });
    detail::find_shared_plane_vertices(grid, threads, slabs, eb);
    detail::stitch_slabs(threads, slabs, eb, out);  // carries the normals
    if (extract_stats)
      for (const ExtractStats& s : eb.stats) extract_stats->add(s);
  }
  if (normal_stats) {
    // A vertex two slabs share was estimated by both; count it once.
    NormalStats total;
    for (const NormalStats& s : part_stats) total.add(s);
    if (slabs > 1)
      for (std::size_t s = 1; s < std::size_t(slabs); ++s)
        for (std::size_t v = 0; v < eb.ownership[s].split; ++v)  // shared vertices are among the first
          if (eb.local[s][v] < 0) {
            --total.vertices;
            total.undefined -= marks[s][v] & 1u;
            total.spline_terms -= marks[s][v] >> 1;
          }
    normal_stats->add(total);
  }
}

}  // namespace

namespace {

// Spline and edge-trilinear on a grid whose samples all have values: the
// sweep's last cell around each edge computes the vertex's normal from its
// cells' choices (SplineLastCell); the pending vertices are finished after
// the slabs' choices are merged, and the slabs are stitched with their normals.
template <bool Scaled>
void last_cell_spline_normals(const Grid& grid, const Classes& cls, float iso, const NormalOptions& opt, int threads,
                              Mesh& out, ExtractNormalsBuffers& buffers, const double* inv_h,
                              ExtractStats* extract_stats, NormalStats* normal_stats) {
  const CellBox all = all_cells(grid);
  ExtractBuffers& eb = buffers.extract;
  const int slabs = all.empty() ? 1 : detail::slab_count(threads, all.hi[2]);
  eb.workspaces.resize(std::size_t(std::max(1, threads)));
  buffers.choices.resize(std::size_t(slabs));
  for (SplineChoices& c : buffers.choices) {
    c.choices.clear();
    c.pending.clear();
    c.stats = NormalStats{};
  }
  const bool count = normal_stats != nullptr;
  // Slab s's visitor, once its mesh m is reserved: the choices get the room its vertices got.
  auto visitor = [&](std::size_t s, const CellBox& b, Mesh& m) {
    SplineChoices& c = buffers.choices[s];
    reserve_advised(c.choices, m.keys.capacity());
    return SplineLastCell<Scaled>{grid, iso, opt, m, c, b, count, inv_h};
  };
  // Slab s's pending vertices that are its own (own(v)), finished into m.normals.
  auto finish_pending = [&](std::size_t s, Mesh& m, auto&& own) {
    SplineChoices& c = buffers.choices[s];
    NormalStats* st = count ? &c.stats : nullptr;
    for (const std::uint32_t v : c.pending)
      if (own(v)) finish_from_key<Scaled>(grid, iso, opt, m.keys[v], c.choices[v], inv_h, st, m.normals[v], c.stats);
  };
  if (slabs == 1) {
    out.clear();
    if (all.empty()) return;
    detail::reserve_for_sweep(grid, cls, all, out, true);
    detail::sweep_cells(grid, cls, iso, all, out, eb.workspaces[0], extract_stats, visitor(0, all, out));
    finish_pending(0, out, [](std::uint32_t) { return true; });
  } else {
    detail::extract_slabs(grid, cls, iso, threads, slabs, eb, true,
                          [&](std::size_t s, int, const CellBox& b) { return visitor(s, b, eb.parts[s]); });
    detail::find_shared_plane_vertices(grid, threads, slabs, eb);
    // A vertex two slabs share is slab s-1's, and slab s's cells (the ones
    // above its plane) give it their choices: slab s writes only into slab
    // s-1's plane vertices, which slab s-1 no longer touches.
    parallel_for(std::size_t(slabs), threads, [&](std::size_t s, int) {
      if (s == 0) return;
      const SplineChoices& p = buffers.choices[s];
      std::uint8_t* prev = buffers.choices[s - 1].choices.data();
      for (const std::uint32_t v : p.pending)
        if (const std::int64_t own = detail::own_index(eb, s, v); own < 0) prev[std::size_t(~own)] |= p.choices[v];
    });
    parallel_for(std::size_t(slabs), threads, [&](std::size_t s, int) {
      finish_pending(s, eb.parts[s], [&](std::uint32_t v) { return detail::own_index(eb, s, v) >= 0; });
    });
    detail::stitch_slabs(threads, slabs, eb, out);  // carries the normals
    if (extract_stats)
      for (const ExtractStats& s : eb.stats) extract_stats->add(s);
  }
  if (normal_stats)
    for (const SplineChoices& c : buffers.choices) normal_stats->add(c.stats);
}

}  // namespace

bool estimated_in_box_sweep(const NormalOptions& opt) {
  return opt.method == Estimator::Central || opt.method == Estimator::Auto;
}

void extract_box_with_normals(const Grid& grid, const Classes& cls, float iso, CellBox box, const NormalOptions& opt,
                              Mesh& out, ExtractWorkspace& ws, PointGradientCache& cache, NormalStats* normal_stats) {
  box = clamp_cells(grid, box);
  if (!estimated_in_box_sweep(opt) || box.empty()) {
    extract_box(grid, cls, iso, box, out, ws);
    out.normals.resize(out.keys.size());
    estimate_normals(grid, cls, iso, out.keys, out.normals, opt, normal_stats);
    return;
  }
  std::vector<std::uint8_t> marks;
  detail::sweep_cells(grid, cls, iso, box, out, ws, nullptr,
                      point_gradient_visitor(grid, cls, iso, opt, box, out, cache, normal_stats,
                                             normal_stats ? &marks : nullptr));
}

namespace {

// Spline, edge-trilinear and LSN: the sweep's visitor adds each cell's terms
// into per-slab sums (make_visitor(mesh, sums, box)); finish(sums, v, key, stats)
// turns a vertex's sums into its normal.
template <class MakeVisitor, class Finish>
void cell_term_normals(const Grid& grid, const Classes& cls, float iso, int threads, bool counts_cells, Mesh& out,
                       ExtractNormalsBuffers& buffers, ExtractStats* extract_stats, NormalStats* normal_stats,
                       MakeVisitor&& make_visitor, Finish&& finish) {
  const CellBox all = all_cells(grid);
  if (all.empty()) {
    out.clear();
    return;
  }
  ExtractBuffers& eb = buffers.extract;
  const int slabs = detail::slab_count(threads, all.hi[2]);
  eb.workspaces.resize(std::size_t(std::max(1, threads)));
  buffers.parts.resize(std::size_t(slabs));
  for (CellTermSums& s : buffers.parts) {
    s.counts_cells = counts_cells;
    if (!counts_cells) s.seen = {};
    clear_sums(s);
  }
  if (slabs == 1) {
    out.clear();
    CellTermSums& sums = buffers.parts[0];
    if (const std::size_t v = detail::reserve_for_sweep(grid, cls, all, out, false)) sums.reserve(v);
    detail::sweep_cells(grid, cls, iso, all, out, eb.workspaces[0], extract_stats, make_visitor(out, sums, all));
    sums.resize(out.keys.size());
    finish_normals(sums, out, threads, normal_stats, finish);
    if (normal_stats) normal_stats->add(sums.stats);
    return;
  }
  detail::extract_slabs(grid, cls, iso, threads, slabs, eb, false, [&](std::size_t s, int, const CellBox& b) {
    return make_visitor(eb.parts[s], buffers.parts[s], b);
  });
  detail::find_shared_plane_vertices(grid, threads, slabs, eb);
  const std::vector<std::size_t> vbase = detail::stitch_slabs(threads, slabs, eb, out, true);
  if (extract_stats)
    for (const ExtractStats& s : eb.stats) extract_stats->add(s);

  // A vertex two slabs share is slab s-1's; it takes the terms slab s's cells
  // (all above its plane) gave it. Slab s writes only into slab s-1's sums,
  // at plane vertices slab s-1 no longer touches, so slabs run in parallel.
  parallel_for(std::size_t(slabs), threads, [&](std::size_t s, int) {
    buffers.parts[s].resize(eb.parts[s].keys.size());
  });
  parallel_for(std::size_t(slabs), threads, [&](std::size_t s, int) {
    if (s == 0) return;
    const CellTermSums& p = buffers.parts[s];
    CellTermSums& prev = buffers.parts[s - 1];
    auto add = [](Vec3& into, std::uint8_t& n_into, const Vec3& from, std::uint8_t n_from) {
      if (!n_from) return;
      into = n_into ? into + from : from;
      n_into = std::uint8_t(n_into + n_from);
    };
    for (std::size_t v = 0; v < eb.ownership[s].split; ++v) {  // shared vertices are among the first
      const std::int64_t own = eb.local[s][v];
      if (own >= 0) continue;
      const std::size_t f = std::size_t(~own);
      add(prev.below[f], prev.n_below[f], p.below[v], p.n_below[v]);
      add(prev.above[f], prev.n_above[f], p.above[v], p.n_above[v]);
      prev.undefined[f] |= p.undefined[v];
      if (counts_cells) prev.seen[f] = std::uint8_t(prev.seen[f] + p.seen[v]);
    }
  });
  // Then every slab's own vertices, straight into place (stitch_slabs sized out.normals).
  std::vector<OwnLines<NormalStats>> part_stats(static_cast<std::size_t>(slabs));
  parallel_for(std::size_t(slabs), threads, [&](std::size_t s, int) {
    const CellTermSums& p = buffers.parts[s];
    const Mesh& m = eb.parts[s];
    NormalStats local;  // stored once: the counters of two workers share a line
    for (std::size_t v = 0; v < p.below.size(); ++v) {
      const std::int64_t own = detail::own_index(eb, s, v);
      if (own < 0) continue;
      out.normals[vbase[s] + std::size_t(own)] = direction_to_f(finish(p, v, m.keys[v], local));
    }
    static_cast<NormalStats&>(part_stats[s]) = local;
  });
  if (normal_stats)
    for (int s = 0; s < slabs; ++s) {
      normal_stats->add(part_stats[std::size_t(s)]);
      normal_stats->add(buffers.parts[std::size_t(s)].stats);
    }
}

}  // namespace

void extract_with_normals(const Grid& grid, const Classes& cls, float iso, const NormalOptions& opt, int threads,
                          Mesh& out, ExtractNormalsBuffers& buffers, ExtractStats* extract_stats,
                          NormalStats* normal_stats) {
  if (!cell_terms(opt)) {
    point_gradient_normals(grid, cls, iso, opt, threads, out, buffers, extract_stats, normal_stats);
    return;
  }
  if (opt.method == Estimator::Lsn) {
    const double h = grid.min_spacing(), eps = 1e-12 * h * h;  // lsn()'s
    cell_term_normals(
        grid, cls, iso, threads, true, out, buffers, extract_stats, normal_stats,
        [&](const Mesh& m, CellTermSums& sums, const CellBox& box) {
          return LsnCellTerms{grid, iso, opt, m, sums, eps, box_has_values(grid, cls, box, 0)};
        },
        [&](const CellTermSums& s, std::size_t v, std::uint64_t key, NormalStats& st) {
          return finish_lsn(grid, cls, iso, opt, s, v, key, st);
        });
    return;
  }
  const bool count = normal_stats != nullptr;
  const double* h = opt.tet_unit_average ? nullptr : grid.spacing.data();  // see term()
  const std::array<double, 3> inv_h{exact_inverse(grid.spacing[0]), exact_inverse(grid.spacing[1]),
                                    exact_inverse(grid.spacing[2])};
  if (box_has_values(grid, cls, all_cells(grid), 0)) {
    if (opt.tet_unit_average)
      last_cell_spline_normals<true>(grid, cls, iso, opt, threads, out, buffers, inv_h.data(), extract_stats, normal_stats);
    else
      last_cell_spline_normals<false>(grid, cls, iso, opt, threads, out, buffers, inv_h.data(), extract_stats, normal_stats);
    return;
  }
  cell_term_normals(
      grid, cls, iso, threads, false, out, buffers, extract_stats, normal_stats,
      [&](const Mesh& m, CellTermSums& sums, const CellBox& box) {
        return SplineCellTerms{grid, iso, opt, m, sums, count, box_has_values(grid, cls, box, 0)};
      },
      [&](const CellTermSums& s, std::size_t v, std::uint64_t, NormalStats& st) {
        const Vec3 m = mean_term(s, v, h, inv_h.data());
        ++st.vertices;
        if (!(dot(m, m) > 0) || !std::isfinite(m.x + m.y + m.z)) ++st.undefined;
        return m;
      });
}

}  // namespace isostream
