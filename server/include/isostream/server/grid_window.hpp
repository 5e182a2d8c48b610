// grid_window.hpp: a LiveSurface that holds a window of a larger grid (a
// cluster shard's owned bricks plus ghost layer, cluster/shard_map.hpp)
// and speaks the larger grid's coordinates at its edges. Writes come in as
// boxes of the whole grid and are clipped to the window; brick changes go
// out with whole-grid brick indices, brick coordinates and vertex keys.
// World positions need no translation: the window's Grid::first is `lo`.
#pragma once
#include <optional>
#include <span>
#include <vector>

#include "isostream/grid.hpp"
#include "isostream/server/live_surface.hpp"

namespace isostream::server {

struct GridWindow {
  Index3 whole_dims{0, 0, 0};  // samples of the whole grid
  Index3 lo{0, 0, 0};          // whole-grid index of the window's sample (0, 0, 0); a multiple of the brick size
  int brick = 0;
};

// The part of the whole-grid `box` inside a window of `dims` samples at
// `w.lo`: that part in whole-grid coordinates and in window coordinates;
// nullopt when they do not meet.
struct WindowPart {
  PointBox whole, local;
};
std::optional<WindowPart> window_part(const GridWindow& w, const Index3& dims, const PointBox& box);

// Samples of `part` (which lies inside `box`) copied out of `samples`, the
// values of `box` in x-fastest order (a window's share of a frame, a
// gateway's piece of one).
std::vector<float> crop_samples(const PointBox& box, std::span<const float> samples, const PointBox& part);

// Writes the part of a whole-grid box (samples x fastest) that lies in the
// window into `surface`. Returns how many samples changed.
std::size_t write_window(LiveSurface& surface, const GridWindow& w, const PointBox& box, std::span<const float> samples,
                         std::int64_t now_ms);

// A change of `surface` (a window at `w`) in whole-grid terms.
void to_whole(const GridWindow& w, const LiveSurface& surface, BrickChange& c);

}  // namespace isostream::server
