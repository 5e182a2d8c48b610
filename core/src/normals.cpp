// normals.cpp: orientation estimators for Marching Cubes vertices on grids
// with missing samples (see normals.hpp for the list and options).
//
// Every estimator answers for one vertex, on the grid edge P -> Q = P + e_a
// with P the lower endpoint and t its interpolation parameter, and reads only
// the 2x3x3 block of samples around that edge (load_edge gathers it once with
// its validity and class bits), so a missing sample can never leak in.
//
//  central  Central differences at P and Q, (f(x+h) - f(x-h)) / 2h per axis,
//           blended (1-t, t) along the edge (ALGORITHMS.md §4). Undefined
//           when any of the needed neighbours is missing.
//  lsn      Nielson's Locally Supported Normals (ALGORITHMS.md §5; G. M. Nielson,
//           "Dual Marching Cubes" line of work): the virtual triangles between
//           the vertex and the crossings on the four faces around the edge,
//           their unit normals averaged.
//  spline   B. Wood and T. S. Newman, tetrahedral-spline orientation for
//           sparse grids ("Isosurface Orientation Estimation in Sparse
//           Grids Using Tetrahedral Splines"): in each cell around the edge the
//           MC table names the corner tetrahedron (at P or Q) the vertex's
//           triangles lie in; the gradient of the linear Bézier interpolant on
//           that tetrahedron is exact along the edge and one-sided across it
//           (ALGORITHMS.md §6.2-6.4); cells are averaged (§6.5); a missing transverse
//           sample is taken from the other apex (§6.6).
//  edge-trilinear  the gradients at both apexes blended by t (§6.5 variant).
//  auto     central where both neighbours have a value, else one-sided,
//           else the spline's term, per endpoint and per axis, blended
//           (1-t, t). Always defined where the surface is: should the blend
//           vanish (central differences can cancel), the spline normal is
//           used, whose edge-axis component (fQ - fP)/h is never zero; failing
//           that (no cell around the edge has all eight corners known, which
//           Marching Cubes never produces) the edge direction.
#include "isostream/normals.hpp"

#include <array>
#include <algorithm>
#include <cmath>
#include <vector>

#include "isostream/mc_table.hpp"
#include "isostream/mesh.hpp"
#include "isostream/parallel.hpp"
#include "lsn.hpp"
#include "spline.hpp"

namespace isostream {

void NormalStats::add(const NormalStats& o) {
  vertices += o.vertices;
  undefined += o.undefined;
  cell_incidences += o.cell_incidences;
  ties += o.ties;
  apex_fallbacks += o.apex_fallbacks;
  axis_fallbacks += o.axis_fallbacks;
  zero_perps += o.zero_perps;
  spline_terms += o.spline_terms;
}

namespace {

// The samples an estimator may read around a vertex's edge (P, Q = P + e_a),
// gathered once: block[ia][ib][ic] is the point P + ia e_a + (ib-1) e_b +
// (ic-1) e_c, with (a, b, c) a cyclic axis triple. Each point has flags
// (inside the grid, class known, below, value valid) and, where valid, its
// value. Every estimator below reads only this block (central adds the two
// points beyond P and Q along a), so a removed sample can never leak into a
// result whatever marker value it holds.
constexpr std::uint8_t kInside = 1, kKnown = 2, kBelow = 4, kValid = 8;

struct Edge {
  std::size_t p = 0;
  Index3 P{};
  int a = 0, b = 0, c = 0;
  std::ptrdiff_t sa = 0, sb = 0, sc = 0;
  double fP = 0, fQ = 0, t = 0;
  std::uint8_t flag[2][3][3];        // every entry written by load_edge
  double value[2][3][3];             // meaningful only where flag has kValid
  std::uint32_t inside_bits = 0, known_bits = 0, below_bits = 0;  // bit ia*9 + ib*3 + ic
};

// Linear index -> (x, y, z) without integer division: a double reciprocal
// and one correction step are exact for every grid this code can hold.
struct CoordDecoder {
  std::size_t nx, nxy;
  double inv_nx, inv_nxy;
  explicit CoordDecoder(const Grid& g)
      : nx(std::size_t(g.dims[0])), nxy(std::size_t(g.dims[0]) * std::size_t(g.dims[1])),
        inv_nx(1.0 / double(nx)), inv_nxy(1.0 / double(nxy)) {}
  static std::size_t div(std::size_t p, std::size_t d, double inv) {
    std::size_t q = std::size_t(double(p) * inv);
    while (q * d > p) --q;
    while ((q + 1) * d <= p) ++q;
    return q;
  }
  Index3 operator()(std::size_t p) const {
    const std::size_t z = div(p, nxy, inv_nxy), r = p - z * nxy, y = div(r, nx, inv_nx);
    return {int(r - y * nx), int(y), int(z)};
  }
};

// `Classes`: load class bits at all; `Corners`: also for the 8 block points
// off both axes b and c (only the spline's cell cases need them). Templates
// on the edge axis and both switches, so every offset and choice below is a
// compile-time constant. Class and validity bits near a surface are close to
// random, so they are combined arithmetically, never branched on: a branch
// per sample mispredicted about half the time and cost more than the loads.
template <int A, bool Classes_, bool Corners>
bool load_edge_axis(const Grid& g, const Classes& cls, const CoordDecoder& dec, std::size_t p, float iso, Edge& e) {
  constexpr int B = (A + 1) % 3, C = (A + 2) % 3;
  e.p = p;
  e.a = A;
  e.b = B;
  e.c = C;
  e.P = dec(p);
  if (e.P[A] + 1 >= g.dims[A]) return false;
  e.sa = std::ptrdiff_t(g.stride(A));
  e.sb = std::ptrdiff_t(g.stride(B));
  e.sc = std::ptrdiff_t(g.stride(C));
  const float* v = g.values.data();
  const std::uint64_t* K = cls.known.words().data();
  const std::uint64_t* Bl = cls.below.words().data();
  const std::uint64_t* Vd = g.valid.words().data();
  const bool inb[3] = {e.P[B] > 0, true, e.P[B] + 1 < g.dims[B]};
  const bool inc[3] = {e.P[C] > 0, true, e.P[C] + 1 < g.dims[C]};
  std::uint32_t inside = 0, known = 0, below = 0;
  for (int ib = 0; ib < 3; ++ib)
    for (int ic = 0; ic < 3; ++ic) {
      const bool corner = ib != 1 && ic != 1;
      const bool want_class = Classes_ && (Corners || !corner);
      if (!(inb[ib] && inc[ic])) {  // off the grid: rare, and the same for the whole row
        e.flag[0][ib][ic] = e.flag[1][ib][ic] = 0;
        continue;
      }
      const std::ptrdiff_t off = (ib - 1) * e.sb + (ic - 1) * e.sc;
      for (int ia = 0; ia < 2; ++ia) {
        const int bit = ia * 9 + ib * 3 + ic;
        const std::size_t q = std::size_t(std::ptrdiff_t(p) + ia * e.sa + off);
        const std::size_t w = q >> 6, sh = q & 63;
        const std::uint32_t kb = want_class ? std::uint32_t((K[w] >> sh) & 1u) : 0u;
        const std::uint32_t bb = kb & std::uint32_t((Bl[w] >> sh) & 1u);
        std::uint32_t vb = 0;
        if (!corner) {
          const float x = v[q];
          vb = std::uint32_t((Vd[w] >> sh) & 1u) & finite_bit(x);
          e.value[ia][ib][ic] = x;  // meaningful only where kValid is set
        }
        e.flag[ia][ib][ic] = std::uint8_t(kInside | kb * kKnown | bb * kBelow | vb * kValid);
        inside |= 1u << bit;
        known |= kb << bit;
        below |= bb << bit;
      }
    }
  e.inside_bits = inside;
  e.known_bits = known;
  e.below_bits = below;
  if (!(e.flag[0][1][1] & kValid) || !(e.flag[1][1][1] & kValid)) return false;
  e.fP = e.value[0][1][1];
  e.fQ = e.value[1][1][1];
  if (e.fP == e.fQ) return false;
  e.t = edge_t(float(e.fP), float(e.fQ), iso);
  return true;
}

template <int A>
bool load_edge_for(const Grid& g, const Classes& cls, const CoordDecoder& dec, std::size_t p, float iso,
                   bool classes, bool corners, Edge& e) {
  if (!classes) return load_edge_axis<A, false, false>(g, cls, dec, p, iso, e);
  if (!corners) return load_edge_axis<A, true, false>(g, cls, dec, p, iso, e);
  return load_edge_axis<A, true, true>(g, cls, dec, p, iso, e);
}

bool load_edge(const Grid& g, const Classes& cls, const CoordDecoder& dec, std::uint64_t key, float iso,
               bool classes, bool corners, Edge& e) {
  const std::size_t p = key_point(key);
  if (p >= g.size()) return false;
  switch (key_axis(key)) {
    case 0: return load_edge_for<0>(g, cls, dec, p, iso, classes, corners, e);
    case 1: return load_edge_for<1>(g, cls, dec, p, iso, classes, corners, e);
    default: return load_edge_for<2>(g, cls, dec, p, iso, classes, corners, e);
  }
}

// Per (axis a, cell u along b, cell v along c): block index of each cell
// corner, and the local MC edge id of the vertex's edge in that cell.
struct CellTables {
  std::uint8_t bit[3][2][2][8];   // block bit of each cell corner
  std::uint32_t mask[3][2][2];    // all 8 corner bits
  std::int8_t edge[3][2][2];
};

const CellTables& cell_tables() {
  static const CellTables t = [] {
    CellTables x{};
    for (int a = 0; a < 3; ++a) {
      const int b = (a + 1) % 3, c = (a + 2) % 3;
      for (int u = 0; u < 2; ++u)
        for (int v = 0; v < 2; ++v) {
          for (int k = 0; k < 8; ++k) {
            const int bit = kCorner[k][a] * 9 + (1 - u + kCorner[k][b]) * 3 + (1 - v + kCorner[k][c]);
            x.bit[a][u][v][k] = std::uint8_t(bit);
            x.mask[a][u][v] |= 1u << bit;
          }
          int o[3] = {0, 0, 0};
          o[b] = u;
          o[c] = v;
          x.edge[a][u][v] = std::int8_t(local_edge(o[0], o[1], o[2], a));
        }
    }
    return x;
  }();
  return t;
}

Vec3 block_position(const Grid& g, const Edge& e, int ia, int ib, int ic) {
  Index3 x = e.P;
  x[e.a] += ia;
  x[e.b] += ib - 1;
  x[e.c] += ic - 1;
  return g.position(x[0], x[1], x[2]);
}

// Vertex on the grid edge from block point L (lower end) along `axis` to U;
// the same arithmetic as edge_vertex(), so positions agree bit for bit.
Vec3 block_vertex(const Grid& g, const Edge& e, const int L[3], const int U[3], int axis, float iso) {
  Vec3 x = block_position(g, e, L[0], L[1], L[2]);
  const double t = edge_t(float(e.value[L[0]][L[1]][L[2]]), float(e.value[U[0]][U[1]][U[2]]), iso);
  x[axis] += t * g.spacing[axis];
  return x;
}

// ---- neighbours of an edge end, shared by central and auto ----
// The sample one step beyond end `ia` along the edge axis (P - e_a for
// ia = 0, Q + e_a for ia = 1): it lies outside the block.
struct Beyond {
  bool inside = false, valid = false;
  double f = 0;
};
Beyond beyond_end(const Grid& g, const Edge& e, int ia) {
  Beyond r;
  const int far = e.P[e.a] + (ia ? 2 : -1);
  r.inside = far >= 0 && far < g.dims[e.a];
  if (r.inside) {
    const std::size_t q = std::size_t(std::ptrdiff_t(e.p) + (ia ? 2 : -1) * e.sa);
    r.valid = g.valid.get(q) && std::isfinite(g.values[q]);
    r.f = g.values[q];
  }
  return r;
}

// The two neighbours of end `ia` across the edge, along b (k = 0) or c (k = 1).
struct Across {
  int axis;
  std::uint8_t lo, hi;  // block flags
  double vlo, vhi;      // meaningful where the flag has kValid
};
Across across(const Edge& e, int ia, int k) {
  if (k == 0) return {e.b, e.flag[ia][0][1], e.flag[ia][2][1], e.value[ia][0][1], e.value[ia][2][1]};
  return {e.c, e.flag[ia][1][0], e.flag[ia][1][2], e.value[ia][1][0], e.value[ia][1][2]};
}

// ---- central differences (§4) ----
// Central, auto and the spline are templates on the edge axis A (= e.a) and
// keep gradients in plain arrays indexed by constants: a Vec3 written through
// a run-time axis index and then read whole stalls on store forwarding.
using D3 = std::array<double, 3>;

template <int A>
bool grad_at(const Grid& g, const Edge& e, int ia, bool one_sided, D3& out) {
  constexpr int B = (A + 1) % 3, C = (A + 2) % 3;
  {
    const double h = g.spacing[A];
    const double self = ia ? e.fQ : e.fP, other = ia ? e.fP : e.fQ;
    const Beyond far = beyond_end(g, e, ia);
    const double lo = ia ? other : far.f, hi = ia ? far.f : other;
    if (far.valid) out[A] = (hi - lo) / (2 * h);
    else if (one_sided && !far.inside) out[A] = ia ? (self - other) / h : (other - self) / h;
    else return false;
  }
  const double self = ia ? e.fQ : e.fP;
  auto term = [&](const Across& n, double& o) {
    const double h = g.spacing[std::size_t(n.axis)];
    if ((n.lo & kValid) && (n.hi & kValid)) o = (n.vhi - n.vlo) / (2 * h);
    else if (!one_sided) return false;
    else if ((n.hi & kValid) && !(n.lo & kInside)) o = (n.vhi - self) / h;
    else if ((n.lo & kValid) && !(n.hi & kInside)) o = (self - n.vlo) / h;
    else return false;
    return true;
  };
  return term(across(e, ia, 0), out[B]) && term(across(e, ia, 1), out[C]);
}

template <int A>
Vec3 central_axis(const Grid& g, const Edge& e, const NormalOptions& opt) {
  Vec3 n{};
  if (e.t < 1) {
    D3 gr;
    if (!grad_at<A>(g, e, 0, opt.central_one_sided, gr)) return {};
    n += (1 - e.t) * Vec3{gr[0], gr[1], gr[2]};
  }
  if (e.t > 0) {
    D3 gr;
    if (!grad_at<A>(g, e, 1, opt.central_one_sided, gr)) return {};
    n += e.t * Vec3{gr[0], gr[1], gr[2]};
  }
  return n;
}

Vec3 central(const Grid& g, const Edge& e, const NormalOptions& opt) {
  switch (e.a) {
    case 0: return central_axis<0>(g, e, opt);
    case 1: return central_axis<1>(g, e, opt);
    default: return central_axis<2>(g, e, opt);
  }
}

// ---- tetrahedral spline (§6) ----
// Gradient of the linear interpolant on corner tetrahedron T_A (A = P for
// ia = 0, Q for ia = 1) of the cell that extends from the edge by (sb, sc);
// a transverse term whose sample is removed comes from the other apex (§6.6).
// A template on the edge axis A (= e.a), with the result in a plain array:
// a Vec3 written through a run-time axis index and then read whole stalls on
// store forwarding, which cost more than the arithmetic.
template <int A>
[[gnu::always_inline]] inline std::array<double, 3> tet_gradient(const Grid& g, const Edge& e, int ia, int sb, int sc,
                                                                 NormalStats* st, bool& fell_back) {
  constexpr int B = (A + 1) % 3, C = (A + 2) % 3;
  std::array<double, 3> r{0, 0, 0};
  r[A] = (e.fQ - e.fP) / g.spacing[A];
  const double fA = ia ? e.fQ : e.fP, fB = ia ? e.fP : e.fQ;
  auto across = [&](int s, int ib, int ic, double h) __attribute__((always_inline)) {
    return detail::apex_difference(s, e.flag[ia][ib][ic] & kValid, e.value[ia][ib][ic], fA,
                                   e.flag[1 - ia][ib][ic] & kValid, e.value[1 - ia][ib][ic], fB, st, fell_back) /
           h;
  };
  r[B] = across(sb, 1 + sb, 1, g.spacing[B]);
  r[C] = across(sc, 1, 1 + sc, g.spacing[C]);
  return r;
}

template <int A>
Vec3 spline_axis(const Grid& g, const Edge& e, const NormalOptions& opt, NormalStats* st) {
  const McTable& table = mc_table();
  const CellTables& ct = cell_tables();
  Vec3 sum{};
  int cells = 0;
  for (int u = 0; u < 2; ++u)
    for (int v = 0; v < 2; ++v) {
      const std::uint32_t m = ct.mask[A][u][v];
      if ((e.inside_bits & e.known_bits & m) != m) continue;  // cell outside or with an unknown corner
      int cs = 0;
      const std::uint8_t* bits = ct.bit[A][u][v];
      for (int k = 0; k < 8; ++k) cs |= int((e.below_bits >> bits[k]) & 1u) << k;
      TetChoice ch = table.cases[std::size_t(cs)].tet[std::size_t(ct.edge[A][u][v])];
      if (ch == TetChoice::None) continue;
      const int sb = u ? -1 : 1, sc = v ? -1 : 1;
      bool fell_back = false;
      const std::array<double, 3> gr = detail::combine_tet_gradients<A>(opt, ch, e.t, st, [&](int ia) __attribute__((always_inline)) {
        return tet_gradient<A>(g, e, ia, sb, sc, st, fell_back);
      });
      if (fell_back && st) ++st->apex_fallbacks;
      Vec3 term{gr[0], gr[1], gr[2]};
      if (opt.tet_unit_average) term = normalized(term);
      sum += term;
      ++cells;
    }
  if (st) st->cell_incidences += std::size_t(cells);
  return cells ? (1.0 / cells) * sum : Vec3{};
}

Vec3 spline(const Grid& g, const Edge& e, const NormalOptions& opt, NormalStats* st) {
  switch (e.a) {
    case 0: return spline_axis<0>(g, e, opt, st);
    case 1: return spline_axis<1>(g, e, opt, st);
    default: return spline_axis<2>(g, e, opt, st);
  }
}

// ---- auto: central / one-sided / spline per endpoint and axis ----
// `e` is gathered without the class bits of the block's eight corner points:
// only the spline term needs them, and where every sample has a value
// (most vertices) it is never asked for; `with_corners` gathers them then.
template <int A, class GatherCorners>
Vec3 auto_axis(const Grid& g, const Edge& e, const NormalOptions& opt, NormalStats* st, GatherCorners& with_corners) {
  constexpr int B = (A + 1) % 3, C = (A + 2) % 3;
  bool have_spline = false;
  Vec3 sp{};
  auto spline_vec = [&]() -> const Vec3& {
    if (!have_spline) {
      NormalOptions so = opt;
      so.method = Estimator::Spline;
      Edge full;
      sp = with_corners(full) ? spline(g, full, so, nullptr) : Vec3{};
      have_spline = true;
    }
    return sp;
  };
  Vec3 n{};
  for (int ia = 0; ia < 2; ++ia) {
    const double w = ia ? e.t : 1 - e.t;
    if (w <= 0) continue;
    D3 gr{0, 0, 0};
    {  // along the edge: P and Q always have values
      const double h = g.spacing[A];
      const Beyond far = beyond_end(g, e, ia);
      if (far.valid) gr[A] = ia ? (far.f - e.fP) / (2 * h) : (e.fQ - far.f) / (2 * h);
      else gr[A] = (e.fQ - e.fP) / h;
    }
    const double self = ia ? e.fQ : e.fP;
    auto term = [&](const Across& n, int axis, double& o) {
      const double h = g.spacing[std::size_t(axis)];
      if ((n.lo & kValid) && (n.hi & kValid)) o = (n.vhi - n.vlo) / (2 * h);
      else if (n.hi & kValid) o = (n.vhi - self) / h;
      else if (n.lo & kValid) o = (self - n.vlo) / h;
      else {
        o = spline_vec()[axis];
        if (st) ++st->spline_terms;
      }
    };
    term(across(e, ia, 0), B, gr[B]);
    term(across(e, ia, 1), C, gr[C]);
    n += w * Vec3{gr[0], gr[1], gr[2]};
  }
  if (norm(n) > 0 && std::isfinite(n.x + n.y + n.z)) return n;
  const Vec3& s = spline_vec();
  if (norm(s) > 0 && std::isfinite(s.x + s.y + s.z)) return s;
  Vec3 dir{};
  dir[A] = e.fQ > e.fP ? 1 : -1;
  return dir;
}

template <class GatherCorners>
Vec3 auto_normal(const Grid& g, const Edge& e, const NormalOptions& opt, NormalStats* st,
                 GatherCorners&& with_corners) {
  switch (e.a) {
    case 0: return auto_axis<0>(g, e, opt, st, with_corners);
    case 1: return auto_axis<1>(g, e, opt, st, with_corners);
    default: return auto_axis<2>(g, e, opt, st, with_corners);
  }
}

// ---- Locally Supported Normals (§5.2) ----
Vec3 lsn(const Grid& g, const Edge& e, float iso, const NormalOptions& opt, NormalStats* st) {
  const int P[3] = {0, 1, 1}, Q[3] = {1, 1, 1};
  const Vec3 V = block_vertex(g, e, P, Q, e.a, iso);
  const bool bP = e.flag[0][1][1] & kBelow, bQ = e.flag[1][1][1] & kBelow;
  // Faces F1..F4 in cyclic order around +e_a: +b, +c, -b, -c.
  const int face_ib[4] = {2, 1, 0, 1}, face_ic[4] = {1, 2, 1, 0};
  const int face_axis[4] = {e.b, e.c, e.b, e.c};
  std::array<Vec3, 4> W;
  std::array<bool, 4> have{};
  for (int f = 0; f < 4; ++f) {
    const int Pd[3] = {0, face_ib[f], face_ic[f]}, Qd[3] = {1, face_ib[f], face_ic[f]};
    const std::uint8_t fPd = e.flag[0][Pd[1]][Pd[2]], fQd = e.flag[1][Qd[1]][Qd[2]];
    if ((fPd & (kInside | kKnown)) != (kInside | kKnown) || (fQd & (kInside | kKnown)) != (kInside | kKnown)) continue;
    const bool bPd = fPd & kBelow, bQd = fQd & kBelow;
    const bool up = f < 2;  // the face lies on the + side: P/Q are the lower endpoints
    auto between = [&](const int X[3], const int Y[3], int axis, bool x_is_lower) {
      const std::uint8_t fx = e.flag[X[0]][X[1]][X[2]], fy = e.flag[Y[0]][Y[1]][Y[2]];
      if (!(fx & kValid) || !(fy & kValid)) return false;
      W[std::size_t(f)] = x_is_lower ? block_vertex(g, e, X, Y, axis, iso) : block_vertex(g, e, Y, X, axis, iso);
      return true;
    };
    const int d = face_axis[f];
    const bool ambiguous = bP != bPd && bQ != bQd && bPd != bQd;
    const bool isolate_above =
        !ambiguous || detail::isolates_above(opt.lsn_face_rule, e.fP, e.fQ,
                                             (fPd & kValid) ? e.value[0][Pd[1]][Pd[2]] : 0,
                                             (fQd & kValid) ? e.value[1][Qd[1]][Qd[2]] : 0, iso);
    switch (detail::face_neighbour(bP, bQ, bPd, bQd, isolate_above)) {
      case detail::FaceEdge::NearP: have[std::size_t(f)] = between(P, Pd, d, up); break;
      case detail::FaceEdge::NearQ: have[std::size_t(f)] = between(Q, Qd, d, up); break;
      case detail::FaceEdge::Far: have[std::size_t(f)] = between(Pd, Qd, e.a, true); break;
    }
  }
  const double sigma = e.fQ > e.fP ? 1 : -1;
  const double h = g.min_spacing();
  const double eps = 1e-12 * h * h;
  // The cells' perps are summed in the order the extraction sweep meets the
  // cells (extract_normals.cpp's LsnCellTerms): those below the point layer
  // of P first, then those in it, row by row, each group from zero, and the
  // groups added last. So the sweep's sums are these bits. Cell i lies
  // between F_i and F_{i+1}: quadrant (+b,+c), (-b,+c), (-b,-c), (+b,-c).
  static constexpr int kOrder[3][4] = {{2, 3, 1, 0}, {2, 1, 3, 0}, {2, 3, 1, 0}};
  static constexpr int kBelowCount[3] = {2, 2, 0};  // a z edge's cells all lie in P's layer
  Vec3 group[2]{};
  int cells[2] = {0, 0};
  for (int o = 0; o < 4; ++o) {
    const int i = kOrder[e.a][o], j = (i + 1) % 4, in = o < kBelowCount[e.a] ? 0 : 1;
    if (!have[std::size_t(i)] || !have[std::size_t(j)]) continue;
    Vec3 n = cross(W[std::size_t(i)] - V, W[std::size_t(j)] - V);
    if (sigma * n[e.a] < 0) n = -1.0 * n;
    ++cells[in];
    const double len = norm(n);
    if (len <= eps) {
      if (st) ++st->zero_perps;
      continue;
    }
    group[in] += opt.lsn_average == LsnAverage::Unit ? (1.0 / len) * n : n;
  }
  if (st) st->cell_incidences += std::size_t(cells[0] + cells[1]);
  return detail::master_perp(group[0], group[1], cells[0], cells[1], opt.lsn_average);
}

}  // namespace

namespace {
Vec3 estimate_one(const Grid& grid, const Classes& cls, const CoordDecoder& dec, float iso, std::uint64_t key,
                  const NormalOptions& opt, NormalStats* st) {
  Edge e;
  Vec3 n{};
  const bool spline_like = opt.method == Estimator::Spline || opt.method == Estimator::EdgeTrilinear;
  if (load_edge(grid, cls, dec, key, iso, opt.method != Estimator::Central, spline_like, e)) {
    switch (opt.method) {
      case Estimator::Central: n = central(grid, e, opt); break;
      case Estimator::Lsn: n = lsn(grid, e, iso, opt, st); break;
      case Estimator::Spline:
      case Estimator::EdgeTrilinear: n = spline(grid, e, opt, st); break;
      case Estimator::Auto:
        n = auto_normal(grid, e, opt, st,
                        [&](Edge& full) { return load_edge(grid, cls, dec, key, iso, true, true, full); });
        break;
    }
  }
  if (st) {
    ++st->vertices;
    if (!(norm(n) > 0) || !std::isfinite(n.x + n.y + n.z)) ++st->undefined;
  }
  return n;
}
}  // namespace

Vec3 estimate_normal(const Grid& grid, const Classes& cls, float iso, std::uint64_t key,
                     const NormalOptions& opt, NormalStats* st) {
  return estimate_one(grid, cls, CoordDecoder(grid), iso, key, opt, st);
}

void estimate_normals(const Grid& grid, const Classes& cls, float iso,
                      std::span<const std::uint64_t> keys, std::span<Vec3f> out,
                      const NormalOptions& opt, NormalStats* st) {
  const CoordDecoder dec(grid);
  for (std::size_t i = 0; i < keys.size(); ++i) out[i] = direction_to_f(estimate_one(grid, cls, dec, iso, keys[i], opt, st));
}

void estimate_mesh_normals(const Grid& grid, const Classes& cls, float iso, Mesh& mesh,
                           const NormalOptions& opt, int threads, NormalStats* st) {
  const std::size_t n = mesh.keys.size();
  mesh.normals.resize(n);
  const std::size_t chunk = 4096;
  const std::size_t chunks = (n + chunk - 1) / chunk;
  std::vector<NormalStats> part(st ? chunks : 0);
  const CoordDecoder dec(grid);
  parallel_for(chunks, threads, [&](std::size_t c, int) {
    const std::size_t lo = c * chunk, hi = std::min(n, lo + chunk);
    // Counted on this worker's stack, stored once: neighbouring chunks' stats
    // share cache lines, and two workers counting into them per vertex would
    // pass the lines back and forth (cache_line.hpp).
    NormalStats local;
    NormalStats* ps = st ? &local : nullptr;
    for (std::size_t i = lo; i < hi; ++i) mesh.normals[i] = direction_to_f(estimate_one(grid, cls, dec, iso, mesh.keys[i], opt, ps));
    if (st) part[c] = local;
  });
  if (st)
    for (const auto& p : part) st->add(p);
}

std::string_view estimator_name(Estimator e) {
  switch (e) {
    case Estimator::Central: return "central";
    case Estimator::Lsn: return "lsn";
    case Estimator::Spline: return "spline";
    case Estimator::EdgeTrilinear: return "edge-trilinear";
    case Estimator::Auto: return "auto";
  }
  return "?";
}

std::optional<Estimator> parse_estimator(std::string_view s) {
  for (Estimator e : kEstimators)
    if (s == estimator_name(e)) return e;
  return std::nullopt;
}

std::vector<std::string> estimator_names() {
  std::vector<std::string> v;
  for (Estimator e : kEstimators) v.emplace_back(estimator_name(e));
  return v;
}

}  // namespace isostream
