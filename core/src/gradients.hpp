// gradients.hpp (private to core/src): central differences and auto in the
// extraction sweep. Their per-vertex forms are normals.cpp's central() and
// auto_normal(); this visitor evaluates the same expressions, so the
// normals are bit-identical (tests compare the two).
#pragma once
#include "sweep_terms.hpp"

namespace isostream {
namespace {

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
inline PointGradientNormals point_gradient_visitor(const Grid& g, const Classes& cls, float iso, const NormalOptions& opt,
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

}  // namespace
}  // namespace isostream
