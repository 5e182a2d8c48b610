// grid_window.cpp: the window's translation to and from whole-grid terms.
#include "isostream/server/grid_window.hpp"

#include <algorithm>
#include <stdexcept>

namespace isostream::server {

std::optional<WindowPart> window_part(const GridWindow& w, const Index3& dims, const PointBox& box) {
  WindowPart p;
  for (int a = 0; a < 3; ++a) {
    const int lo = std::max(box.lo[a], w.lo[a]);
    const int hi = std::min(box.lo[a] + box.size[a], w.lo[a] + dims[a]);
    if (hi <= lo) return std::nullopt;
    p.whole.lo[a] = lo;
    p.whole.size[a] = p.local.size[a] = hi - lo;
    p.local.lo[a] = lo - w.lo[a];
  }
  return p;
}

std::vector<float> crop_samples(const PointBox& box, std::span<const float> samples, const PointBox& part) {
  std::vector<float> out;
  out.reserve(part.count());
  for (int k = 0; k < part.size[2]; ++k)
    for (int j = 0; j < part.size[1]; ++j) {
      const std::size_t row = (std::size_t(part.lo[2] - box.lo[2] + k) * std::size_t(box.size[1]) +
                               std::size_t(part.lo[1] - box.lo[1] + j)) * std::size_t(box.size[0]) +
                              std::size_t(part.lo[0] - box.lo[0]);
      out.insert(out.end(), samples.begin() + std::ptrdiff_t(row),
                 samples.begin() + std::ptrdiff_t(row + std::size_t(part.size[0])));
    }
  return out;
}

std::size_t write_window(LiveSurface& surface, const GridWindow& w, const PointBox& box, std::span<const float> samples,
                         std::int64_t now_ms) {
  if (samples.size() != box.count()) throw std::invalid_argument("a box's samples do not match its size");
  const auto part = window_part(w, surface.grid().dims, box);
  if (!part) return 0;
  if (part->whole.count() == box.count()) return surface.write(part->local, samples, now_ms);
  const std::vector<float> cropped = crop_samples(box, samples, part->whole);
  return surface.write(part->local, cropped, now_ms);
}

void to_whole(const GridWindow& w, const LiveSurface& surface, BrickChange& c) {
  Index3 nb{};
  for (int a = 0; a < 3; ++a) {
    nb[a] = (w.whole_dims[a] - 1 + w.brick - 1) / w.brick;
    c.coords[a] += w.lo[a] / w.brick;
  }
  c.brick = (c.coords[2] * nb[1] + c.coords[1]) * nb[0] + c.coords[0];
  const Grid& g = surface.grid();
  for (std::uint64_t& key : c.mesh.keys) {
    const Index3 p = g.coords(key_point(key));
    const std::size_t whole = (std::size_t(p[2] + w.lo[2]) * std::size_t(w.whole_dims[1]) + std::size_t(p[1] + w.lo[1])) *
                                  std::size_t(w.whole_dims[0]) +
                              std::size_t(p[0] + w.lo[0]);
    key = vertex_key(whole, key_axis(key));
  }
}

}  // namespace isostream::server
