// normals.cpp: the four orientation estimators (see normals.hpp). Every
// sample value is read through `value()`, which checks validity, so a removed
// sample can never leak into a result whatever marker value it holds.
#include "isostream/normals.hpp"

#include <array>
#include <algorithm>
#include <cmath>
#include <vector>

#include "isostream/mc_table.hpp"
#include "isostream/mesh.hpp"
#include "isostream/parallel.hpp"

namespace iso {

void NormalStats::add(const NormalStats& o) {
  vertices += o.vertices;
  undefined += o.undefined;
  cell_incidences += o.cell_incidences;
  ties += o.ties;
  apex_fallbacks += o.apex_fallbacks;
  axis_fallbacks += o.axis_fallbacks;
  zero_perps += o.zero_perps;
}

namespace {

// Read-only view with checked access; coordinates may be out of range.
struct View {
  const Grid& g;
  const Classes& c;
  bool inside(const Index3& x) const {
    return x[0] >= 0 && x[1] >= 0 && x[2] >= 0 && x[0] < g.dims[0] && x[1] < g.dims[1] &&
           x[2] < g.dims[2];
  }
  std::size_t at(const Index3& x) const { return g.index(x[0], x[1], x[2]); }
  bool valid(const Index3& x) const { return inside(x) && g.valid.get(at(x)) && std::isfinite(g.values[at(x)]); }
  double value(const Index3& x) const { return g.values[at(x)]; }  // caller checked valid()
  bool known(const Index3& x) const { return inside(x) && c.known.get(at(x)); }
  bool below(const Index3& x) const { return c.below.get(at(x)); }
};

Index3 step(Index3 x, int axis, int s) {
  x[axis] += s;
  return x;
}

// Local edge id for the cell whose minimum corner is the edge origin minus
// (u along b, v along c): the edge origin sits at offset (u, v) in that cell.
int local_edge_for(int a, int b, int c, int u, int v) {
  int o[3] = {0, 0, 0};
  o[b] = u;
  o[c] = v;
  return local_edge(o[0], o[1], o[2], a);
}

struct EdgeCtx {
  Index3 P, Q;
  int a, b, c;
  double fP, fQ, t;
};

bool make_edge(const View& w, std::uint64_t key, float iso, EdgeCtx& e) {
  const std::size_t p = key_point(key);
  e.a = key_axis(key);
  e.b = (e.a + 1) % 3;
  e.c = (e.a + 2) % 3;
  e.P = w.g.coords(p);
  e.Q = step(e.P, e.a, 1);
  if (!w.valid(e.P) || !w.valid(e.Q)) return false;
  e.fP = w.value(e.P);
  e.fQ = w.value(e.Q);
  if (e.fP == e.fQ) return false;
  e.t = edge_t(float(e.fP), float(e.fQ), iso);
  return true;
}

// ---- central differences (§4) ----
bool grad_at(const View& w, const Index3& x, bool one_sided, Vec3& g) {
  for (int d = 0; d < 3; ++d) {
    const Index3 lo = step(x, d, -1), hi = step(x, d, 1);
    const double h = w.g.spacing[d];
    const bool vl = w.valid(lo), vh = w.valid(hi);
    if (vl && vh) g[d] = (w.value(hi) - w.value(lo)) / (2 * h);
    else if (!one_sided || !w.valid(x)) return false;
    else if (vh && !w.inside(lo)) g[d] = (w.value(hi) - w.value(x)) / h;
    else if (vl && !w.inside(hi)) g[d] = (w.value(x) - w.value(lo)) / h;
    else return false;
  }
  return true;
}

Vec3 central(const View& w, const EdgeCtx& e, const NormalOptions& opt) {
  Vec3 n{};
  if (e.t < 1) {
    Vec3 g;
    if (!grad_at(w, e.P, opt.central_one_sided, g)) return {};
    n += (1 - e.t) * g;
  }
  if (e.t > 0) {
    Vec3 g;
    if (!grad_at(w, e.Q, opt.central_one_sided, g)) return {};
    n += e.t * g;
  }
  return n;
}

// ---- tetrahedral spline (§6) ----
// Gradient of the linear interpolant on corner tetrahedron T_A of the cell
// that extends from the edge by (sb, sc) along (b, c); transverse terms whose
// sample is removed come from the other apex B (§6.6).
Vec3 tet_gradient(const View& w, const EdgeCtx& e, const Index3& A, const Index3& B, int sb, int sc,
                  NormalStats* st, bool& fell_back) {
  Vec3 g{};
  g[e.a] = (e.fQ - e.fP) / w.g.spacing[e.a];
  const int axes[2] = {e.b, e.c};
  const int signs[2] = {sb, sc};
  for (int k = 0; k < 2; ++k) {
    const int d = axes[k], s = signs[k];
    const double h = w.g.spacing[d];
    const Index3 An = step(A, d, s);
    if (w.valid(An)) {
      g[d] = s * (w.value(An) - w.value(A)) / h;
      continue;
    }
    const Index3 Bn = step(B, d, s);
    fell_back = true;
    if (st) ++st->axis_fallbacks;
    if (w.valid(Bn)) g[d] = s * (w.value(Bn) - w.value(B)) / h;
  }
  return g;
}

Vec3 spline(const View& w, const EdgeCtx& e, const NormalOptions& opt, NormalStats* st) {
  const McTable& table = mc_table();
  Vec3 sum{};
  int cells = 0;
  for (int u = 0; u < 2; ++u)
    for (int v = 0; v < 2; ++v) {
      Index3 m = e.P;
      m[e.b] -= u;
      m[e.c] -= v;
      if (m[e.b] < 0 || m[e.c] < 0 || m[e.b] + 1 >= w.g.dims[e.b] || m[e.c] + 1 >= w.g.dims[e.c])
        continue;
      const int cs = cell_case(w.g, w.c, m[0], m[1], m[2]);
      if (cs < 0) continue;
      const int le = local_edge_for(e.a, e.b, e.c, u, v);
      TetChoice ch = table.cases[cs].tet[le];
      if (ch == TetChoice::None) continue;
      const int sb = u ? -1 : 1, sc = v ? -1 : 1;
      bool fell_back = false;
      Vec3 g;
      const bool both = opt.method == Estimator::EdgeTrilinear ||
                        (ch == TetChoice::Tie && opt.tet_tie == TetTie::Average);
      if (ch == TetChoice::Tie && st) ++st->ties;
      if (both) {
        const Vec3 gP = tet_gradient(w, e, e.P, e.Q, sb, sc, st, fell_back);
        const Vec3 gQ = tet_gradient(w, e, e.Q, e.P, sb, sc, st, fell_back);
        const double wq = opt.method == Estimator::EdgeTrilinear ? e.t : 0.5;
        g = (1 - wq) * gP + wq * gQ;
      } else {
        if (ch == TetChoice::Tie)
          ch = (opt.tet_tie == TetTie::Lower || e.t <= 0.5) ? TetChoice::P : TetChoice::Q;
        const bool atP = ch == TetChoice::P;
        g = atP ? tet_gradient(w, e, e.P, e.Q, sb, sc, st, fell_back)
                : tet_gradient(w, e, e.Q, e.P, sb, sc, st, fell_back);
        if (opt.tet_derivative == TetDerivative::Eq8 && opt.method == Estimator::Spline) {
          // Literal Eq. 8: transverse terms damped by (1 - t_apex), factor 1/2.
          const double damp = 1 - (atP ? e.t : 1 - e.t);
          g[e.b] *= damp;
          g[e.c] *= damp;
          g = 0.5 * g;
        }
      }
      if (fell_back && st) ++st->apex_fallbacks;
      if (opt.tet_unit_average) g = normalized(g);
      sum += g;
      ++cells;
    }
  if (st) st->cell_incidences += std::size_t(cells);
  return cells ? (1.0 / cells) * sum : Vec3{};
}

// ---- Locally Supported Normals (§5.2) ----
Vec3 lsn(const View& w, const EdgeCtx& e, float iso, const NormalOptions& opt, NormalStats* st) {
  const std::size_t pP = w.at(e.P);
  const Vec3 V = edge_vertex(w.g, pP, e.a, iso);
  const bool bP = w.below(e.P), bQ = w.below(e.Q);
  // Faces F1..F4 in cyclic order around +e_a: +b, +c, -b, -c.
  const int face_axis[4] = {e.b, e.c, e.b, e.c};
  const int face_sign[4] = {1, 1, -1, -1};
  std::array<Vec3, 4> W;
  std::array<bool, 4> have{};
  auto vertex_between = [&](const Index3& x, const Index3& y, int axis, Vec3& out) {
    if (!w.valid(x) || !w.valid(y)) return false;
    const Index3& lo = x[axis] < y[axis] ? x : y;
    out = edge_vertex(w.g, w.at(lo), axis, iso);
    return true;
  };
  for (int f = 0; f < 4; ++f) {
    const int d = face_axis[f], s = face_sign[f];
    const Index3 Pd = step(e.P, d, s), Qd = step(e.Q, d, s);
    if (!w.known(Pd) || !w.known(Qd)) continue;
    const bool bPd = w.below(Pd), bQd = w.below(Qd);
    const bool ip = bP != bPd, iq = bQ != bQd, ifar = bPd != bQd;
    bool useP;  // W on edge (P, Pd), otherwise on (Q, Qd) or the far edge
    if (ip && iq && ifar) {
      bool isolate_above = opt.lsn_face_rule != LsnFaceRule::IsolateBelow;
      if (opt.lsn_face_rule == LsnFaceRule::Asymptotic) {
        const double fPd = w.valid(Pd) ? w.value(Pd) : 0, fQd = w.valid(Qd) ? w.value(Qd) : 0;
        const double den = e.fP + fQd - e.fQ - fPd;
        if (den != 0) isolate_above = (e.fP * fQd - e.fQ * fPd) / den < iso;
      }
      // Cut off whichever of P, Q is in the isolated class.
      useP = isolate_above ? !bP : bP;
      have[f] = useP ? vertex_between(e.P, Pd, d, W[f]) : vertex_between(e.Q, Qd, d, W[f]);
    } else if (ip) {
      have[f] = vertex_between(e.P, Pd, d, W[f]);
    } else if (iq) {
      have[f] = vertex_between(e.Q, Qd, d, W[f]);
    } else {
      have[f] = vertex_between(Pd, Qd, e.a, W[f]);
    }
  }
  const double sigma = e.fQ > e.fP ? 1 : -1;
  const double h = w.g.min_spacing();
  const double eps = 1e-12 * h * h;
  Vec3 sum{};
  int cells = 0;
  for (int i = 0; i < 4; ++i) {
    const int j = (i + 1) % 4;
    if (!have[i] || !have[j]) continue;
    Vec3 n = cross(W[i] - V, W[j] - V);
    if (sigma * n[e.a] < 0) n = -1.0 * n;
    ++cells;
    const double len = norm(n);
    if (len <= eps) {
      if (st) ++st->zero_perps;
      continue;
    }
    sum += opt.lsn_average == LsnAverage::Unit ? (1.0 / len) * n : n;
  }
  if (st) st->cell_incidences += std::size_t(cells);
  if (opt.lsn_average == LsnAverage::Unit) return normalized(sum);
  return cells ? (1.0 / cells) * sum : Vec3{};
}

}  // namespace

Vec3 estimate_normal(const Grid& grid, const Classes& cls, float iso, std::uint64_t key,
                     const NormalOptions& opt, NormalStats* st) {
  const View w{grid, cls};
  EdgeCtx e;
  Vec3 n{};
  if (make_edge(w, key, iso, e)) {
    switch (opt.method) {
      case Estimator::Central: n = central(w, e, opt); break;
      case Estimator::Lsn: n = lsn(w, e, iso, opt, st); break;
      case Estimator::Spline:
      case Estimator::EdgeTrilinear: n = spline(w, e, opt, st); break;
    }
  }
  if (st) {
    ++st->vertices;
    if (!(norm(n) > 0) || !std::isfinite(n.x + n.y + n.z)) ++st->undefined;
  }
  return n;
}

void estimate_normals(const Grid& grid, const Classes& cls, float iso,
                      std::span<const std::uint64_t> keys, std::span<Vec3f> out,
                      const NormalOptions& opt, NormalStats* st) {
  for (std::size_t i = 0; i < keys.size(); ++i)
    out[i] = to_f(estimate_normal(grid, cls, iso, keys[i], opt, st));
}

void estimate_mesh_normals(const Grid& grid, const Classes& cls, float iso, Mesh& mesh,
                           const NormalOptions& opt, int threads, NormalStats* st) {
  const std::size_t n = mesh.keys.size();
  mesh.normals.resize(n);
  const std::size_t chunk = 4096;
  const std::size_t chunks = (n + chunk - 1) / chunk;
  std::vector<NormalStats> part(chunks);
  parallel_for(chunks, threads, [&](std::size_t c, int) {
    const std::size_t lo = c * chunk, hi = std::min(n, lo + chunk);
    for (std::size_t i = lo; i < hi; ++i)
      mesh.normals[i] = to_f(estimate_normal(grid, cls, iso, mesh.keys[i], opt, &part[c]));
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
  }
  return "?";
}

std::optional<Estimator> parse_estimator(std::string_view s) {
  for (Estimator e : {Estimator::Central, Estimator::Lsn, Estimator::Spline, Estimator::EdgeTrilinear})
    if (s == estimator_name(e)) return e;
  return std::nullopt;
}

}  // namespace iso
