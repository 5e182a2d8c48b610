// shard_surface.cpp: the window's translation to and from whole-grid terms.
#include "isostream/cluster/shard_surface.hpp"

#include <stdexcept>

namespace isostream::cluster {

namespace {
const ShardMap& checked(const ShardMap& map, int shard) {
  if (const std::string why = check_shard_map(map); !why.empty()) throw std::invalid_argument("bad shard map: " + why);
  if (shard < 0 || shard >= int(map.shards.size()))
    throw std::invalid_argument("shard " + std::to_string(shard) + " is not in the map of " +
                                std::to_string(map.shards.size()) + " shards");
  return map;
}

Grid checked_window(Grid window, const PointBox& box) {
  for (int a = 0; a < 3; ++a)
    if (window.dims[a] != box.size[a] || window.first[a] != box.lo[a])
      throw std::invalid_argument("the shard's window grid has the wrong shape or position");
  return window;
}
}  // namespace

server::GridWindow grid_window(const ShardMap& map, int shard, int ghost) {
  return {map.dims, shard_window(map, shard, ghost).lo, map.brick};
}

BrickRange owned_in_window(const ShardMap& map, int shard, int ghost) {
  const BrickRange w = window_bricks(map, shard, ghost);
  BrickRange r = map.shards.at(std::size_t(shard));
  for (int a = 0; a < 3; ++a) {
    r.lo[a] -= w.lo[a];
    r.hi[a] -= w.lo[a];
  }
  return r;
}

ShardSurface::ShardSurface(ShardMap map, int shard, Grid window, float iso, NormalOptions options,
                           server::MissingOptions missing, int threads)
    : map_(checked(map, shard)),
      shard_(shard),
      window_(shard_window(map_, shard, ghost_bricks(map_, missing))),
      grid_window_(cluster::grid_window(map_, shard, ghost_bricks(map_, missing))),
      surface_(checked_window(std::move(window), window_), iso, options, map_.brick, missing, threads) {
  const BrickRange owned = owned_in_window(map_, shard, ghost_bricks(map_, missing));
  surface_.extract_only(owned.lo, owned.hi);
}

std::size_t ShardSurface::write(const PointBox& box, std::span<const float> samples, std::int64_t now_ms) {
  return server::write_window(surface_, grid_window_, box, samples, now_ms);
}

std::vector<server::BrickChange> ShardSurface::remesh(int threads) {
  std::vector<server::BrickChange> out = surface_.remesh(threads);
  for (server::BrickChange& c : out) server::to_whole(grid_window_, surface_, c);
  return out;
}

}  // namespace isostream::cluster
