// shard_map.hpp: how a cluster splits one grid over N shard daemons.
//
// A shard owns a box of whole bricks (a brick is the unit of meshing:
// brick_size cells per axis, LiveSurface's bricks). It publishes only the
// meshes of the bricks it owns, and it keeps, beside them, a ghost layer of
// samples: every sample its owned bricks' meshes can read, directly or
// through estimation. Then each shard computes its bricks' meshes from
// exactly the samples the whole grid would, and the union of the shards'
// meshes is the single daemon's surface, bit for bit (ALGORITHMS.md §14).
//
// Ghost width, derived (the halo argument of live_surface.hpp): a brick's
// mesh is its cells', the cells with minimum corner m in the brick; MC and
// every normal estimator read surface-grid samples within m-1..m+2 per
// axis, so the owned cells [c0, c1) read surface samples [c0-1, c1+1]. A
// surface sample is data, or an estimate that reads data within
// R = estimate_reach(radius) (missing.hpp; R = 0 with MissingPolicy::Hole).
// So the shard needs the data within 1 + R samples of its owned cells on
// every side. The window is widened to whole bricks (ghost_bricks) so its
// bricks are the grid's bricks and brick indices translate by an offset.
//
// Public face: ShardMap, make_shard_map, check_shard_map, ghost_samples,
// shard_window, split_box. All are pure functions of the map.
#pragma once
#include <span>
#include <string>
#include <vector>

#include "isostream/grid.hpp"
#include "isostream/server/grid_window.hpp"
#include "isostream/server/live_surface.hpp"

namespace isostream::cluster {

// Bricks [lo, hi) per axis, in brick coordinates.
struct BrickRange {
  Index3 lo{0, 0, 0};
  Index3 hi{0, 0, 0};
  long long count() const {
    return (long long)(hi[0] - lo[0]) * (hi[1] - lo[1]) * (hi[2] - lo[2]);
  }
  bool contains(const Index3& b) const {
    for (int a = 0; a < 3; ++a)
      if (b[a] < lo[a] || b[a] >= hi[a]) return false;
    return true;
  }
};

struct ShardMap {
  Index3 dims{0, 0, 0};           // samples of the whole grid
  int brick = 0;                  // cells per brick edge
  std::vector<BrickRange> shards; // shard k owns shards[k]
  // Bricks per axis of the whole grid (LiveSurface::brick_counts()).
  Index3 bricks() const;
};

// The grid's bricks cut into `shards` boxes by recursive bisection: the box
// with more shards to place is halved along its longest axis (in bricks),
// in proportion to the shards each half gets, so shards differ by at most
// about one brick layer. Throws std::invalid_argument naming the problem when
// shards < 1, brick < 1, the grid has fewer than 2 samples on an axis, or
// the bricks cannot be cut into that many non-empty boxes.
ShardMap make_shard_map(const Index3& dims, int brick, int shards);

// Empty when `map` is valid: at least one shard, every brick of the grid in
// exactly one shard, every range non-empty and inside the grid. Otherwise
// the first problem, naming the shards and the brick ("shards 0 and 2 both
// own brick (3, 0, 1)", "brick (0, 4, 0) belongs to no shard").
std::string check_shard_map(const ShardMap& map);

// Samples of data around the owned cells that the owned meshes read (above),
// and that many samples rounded up to whole bricks.
int ghost_samples(const server::MissingOptions& missing);
int ghost_bricks(const ShardMap& map, const server::MissingOptions& missing);

// The bricks shard k keeps (owned plus ghost_bricks on every side, clipped
// to the grid), and the samples they span: [lo * brick, hi * brick] per
// axis, clipped to the grid (a brick's cells read one sample past it).
BrickRange window_bricks(const ShardMap& map, int shard, int ghost);
PointBox shard_window(const ShardMap& map, int shard, int ghost);

// The part of `box` each shard needs: box intersected with each shard's
// window, for the shards where that is not empty, in shard order.
struct Piece {
  int shard = 0;
  PointBox box;
};
std::vector<Piece> split_box(const ShardMap& map, int ghost, const PointBox& box);

// A piece's samples: server::crop_samples (grid_window.hpp).
using server::crop_samples;

}  // namespace isostream::cluster
