// grid.cpp: grid construction, classification and edge-vertex placement.
#include "isostream/grid.hpp"

#include <algorithm>
#include <cmath>

#include "isostream/mc_table.hpp"

namespace iso {

double Grid::min_spacing() const { return std::min({spacing[0], spacing[1], spacing[2]}); }

Grid make_grid(Index3 dims, std::array<double, 3> spacing, std::array<double, 3> origin) {
  Grid g;
  g.dims = dims;
  g.spacing = spacing;
  g.origin = origin;
  g.values.assign(g.size(), 0.0f);
  g.valid.assign(g.size(), true);
  return g;
}

Classes classify(const Grid& grid, float iso) {
  Classes c;
  const std::size_t n = grid.size();
  c.known.assign(n, false);
  c.below.assign(n, false);
  for (std::size_t p = 0; p < n; ++p) {
    const float v = grid.values[p];
    if (!grid.valid.get(p) || !std::isfinite(v)) continue;
    c.known.set(p, true);
    if (v < iso) c.below.set(p, true);
  }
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

double edge_t(float f0, float f1, float iso) {
  return (double(iso) - double(f0)) / (double(f1) - double(f0));
}

Vec3 edge_vertex(const Grid& grid, std::size_t p0, int axis, float iso) {
  const Index3 c = grid.coords(p0);
  const double t = edge_t(grid.values[p0], grid.values[p0 + grid.stride(axis)], iso);
  Vec3 x = grid.position(c[0], c[1], c[2]);
  x[axis] += t * grid.spacing[axis];
  return x;
}

}  // namespace iso
