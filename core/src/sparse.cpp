// sparse.cpp: sparse conversion, class derivation, dropouts and noise.
#include "isostream/sparse.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "isostream/random.hpp"

namespace isostream {

namespace {
constexpr std::uint64_t kStreamD1 = 1, kStreamD2 = 2, kStreamNoise = 3;
}

BitMask support_points(const Grid& g, const Classes& cls) {
  BitMask s(g.size(), false);
  for (int k = 0; k < g.dims[2]; ++k)
    for (int j = 0; j < g.dims[1]; ++j)
      for (int i = 0; i < g.dims[0]; ++i) {
        const std::size_t p = g.index(i, j, k);
        if (!cls.known.get(p)) continue;
        const int c[3] = {i, j, k};
        for (int a = 0; a < 3; ++a) {
          if (c[a] + 1 >= g.dims[a]) continue;
          const std::size_t q = p + g.stride(a);
          if (cls.known.get(q) && cls.below.get(p) != cls.below.get(q)) {
            s.set(p, true);
            s.set(q, true);
          }
        }
      }
  return s;
}

SparseGrid sparse_convert(const Grid& full, float iso, float marker) {
  SparseGrid out;
  out.classes = classify(full, iso);
  out.grid = full;
  out.grid.valid = support_points(full, out.classes);
  for (std::size_t p = 0; p < full.size(); ++p)
    if (!out.grid.valid.get(p)) out.grid.values[p] = marker;
  return out;
}

Classes derive_classes(const Grid& g, float iso) {
  Classes c = classify(g, iso);
  // Flood the classes of valid samples into removed neighbours until stable;
  // any valid neighbour of a removed point has the removed point's class.
  std::vector<std::size_t> frontier;
  for (std::size_t p = 0; p < g.size(); ++p)
    if (c.known.get(p)) frontier.push_back(p);
  std::vector<std::size_t> next;
  while (!frontier.empty()) {
    next.clear();
    for (std::size_t p : frontier) {
      const Index3 x = g.coords(p);
      for (int a = 0; a < 3; ++a)
        for (int s = -1; s <= 1; s += 2) {
          const int y = x[a] + s;
          if (y < 0 || y >= g.dims[a]) continue;
          const std::size_t q = s > 0 ? p + g.stride(a) : p - g.stride(a);
          if (c.known.get(q) || g.valid.get(q)) continue;
          c.known.set(q, true);
          c.below.set(q, c.below.get(p));
          next.push_back(q);
        }
    }
    frontier.swap(next);
  }
  return c;
}

SparseGrid dropout_d1(const Grid& full, float iso, double p, std::uint64_t seed) {
  SparseGrid out;
  out.classes = classify(full, iso);
  out.grid = full;
  const BitMask support = support_points(full, out.classes);
  for (std::size_t i = 0; i < full.size(); ++i)
    if (!support.get(i) && uniform01(seed, kStreamD1, i) < p) {
      out.grid.valid.set(i, false);
      out.grid.values[i] = std::numeric_limits<float>::quiet_NaN();
    }
  return out;
}

Grid dropout_d2(const Grid& full, double p, std::uint64_t seed) {
  Grid out = full;
  for (std::size_t i = 0; i < full.size(); ++i)
    if (uniform01(seed, kStreamD2, i) < p) {
      out.valid.set(i, false);
      out.values[i] = std::numeric_limits<float>::quiet_NaN();
    }
  return out;
}

Grid add_noise(const Grid& full, double fraction, std::uint64_t seed) {
  Grid out = full;
  float lo = std::numeric_limits<float>::max(), hi = std::numeric_limits<float>::lowest();
  for (std::size_t i = 0; i < full.size(); ++i)
    if (full.valid.get(i)) { lo = std::min(lo, full.values[i]); hi = std::max(hi, full.values[i]); }
  if (hi < lo) return out;
  const double sigma = fraction * (double(hi) - double(lo));
  for (std::size_t i = 0; i < full.size(); ++i)
    if (full.valid.get(i)) out.values[i] = float(full.values[i] + sigma * gaussian(seed, kStreamNoise, i));
  return out;
}

}  // namespace isostream
