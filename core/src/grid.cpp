// grid.cpp: grid construction, classification and edge-vertex placement.
#include "isostream/grid.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "isostream/mc_table.hpp"
#include "isostream/parallel.hpp"

namespace isostream {

double Grid::min_spacing() const { return std::min({spacing[0], spacing[1], spacing[2]}); }

std::size_t checked_grid_size(const Index3& dims, std::size_t max_samples) {
  const std::string shape = std::to_string(dims[0]) + "x" + std::to_string(dims[1]) + "x" + std::to_string(dims[2]);
  for (int a = 0; a < 3; ++a)
    if (dims[a] < 1) throw std::length_error("grid " + shape + ": every dimension must be at least 1");
  const double n = double(dims[0]) * double(dims[1]) * double(dims[2]);
  if (n > double(max_samples)) {
    char count[32], gib[32];
    std::snprintf(count, sizeof count, "%.4g", n);
    std::snprintf(gib, sizeof gib, "%.4g", n * (4.0 + 3.0 / 8) / double(1ull << 30));
    throw std::length_error("grid " + shape + " has " + count + " samples and would need " + gib +
                            " GiB; the limit is " + std::to_string(max_samples) + " samples");
  }
  return std::size_t(dims[0]) * std::size_t(dims[1]) * std::size_t(dims[2]);
}

Grid make_grid(Index3 dims, std::array<double, 3> spacing, std::array<double, 3> origin) {
  checked_grid_size(dims);
  Grid g;
  g.dims = dims;
  g.spacing = spacing;
  g.origin = origin;
  g.values.assign(g.size(), 0.0f);
  g.valid.assign(g.size(), true);
  return g;
}

Grid crop_grid(const Grid& whole, const PointBox& box) {
  Grid g;
  g.dims = box.size;
  g.spacing = whole.spacing;
  g.origin = whole.origin;
  for (int a = 0; a < 3; ++a) g.first[a] = whole.first[a] + box.lo[a];
  g.values.resize(g.size());
  g.valid.assign(g.size(), false);
  std::size_t q = 0;
  for (int k = 0; k < box.size[2]; ++k)
    for (int j = 0; j < box.size[1]; ++j)
      for (int i = 0; i < box.size[0]; ++i, ++q) {
        const std::size_t p = whole.index(box.lo[0] + i, box.lo[1] + j, box.lo[2] + k);
        g.values[q] = whole.values[p];
        g.valid.set(q, whole.valid.get(p));
      }
  return g;
}

namespace {

// Known and below bits of the samples v[0..count) (count <= 64) for one word.
// Known = finite (x - x == 0 holds exactly for finite x, NaN/inf give NaN);
// below = finite and x < iso. SSE2 is the x86-64 baseline, so the vector
// path needs no -march flag; other targets take the scalar loop.
inline void classify_word(const float* v, std::size_t count, float iso, std::uint64_t& known,
                          std::uint64_t& below) {
  std::uint64_t k = 0, b = 0;
  std::size_t i = 0;
#if defined(__SSE2__)
  const __m128 level = _mm_set1_ps(iso), zero = _mm_setzero_ps();
  for (; i + 4 <= count; i += 4) {
    const __m128 x = _mm_loadu_ps(v + i);
    const __m128 fin = _mm_cmpeq_ps(_mm_sub_ps(x, x), zero);
    const __m128 lt = _mm_and_ps(fin, _mm_cmplt_ps(x, level));
    k |= std::uint64_t(unsigned(_mm_movemask_ps(fin))) << i;
    b |= std::uint64_t(unsigned(_mm_movemask_ps(lt))) << i;
  }
#endif
  for (; i < count; ++i) {
    const float x = v[i];
    const std::uint64_t ok = std::uint64_t(std::isfinite(x));
    k |= ok << i;
    b |= (ok & std::uint64_t(x < iso)) << i;
  }
  known = k;
  below = b;
}

}  // namespace

void classify(const Grid& grid, float iso, Classes& c, int threads) {
  const std::size_t n = grid.size();
  c.known.assign(n, false);
  c.below.assign(n, false);
  auto& known = c.known.words_mutable();
  auto& below = c.below.words_mutable();
  const auto& valid = grid.valid.words();
  const float* v = grid.values.data();
  const std::size_t words = known.size(), chunk = 4096;
  parallel_for((words + chunk - 1) / chunk, threads, [&](std::size_t ch, int) {
    for (std::size_t w = ch * chunk; w < std::min(words, (ch + 1) * chunk); ++w) {
      const std::size_t base = w * 64;
      std::uint64_t k, b;
      classify_word(v + base, std::min<std::size_t>(64, n - base), iso, k, b);
      k &= valid[w];
      known[w] = k;
      below[w] = b & k;
    }
  });
}

Classes classify(const Grid& grid, float iso) {
  Classes c;
  classify(grid, iso, c);
  return c;
}

int cell_case(const Grid& grid, const Classes& cls, int i, int j, int k) {
  int cs = 0;
  for (int c = 0; c < 8; ++c) {
    const std::size_t p = grid.index(i + kCorner[c][0], j + kCorner[c][1], k + kCorner[c][2]);
    if (!cls.known.get(p)) return -1;
    if (cls.below.get(p)) cs |= 1 << c;
  }
  return cs;
}

Vec3 edge_vertex(const Grid& grid, std::size_t p0, int axis, float iso) {
  const Index3 c = grid.coords(p0);
  const double t = edge_t(grid.values[p0], grid.values[p0 + grid.stride(axis)], iso);
  Vec3 x = grid.position(c[0], c[1], c[2]);
  x[axis] += t * grid.spacing[axis];
  return x;
}

}  // namespace isostream
