// shard_map.cpp: bisection, validation and the window arithmetic of shard_map.hpp.
#include "isostream/cluster/shard_map.hpp"

#include <algorithm>
#include <stdexcept>

namespace isostream::cluster {

namespace {
std::string brick_name(const Index3& b) {
  return "(" + std::to_string(b[0]) + ", " + std::to_string(b[1]) + ", " + std::to_string(b[2]) + ")";
}

// Cuts `box` into `n` boxes, appended to `out` in order.
void bisect(const BrickRange& box, int n, std::vector<BrickRange>& out) {
  if (n == 1) {
    out.push_back(box);
    return;
  }
  int axis = 0;
  for (int a = 1; a < 3; ++a)
    if (box.hi[a] - box.lo[a] > box.hi[axis] - box.lo[axis]) axis = a;
  const int len = box.hi[axis] - box.lo[axis];
  const int n1 = n / 2, n2 = n - n1;
  // Each half must hold at least as many bricks as shards it gets.
  const long long layer = box.count() / len;
  int cut = int(((long long)len * n1 * 2 + n) / (2 * n));  // rounded
  cut = std::max(cut, int((n1 + layer - 1) / layer));
  cut = std::min(cut, len - int((n2 + layer - 1) / layer));
  if (cut < 1 || cut >= len) throw std::invalid_argument("cannot cut");
  BrickRange a = box, b = box;
  a.hi[axis] = box.lo[axis] + cut;
  b.lo[axis] = box.lo[axis] + cut;
  bisect(a, n1, out);
  bisect(b, n2, out);
}
}  // namespace

Index3 ShardMap::bricks() const {
  Index3 n{0, 0, 0};
  if (brick < 1) return n;
  for (int a = 0; a < 3; ++a) n[a] = std::max(0, (dims[a] - 1 + brick - 1) / brick);
  return n;
}

ShardMap make_shard_map(const Index3& dims, int brick, int shards) {
  if (shards < 1) throw std::invalid_argument("a cluster needs at least 1 shard (got " + std::to_string(shards) + ")");
  if (brick < 1) throw std::invalid_argument("brick size must be at least 1 (got " + std::to_string(brick) + ")");
  for (int a = 0; a < 3; ++a)
    if (dims[a] < 2) throw std::invalid_argument("grid needs at least 2 samples per axis");
  ShardMap map;
  map.dims = dims;
  map.brick = brick;
  const Index3 nb = map.bricks();
  const BrickRange all{{0, 0, 0}, nb};
  const std::string why = "the grid's " + std::to_string(nb[0]) + "x" + std::to_string(nb[1]) + "x" +
                          std::to_string(nb[2]) + " bricks of " + std::to_string(brick) +
                          " cannot be split into " + std::to_string(shards) + " shards";
  if (all.count() < shards) throw std::invalid_argument(why + " (fewer bricks than shards)");
  try {
    bisect(all, shards, map.shards);
  } catch (const std::invalid_argument&) {
    throw std::invalid_argument(why + " of whole-brick boxes");
  }
  return map;
}

std::string check_shard_map(const ShardMap& map) {
  if (map.brick < 1) return "brick size must be at least 1";
  for (int a = 0; a < 3; ++a)
    if (map.dims[a] < 2) return "grid needs at least 2 samples per axis";
  if (map.shards.empty()) return "the map has no shards";
  const Index3 nb = map.bricks();
  for (std::size_t k = 0; k < map.shards.size(); ++k) {
    const BrickRange& r = map.shards[k];
    for (int a = 0; a < 3; ++a) {
      if (r.lo[a] >= r.hi[a]) return "shard " + std::to_string(k) + " owns no bricks";
      if (r.lo[a] < 0 || r.hi[a] > nb[a])
        return "shard " + std::to_string(k) + " reaches outside the grid's bricks " + brick_name({0, 0, 0}) + " to " +
               brick_name({nb[0] - 1, nb[1] - 1, nb[2] - 1});
    }
  }
  // Overlaps: box against box, so the message names both shards.
  for (std::size_t i = 0; i < map.shards.size(); ++i)
    for (std::size_t j = i + 1; j < map.shards.size(); ++j) {
      const BrickRange &a = map.shards[i], &b = map.shards[j];
      Index3 lo{}, hi{};
      bool meet = true;
      for (int d = 0; d < 3; ++d) {
        lo[d] = std::max(a.lo[d], b.lo[d]);
        hi[d] = std::min(a.hi[d], b.hi[d]);
        meet = meet && lo[d] < hi[d];
      }
      if (meet)
        return "shards " + std::to_string(i) + " and " + std::to_string(j) + " both own brick " + brick_name(lo);
    }
  // No overlaps, so the boxes cover the grid exactly when their counts add up.
  long long covered = 0;
  for (const BrickRange& r : map.shards) covered += r.count();
  if (covered == BrickRange{{0, 0, 0}, nb}.count()) return {};
  for (int k = 0; k < nb[2]; ++k)
    for (int j = 0; j < nb[1]; ++j)
      for (int i = 0; i < nb[0]; ++i) {
        const Index3 b{i, j, k};
        if (std::none_of(map.shards.begin(), map.shards.end(), [&](const BrickRange& r) { return r.contains(b); }))
          return "brick " + brick_name(b) + " belongs to no shard";
      }
  return {};
}

int ghost_samples(const server::MissingOptions& missing) {
  const bool fills = missing.policy != MissingPolicy::Hole;
  const int radius = std::clamp(missing.estimate_radius, 0, kMaxEstimateRadius);
  // A history is the residual of a spatial estimate from the data within 2
  // samples (sample_history.hpp): the window reaches 2 further for it.
  const bool histories = missing.policy == MissingPolicy::Estimate && missing.history_frames > 0;
  return 1 + (fills ? estimate_reach(radius) : 0) + (histories ? 2 : 0);
}

int ghost_bricks(const ShardMap& map, const server::MissingOptions& missing) {
  return (ghost_samples(missing) + map.brick - 1) / map.brick;
}

BrickRange window_bricks(const ShardMap& map, int shard, int ghost) {
  const Index3 nb = map.bricks();
  BrickRange w = map.shards.at(std::size_t(shard));
  for (int a = 0; a < 3; ++a) {
    w.lo[a] = std::max(0, w.lo[a] - ghost);
    w.hi[a] = std::min(nb[a], w.hi[a] + ghost);
  }
  return w;
}

PointBox shard_window(const ShardMap& map, int shard, int ghost) {
  const BrickRange w = window_bricks(map, shard, ghost);
  PointBox box;
  for (int a = 0; a < 3; ++a) {
    box.lo[a] = w.lo[a] * map.brick;
    box.size[a] = std::min(map.dims[a] - 1, w.hi[a] * map.brick) + 1 - box.lo[a];
  }
  return box;
}

std::vector<Piece> split_box(const ShardMap& map, int ghost, const PointBox& box) {
  std::vector<Piece> out;
  for (int k = 0; k < int(map.shards.size()); ++k) {
    const PointBox w = shard_window(map, k, ghost);
    Piece p{k, {}};
    bool empty = false;
    for (int a = 0; a < 3; ++a) {
      const int lo = std::max(box.lo[a], w.lo[a]);
      const int hi = std::min(box.lo[a] + box.size[a], w.lo[a] + w.size[a]);
      empty = empty || hi <= lo;
      p.box.lo[a] = lo;
      p.box.size[a] = std::max(0, hi - lo);
    }
    if (!empty) out.push_back(p);
  }
  return out;
}

}  // namespace isostream::cluster
