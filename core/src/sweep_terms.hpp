// sweep_terms.hpp (private to core/src): what the estimators' in-sweep forms
// share: each local edge's corners and sides, the cell visitors' growing
// per-vertex sums, the complete-box test that lets a sweep skip validity
// lookups, a cell's corner values, and the mean of a vertex's cell terms.
// Included by the estimators' headers (spline.hpp, lsn.hpp, gradients.hpp)
// and by extract_normals.cpp, the drivers.
#pragma once
#include <algorithm>
#include <array>
#include <cmath>

#include "isostream/extract_normals.hpp"
#include "isostream/huge_pages.hpp"
#include "isostream/mc_table.hpp"
#include "isostream/mesh.hpp"
#include "isostream/parallel.hpp"
#include "mc_sweep.hpp"

namespace isostream {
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

inline const std::array<EdgeCorners, 12>& edge_corners() {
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
// misses in a 2 MB mask (docs/PERFORMANCE.md, "Why one sweep"). Word tests over
// whole rows, a layer at a time when the box spans the grid's rows: for a
// 256^3 grid one pass over its two masks' 2 x 256 Ki words, per sweep.
inline bool box_has_values(const Grid& g, const Classes& cls, const CellBox& box, int ring) {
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

// 1 / x when x is a power of two whose inverse is a normal double (then
// y * (1 / x) == y / x bit for bit, for every y), else 0.
inline double exact_inverse(double x) {
  int e = 0;
  if (!(x > 0) || !std::isnormal(x) || std::frexp(x, &e) != 0.5) return 0;
  const double r = 1 / x;
  return std::isnormal(r) ? r : 0;
}

// The mean of a vertex's cell terms, below-plane sum first (mean_of_terms).
inline Vec3 mean_term(const CellTermSums& s, std::size_t v, const double* h, const double* inv_h) {
  if (s.undefined[v]) return {};
  return mean_of_terms(s.below[v], s.above[v], s.n_below[v], s.n_above[v], h, inv_h);
}

inline void clear_sums(CellTermSums& s) {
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
}  // namespace isostream
