// Shard maps and the seam: a map covers every brick once, a bad map is named,
// frames split into the pieces each shard needs, and the union of the
// shards' meshes equals one LiveSurface's on the whole grid bit for bit
// (positions, normals, flags, keys, triangles) for every estimator and
// missing-sample policy, with frames that straddle shard boundaries.
#include <gtest/gtest.h>

#include <cstring>
#include <map>

#include "isostream/cluster/shard_map.hpp"
#include "isostream/cluster/shard_surface.hpp"
#include "support/random_frames.hpp"

namespace isostream {
namespace {

using cluster::BrickRange;
using cluster::ShardMap;

TEST(ShardMap, EveryBrickBelongsToExactlyOneShardForEveryCount) {
  for (const Index3 dims : {Index3{33, 33, 33}, Index3{100, 20, 9}, Index3{17, 65, 40}}) {
    for (int n = 1; n <= 12; ++n) {
      const ShardMap map = cluster::make_shard_map(dims, 8, n);
      ASSERT_EQ(map.shards.size(), std::size_t(n));
      EXPECT_EQ(cluster::check_shard_map(map), "") << n << " shards";
      // Balanced within whole brick layers: no shard above twice the mean.
      const Index3 nb = map.bricks();
      const double mean = double(nb[0] * nb[1] * nb[2]) / n;
      for (const BrickRange& r : map.shards) EXPECT_LE(double(r.count()), 2 * mean) << n << " shards";
    }
  }
  // Where the bricks divide evenly, the shards are equal.
  for (int n : {2, 4, 8}) {
    const ShardMap map = cluster::make_shard_map({65, 65, 65}, 8, n);
    for (const BrickRange& r : map.shards) EXPECT_EQ(r.count(), 512 / n);
  }
  {
    {
    }
  }
}

TEST(ShardMap, ACountTheGridCannotBeSplitIntoIsAnErrorNamingTheBricks) {
  try {
    cluster::make_shard_map({17, 17, 9}, 8, 5);  // 2 x 2 x 1 bricks
    FAIL() << "no error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("2x2x1 bricks"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("5 shards"), std::string::npos) << e.what();
  }
  EXPECT_THROW(cluster::make_shard_map({17, 17, 9}, 8, 0), std::invalid_argument);
}

TEST(ShardMap, OverlapsGapsAndOutOfRangeShardsAreNamed) {
  ShardMap map = cluster::make_shard_map({33, 33, 33}, 8, 2);  // 4x4x4 bricks, cut along x
  ASSERT_EQ(map.shards[0].hi[0], 2);
  ShardMap overlap = map;
  overlap.shards[1].lo[0] = 1;
  EXPECT_EQ(cluster::check_shard_map(overlap), "shards 0 and 1 both own brick (1, 0, 0)");
  ShardMap gap = map;
  gap.shards[1].lo[0] = 3;
  EXPECT_EQ(cluster::check_shard_map(gap), "brick (2, 0, 0) belongs to no shard");
  ShardMap outside = map;
  outside.shards[1].hi[2] = 5;
  EXPECT_NE(cluster::check_shard_map(outside).find("shard 1 reaches outside"), std::string::npos);
  ShardMap none = map;
  none.shards.clear();
  EXPECT_EQ(cluster::check_shard_map(none), "the map has no shards");
}

TEST(ShardMap, PiecesAreTheFrameInsideEachWindowAndCoverTheFrame) {
  const ShardMap map = cluster::make_shard_map({40, 36, 30}, 8, 4);
  const int ghost = 1;
  const PointBox box{{10, 3, 5}, {20, 30, 12}};
  const auto pieces = cluster::split_box(map, ghost, box);
  ASSERT_GE(pieces.size(), 2u);
  std::vector<int> seen(box.count(), 0);
  for (const auto& p : pieces) {
    const PointBox w = cluster::shard_window(map, p.shard, ghost);
    for (int a = 0; a < 3; ++a) {
      EXPECT_GE(p.box.lo[a], std::max(w.lo[a], box.lo[a]));
      EXPECT_LE(p.box.lo[a] + p.box.size[a], std::min(w.lo[a] + w.size[a], box.lo[a] + box.size[a]));
    }
    for (int k = 0; k < p.box.size[2]; ++k)
      for (int j = 0; j < p.box.size[1]; ++j)
        for (int i = 0; i < p.box.size[0]; ++i) {
          const int x = p.box.lo[0] + i - box.lo[0], y = p.box.lo[1] + j - box.lo[1], z = p.box.lo[2] + k - box.lo[2];
          ++seen[(std::size_t(z) * box.size[1] + y) * box.size[0] + x];
        }
  }
  for (int v : seen) ASSERT_GE(v, 1);  // every sample goes to some shard
  // The samples of a piece are the frame's at the same points.
  std::vector<float> values(box.count());
  for (std::size_t i = 0; i < values.size(); ++i) values[i] = float(i);
  const auto& p = pieces.back();
  const auto part = cluster::crop_samples(box, values, p.box);
  ASSERT_EQ(part.size(), p.box.count());
  const std::size_t first = (std::size_t(p.box.lo[2] - box.lo[2]) * box.size[1] + (p.box.lo[1] - box.lo[1])) * box.size[0] +
                            (p.box.lo[0] - box.lo[0]);
  EXPECT_EQ(part[0], float(first));
}

TEST(ShardMap, TheGhostLayerIsWhatEstimationNeeds) {
  server::MissingOptions hole;
  hole.policy = MissingPolicy::Hole;
  EXPECT_EQ(cluster::ghost_samples(hole), 1);
  server::MissingOptions est;
  est.policy = MissingPolicy::Estimate;
  est.estimate_radius = 3;
  est.history_frames = 0;
  EXPECT_EQ(cluster::ghost_samples(est), 1 + estimate_reach(3));
  const ShardMap map = cluster::make_shard_map({40, 36, 30}, 4, 4);
  EXPECT_EQ(cluster::ghost_bricks(map, est), 2);
  // A history is the residual of a spatial estimate reading 2 samples around.
  est.history_frames = 8;
  EXPECT_EQ(cluster::ghost_samples(est), 1 + estimate_reach(3) + 2);
  EXPECT_EQ(cluster::ghost_bricks(map, est), 3);
}

// The latest mesh of every brick, as a subscriber holds it.
using BrickMeshes = std::map<int, Mesh>;

void apply(BrickMeshes& held, std::vector<server::BrickChange> changes) {
  for (auto& c : changes) {
    if (c.removed) {
      held.erase(c.brick);
    } else {
      held[c.brick] = std::move(c.mesh);
    }
  }
}

template <class T>
bool same_bits(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

::testing::AssertionResult same_bricks(const BrickMeshes& whole, const BrickMeshes& shards) {
  if (whole.size() != shards.size())
    return ::testing::AssertionFailure() << whole.size() << " bricks on one surface, " << shards.size() << " in the shards";
  std::size_t vertices = 0;
  for (const auto& [b, m] : whole) {
    const auto it = shards.find(b);
    if (it == shards.end()) return ::testing::AssertionFailure() << "brick " << b << " missing from the shards";
    const Mesh& s = it->second;
    if (!same_bits(m.keys, s.keys)) return ::testing::AssertionFailure() << "brick " << b << ": keys differ";
    if (!same_bits(m.positions, s.positions)) return ::testing::AssertionFailure() << "brick " << b << ": positions differ";
    if (!same_bits(m.normals, s.normals)) return ::testing::AssertionFailure() << "brick " << b << ": normals differ";
    if (!same_bits(m.triangles, s.triangles)) return ::testing::AssertionFailure() << "brick " << b << ": triangles differ";
    if (!same_bits(m.flags, s.flags)) return ::testing::AssertionFailure() << "brick " << b << ": flags differ";
    vertices += m.vertex_count();
  }
  return ::testing::AssertionSuccess() << whole.size() << " bricks, " << vertices << " vertices";
}

TEST(ShardSurface, UnionOfFourShardsEqualsOneSurfaceBitForBit) {
  const Index3 dims{41, 34, 29};
  const int brick = 8;
  for (MissingPolicy policy : {MissingPolicy::Hole, MissingPolicy::Estimate, MissingPolicy::Hold}) {
    for (Estimator e : kEstimators) {
      SCOPED_TRACE(std::string(missing_policy_name(policy)) + "/" + std::string(estimator_name(e)));
      server::MissingOptions mo;
      mo.policy = policy;
      mo.hold_ms = 40;
      NormalOptions opt;
      opt.method = e;
      // A starting grid with dropouts, then random boxes across the shard
      // boundaries (up to 14 samples a side, ~11 % dropouts).
      Grid start = make_grid(dims, {0.05, 0.06, 0.07}, {-1.0, -1.1, -0.9});
      for (int k = 0; k < dims[2]; ++k)
        for (int j = 0; j < dims[1]; ++j)
          for (int i = 0; i < dims[0]; ++i) {
            const std::size_t p = start.index(i, j, k);
            start.values[p] = float(field_value(Field::SixPeaks, start.position(i, j, k)));
            if (uniform01(7, 1, p) < 0.08) start.valid.set(p, false);
          }
      const ShardMap map = cluster::make_shard_map(dims, brick, 4);
      const int ghost = cluster::ghost_bricks(map, mo);
      server::LiveSurface whole(start, 0.f, opt, brick, mo);
      std::vector<cluster::ShardSurface> shards;
      for (int k = 0; k < 4; ++k)
        shards.emplace_back(map, k, cluster::crop_grid(start, cluster::shard_window(map, k, ghost)), 0.f, opt, mo);
      BrickMeshes one, many;
      auto remesh_all = [&] {
        apply(one, whole.remesh(1));
        for (auto& s : shards) apply(many, s.remesh(1));
      };
      remesh_all();
      ASSERT_TRUE(same_bricks(one, many)) << "at start";
      Grid mirror = start;
      std::int64_t now = 0;
      int straddling = 0;
      for (int round = 0; round < 4; ++round) {
        for (int f = 0; f < 8; ++f, now += 10) {
          const auto r = test::random_box(mirror, 500 + std::uint64_t(e), std::uint64_t(round * 8 + f), 14);
          whole.write(r.box, r.values, now);
          straddling += cluster::split_box(map, ghost, r.box).size() > 1;
          for (auto& s : shards) s.write(r.box, r.values, now);
        }
        whole.expire_holds(now);
        for (auto& s : shards) s.surface().expire_holds(now);
        remesh_all();
        ASSERT_TRUE(same_bricks(one, many)) << "round " << round;
      }
      EXPECT_GT(straddling, 8);
      if (policy == MissingPolicy::Hold) EXPECT_GT(whole.held_samples(), 0u);
      if (policy != MissingPolicy::Hole) EXPECT_GT(whole.estimated_samples(), 0u);
    }
  }
}

// The ghost layer is needed: with none, the shards' surfaces differ from the
// whole grid's near the seams as soon as estimation reaches across them.
TEST(ShardSurface, WithoutTheGhostLayerTheSeamsDiffer) {
  const Index3 dims{41, 34, 29};
  Grid start = sample_field(Field::SixPeaks, 41);
  start = cluster::crop_grid(start, {{0, 0, 0}, dims});
  for (std::size_t p = 0; p < start.size(); ++p)
    if (uniform01(9, 1, p) < 0.2) start.valid.set(p, false);
  server::MissingOptions mo;
  mo.policy = MissingPolicy::Estimate;
  NormalOptions opt;
  const ShardMap map = cluster::make_shard_map(dims, 8, 2);
  server::LiveSurface whole(start, 0.f, opt, 8, mo);
  BrickMeshes one, many;
  apply(one, whole.remesh(1));
  for (int k = 0; k < 2; ++k) {
    // A window of the owned bricks only (ghost 0): the shard's estimates at
    // the seam lack the samples on the other side.
    const PointBox w = cluster::shard_window(map, k, 0);
    server::LiveSurface part(cluster::crop_grid(start, w), 0.f, opt, 8, mo);
    for (auto& c : part.remesh(1)) {
      for (int a = 0; a < 3; ++a) c.coords[a] += map.shards[std::size_t(k)].lo[a];
      const Index3 nb = map.bricks();
      c.brick = (c.coords[2] * nb[1] + c.coords[1]) * nb[0] + c.coords[0];
      if (!map.shards[std::size_t(k)].contains(c.coords)) continue;
      for (auto& key : c.mesh.keys) {
        const Index3 p = part.grid().coords(key_point(key));
        key = vertex_key(start.index(p[0] + w.lo[0], p[1] + w.lo[1], p[2] + w.lo[2]), key_axis(key));
      }
      many[c.brick] = c.mesh;
    }
  }
  EXPECT_FALSE(same_bricks(one, many));
}

}  // namespace
}  // namespace isostream
