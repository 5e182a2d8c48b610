// shard_surface.cpp: the window's translation to and from whole-grid terms.
#include "isostream/cluster/shard_surface.hpp"

#include <stdexcept>

namespace isostream::cluster {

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

ShardSurface::ShardSurface(ShardMap map, int shard, Grid window, float iso, NormalOptions options,
                           server::MissingOptions missing, int threads)
    : map_(checked(map, shard)),
      shard_(shard),
      window_(shard_window(map_, shard, ghost_bricks(map_, missing))),
      brick_offset_(window_bricks(map_, shard, ghost_bricks(map_, missing)).lo),
      surface_(checked_window(std::move(window), window_), iso, options, map_.brick, missing, threads) {
  Index3 lo{}, hi{};
  for (int a = 0; a < 3; ++a) {
    lo[a] = owned().lo[a] - brick_offset_[a];
    hi[a] = owned().hi[a] - brick_offset_[a];
  }
  surface_.extract_only(lo, hi);
}

std::size_t ShardSurface::write(const PointBox& box, std::span<const float> samples, std::int64_t now_ms) {
  if (samples.size() != box.count()) throw std::invalid_argument("a box's samples do not match its size");
  PointBox part, local;
  for (int a = 0; a < 3; ++a) {
    const int lo = std::max(box.lo[a], window_.lo[a]);
    const int hi = std::min(box.lo[a] + box.size[a], window_.lo[a] + window_.size[a]);
    if (hi <= lo) return 0;
    part.lo[a] = lo;
    part.size[a] = hi - lo;
    local.lo[a] = lo - window_.lo[a];
    local.size[a] = hi - lo;
  }
  if (part.count() == box.count()) return surface_.write(local, samples, now_ms);
  const std::vector<float> cropped = crop_samples(box, samples, part);
  return surface_.write(local, cropped, now_ms);
}

std::vector<server::BrickChange> ShardSurface::remesh(int threads) {
  std::vector<server::BrickChange> out = surface_.remesh(threads);
  const Index3 nb = map_.bricks();
  const Grid& g = surface_.grid();
  for (server::BrickChange& c : out) {
    for (int a = 0; a < 3; ++a) c.coords[a] += brick_offset_[a];
    c.brick = (c.coords[2] * nb[1] + c.coords[1]) * nb[0] + c.coords[0];
    for (std::uint64_t& key : c.mesh.keys) {
      const Index3 p = g.coords(key_point(key));
      const std::size_t whole = (std::size_t(p[2] + window_.lo[2]) * std::size_t(map_.dims[1]) +
                                 std::size_t(p[1] + window_.lo[1])) * std::size_t(map_.dims[0]) +
                                std::size_t(p[0] + window_.lo[0]);
      key = vertex_key(whole, key_axis(key));
    }
  }
  return out;
}

}  // namespace isostream::cluster
