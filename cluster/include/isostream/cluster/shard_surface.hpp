// shard_surface.hpp: one shard's part of the surface. A LiveSurface over the
// shard's window (owned bricks plus ghost layer, shard_map.hpp) that
// extracts only the owned bricks and speaks whole-grid coordinates: writes
// take boxes of the whole grid, and the meshes it returns carry whole-grid
// brick indices, brick coordinates and vertex keys, with world positions
// computed from whole-grid indices (Grid::first). So a subscriber cannot
// tell a shard's brick from the single daemon's.
#pragma once
#include <span>
#include <vector>

#include "isostream/cluster/shard_map.hpp"
#include "isostream/server/grid_window.hpp"
#include "isostream/server/live_surface.hpp"

namespace isostream::cluster {

// A shard's window of the whole grid: isostream::crop_grid (grid.hpp).
using isostream::crop_grid;

// The GridWindow of shard k's window, and the owned bricks in the window's
// brick coordinates (for LiveSurface::extract_only).
server::GridWindow grid_window(const ShardMap& map, int shard, int ghost);
BrickRange owned_in_window(const ShardMap& map, int shard, int ghost);

class ShardSurface {
 public:
  // `window` is crop_grid(whole grid, shard_window(map, shard, ghost)) for
  // ghost = ghost_bricks(map, missing), or any grid of that shape and first.
  // Throws std::invalid_argument when the map is invalid (check_shard_map)
  // or the window has the wrong shape.
  ShardSurface(ShardMap map, int shard, Grid window, float iso, NormalOptions options, server::MissingOptions missing = {},
               int threads = 1);

  const ShardMap& map() const { return map_; }
  int shard() const { return shard_; }
  const BrickRange& owned() const { return map_.shards[std::size_t(shard_)]; }
  const PointBox& window() const { return window_; }
  const server::GridWindow& grid_window() const { return grid_window_; }
  server::LiveSurface& surface() { return surface_; }
  const server::LiveSurface& surface() const { return surface_; }

  // Writes the part of a whole-grid box that lies in the window; `samples`
  // are the box's values, x fastest. Returns how many samples changed.
  std::size_t write(const PointBox& box, std::span<const float> samples, std::int64_t now_ms = 0);

  // LiveSurface::remesh() of the owned bricks, in whole-grid terms.
  std::vector<server::BrickChange> remesh(int threads);

 private:
  ShardMap map_;
  int shard_;
  PointBox window_;
  server::GridWindow grid_window_;
  server::LiveSurface surface_;
};

}  // namespace isostream::cluster
