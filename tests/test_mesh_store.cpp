// MeshStore: replacement by version, removal, and the merged surface.
#include <gtest/gtest.h>

#include "isostream/subscriber/mesh_store.hpp"

namespace isostream {
namespace {

proto::BrickMessage brick(Index3 at, std::uint64_t version, std::vector<std::uint64_t> keys) {
  proto::BrickMessage b;
  b.coords = at;
  b.version = version;
  for (std::size_t i = 0; i < keys.size(); ++i) {
    b.mesh.keys.push_back(keys[i]);
    b.mesh.positions.push_back({float(keys[i]), 0, 0});
    b.mesh.normals.push_back({0, 0, 1});
  }
  b.mesh.triangles = {0, 1, 2};
  return b;
}

TEST(MeshStore, NewerVersionsReplaceOlderOnesAreIgnored) {
  subscriber::MeshStore s;
  EXPECT_TRUE(s.apply(brick({0, 0, 0}, 2, {1, 2, 3})));
  EXPECT_FALSE(s.apply(brick({0, 0, 0}, 2, {7, 8, 9})));  // same version
  EXPECT_FALSE(s.apply(brick({0, 0, 0}, 1, {7, 8, 9})));  // older
  EXPECT_EQ(s.merged().keys, (std::vector<std::uint64_t>{1, 2, 3}));
  EXPECT_TRUE(s.apply(brick({0, 0, 0}, 3, {4, 5, 6})));
  EXPECT_EQ(s.merged().keys, (std::vector<std::uint64_t>{4, 5, 6}));
  EXPECT_EQ(s.bricks(), 1u);
}

TEST(MeshStore, RemovalForgetsTheBrickAndSharedVerticesMergeByKey) {
  subscriber::MeshStore s;
  s.apply(brick({0, 0, 0}, 1, {1, 2, 3}));
  s.apply(brick({1, 0, 0}, 1, {3, 4, 5}));  // key 3 lies on the shared face
  EXPECT_EQ(s.vertices(), 6u);
  EXPECT_EQ(s.triangles(), 2u);
  const Mesh m = s.merged();
  EXPECT_EQ(m.vertex_count(), 5u);
  EXPECT_EQ(m.triangle_count(), 2u);
  proto::BrickMessage gone;
  gone.coords = {0, 0, 0};
  gone.version = 2;
  gone.removed = true;
  EXPECT_TRUE(s.apply(gone));
  EXPECT_EQ(s.bricks(), 1u);
  EXPECT_EQ(s.merged().vertex_count(), 3u);
}

}  // namespace
}  // namespace isostream

#include <set>

#include "isostream/gateway/frame_source.hpp"

namespace isostream {

TEST(GatewayParts, PartsOfAnArrayAreDisjointAndTogetherCoverIt) {
  auto src = gateway::make_field_source(Field::SixPeaks, 40, gateway::Evolution::None, 8);
  const std::size_t tiles = gateway::tile_boxes(src->geometry().dims, 8).size();  // 125
  std::set<std::array<int, 3>> seen;
  for (int part = 1; part <= 3; ++part) {
    gateway::FrameBuilder fb;
    fb.box = 8;
    fb.part = part;
    fb.parts = 3;
    std::set<std::array<int, 3>> mine;
    for (std::uint64_t i = 0; i < 2 * tiles; ++i) {
      const auto f = gateway::build_frame(*src, {}, fb, i, 0, i + 1);
      mine.insert({f.box.lo[0], f.box.lo[1], f.box.lo[2]});
    }
    for (const auto& lo : mine) EXPECT_TRUE(seen.insert(lo).second) << "tile sent by two parts";
  }
  EXPECT_EQ(seen.size(), tiles);
}

}  // namespace isostream
