// LiveSurface without sockets: the union of brick meshes equals a full
// extraction after any sequence of writes; only changed bricks are reported.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "isostream/fields.hpp"
#include "isostream/random.hpp"
#include "isostream/server/live_surface.hpp"
#include "support/mesh_compare.hpp"
#include "support/random_frames.hpp"

namespace iso {
namespace {

struct Mirror {
  std::map<int, Mesh> bricks;
  void apply(const server::BrickChange& u) {
    if (u.removed) bricks.erase(u.brick);
    else bricks[u.brick] = u.mesh;
  }
  Mesh merged() const {
    Mesh m;
    for (auto& [k, b] : bricks) append_merged(m, b);
    return m;
  }
};

void random_write(server::LiveSurface& s, Grid& mirror, std::uint64_t seed, int frame) {
  const test::RandomBox r = test::random_box(mirror, seed, std::uint64_t(frame));
  s.write(r.box, r.values);
}

TEST(LiveSurface, UnionOfBricksEqualsFullExtractionAfterRandomWrites) {
  for (Estimator e : {Estimator::Spline, Estimator::Lsn, Estimator::Central, Estimator::EdgeTrilinear}) {
    SCOPED_TRACE(std::string(estimator_name(e)));
    NormalOptions opt;
    opt.method = e;
    Grid g = sample_field(Field::SixPeaks, 30);
    Grid mirror = g;
    server::LiveSurface s(g, 0, opt, 7);
    Mirror m;
    for (auto& u : s.remesh(2)) m.apply(u);
    ASSERT_TRUE(test::same_surface(m.merged(), test::full_mesh(mirror, 0, opt)));
    for (int round = 0; round < 6; ++round) {
      for (int f = 0; f < 5; ++f) random_write(s, mirror, 77 + std::uint64_t(e), round * 5 + f);
      for (auto& u : s.remesh(round % 2 + 1)) m.apply(u);
      ASSERT_TRUE(test::same_surface(m.merged(), test::full_mesh(mirror, 0, opt))) << "round " << round;
    }
  }
}

TEST(LiveSurface, ExactlyTheBricksThatReadAChangedSampleAreDirty) {
  Grid g = sample_field(Field::Sphere, 33);  // 32 cells per axis, bricks of 8
  server::LiveSurface s(g, 0, NormalOptions{}, 8);
  s.remesh(1);
  auto write_one = [&](int x, int y, int z, float v) {
    s.write({{x, y, z}, {1, 1, 1}}, std::vector<float>{v});
    return s.dirty_count();
  };
  // Interior of a brick: cells [p-2, p+1] stay in brick 1 on every axis.
  EXPECT_EQ(write_one(12, 12, 12, 5.0f), 1u);
  s.remesh(1);
  // Point 9: cells 7..10 span bricks 0 and 1 on each axis -> 8 bricks.
  EXPECT_EQ(write_one(9, 12, 12, 5.0f), 2u);
  s.remesh(1);
  EXPECT_EQ(write_one(9, 9, 9, 5.0f), 8u);
  s.remesh(1);
  // Point 15: cells 13..16 -> bricks 1 and 2.
  EXPECT_EQ(write_one(15, 12, 12, 5.0f), 2u);
  s.remesh(1);
  // Writing the same value again changes nothing.
  EXPECT_EQ(write_one(15, 12, 12, 5.0f), 0u);
}

TEST(LiveSurface, UnchangedMeshesAreNotReported) {
  Grid g = sample_field(Field::Sphere, 33);
  server::LiveSurface s(g, 0, NormalOptions{}, 8);
  const auto first = s.remesh(1);
  EXPECT_EQ(first.size(), s.nonempty_bricks());
  // A sample far from the surface, in a brick with no triangles: the brick is
  // re-extracted but nothing is reported (its mesh is still empty).
  s.write({{0, 0, 0}, {1, 1, 1}}, std::vector<float>{7.0f});
  EXPECT_EQ(s.dirty_count(), 1u);
  EXPECT_TRUE(s.remesh(1).empty());
  // Moving the surface reports the brick with a newer version.
  const std::size_t p = g.index(16, 16, 27);  // just inside the sphere's top
  const float v = g.values[p];
  s.write({{16, 16, 27}, {1, 1, 1}}, std::vector<float>{v - 0.3f});
  const auto u = s.remesh(1);
  ASSERT_FALSE(u.empty());
  for (auto& b : u) EXPECT_GE(b.version, 2u);
}

TEST(LiveSurface, EmptiedBricksAreReportedRemoved) {
  Grid g = sample_field(Field::Sphere, 17);
  server::LiveSurface s(g, 0, NormalOptions{}, 8);
  s.remesh(1);
  const auto n = s.nonempty_bricks();
  ASSERT_GT(n, 0u);
  // Everything outside the sphere: no surface at all.
  std::vector<float> all(g.size(), 1.0f);
  s.write({{0, 0, 0}, g.dims}, all);
  const auto u = s.remesh(1);
  EXPECT_EQ(u.size(), n);
  for (auto& b : u) EXPECT_TRUE(b.removed);
  EXPECT_EQ(s.nonempty_bricks(), 0u);
}

}  // namespace
}  // namespace iso
