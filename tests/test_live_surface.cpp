// LiveSurface without sockets: the union of brick meshes equals a full
// extraction after any sequence of writes; only changed bricks are reported.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <map>

#include "isostream/fields.hpp"
#include "isostream/random.hpp"
#include "isostream/sparse.hpp"
#include "isostream/server/live_surface.hpp"
#include "isostream/server/sample_blocks.hpp"
#include "support/mesh_compare.hpp"
#include "support/random_frames.hpp"

namespace isostream {
namespace {

struct Mirror {
  std::map<int, Mesh> bricks;
  void apply(const server::BrickChange& u) {
    ASSERT_TRUE(u.mesh.flags.empty() || u.mesh.flags.size() == u.mesh.vertex_count());
    if (u.removed) bricks.erase(u.brick);
    else bricks[u.brick] = u.mesh;
  }
  Mesh merged() const {
    Mesh m;
    for (auto& [k, b] : bricks) append_merged(m, b);
    return m;
  }
};

// The samples' histories as the state store keeps them: (index, packed).
std::vector<std::pair<std::size_t, std::uint32_t>> histories_of(const server::LiveSurface& s) {
  std::vector<std::pair<std::size_t, std::uint32_t>> out;
  for (std::size_t p = 0; p < s.histories().size(); ++p)
    if (has_history(s.histories()[p])) out.emplace_back(p, s.histories()[p]);
  return out;
}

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

// Random frames into a LiveSurface and a mirror grid; the mirror follows
// the Hold rule itself (a measured sample that drops out keeps its value).
struct PolicyRun {
  server::MissingOptions mo;
  NormalOptions opt;
  Grid mirror;
  BitMask held;
  server::LiveSurface s;
  Mirror m;
  PolicyRun(const Grid& g, server::MissingOptions o, Estimator e)
      : mo(o), opt([e] { NormalOptions n; n.method = e; return n; }()), mirror(g), held(g.size(), false),
        s(g, 0, opt, 7, o) {
    for (auto& u : s.remesh(2)) m.apply(u);
  }
  void frames(std::uint64_t seed, int first, int count, std::int64_t now_ms) {
    for (int f = first; f < first + count; ++f) {
      const Grid before = mirror;
      const test::RandomBox r = test::random_box(mirror, seed, std::uint64_t(f));
      s.write(r.box, r.values, now_ms);
      if (mo.policy != MissingPolicy::Hold) continue;
      for (int k = 0; k < r.box.size[2]; ++k)
        for (int j = 0; j < r.box.size[1]; ++j)
          for (int i = 0; i < r.box.size[0]; ++i) {
            const std::size_t p = mirror.index(r.box.lo[0] + i, r.box.lo[1] + j, r.box.lo[2] + k);
            if (mirror.valid.get(p)) { held.set(p, false); continue; }
            if (!before.valid.get(p)) continue;
            mirror.values[p] = before.values[p];  // held (or still held)
            mirror.valid.set(p, true);
            held.set(p, true);
          }
    }
  }
  void expire_all(std::int64_t now_ms) {
    s.expire_holds(now_ms);
    for (std::size_t p = 0; p < mirror.size(); ++p)
      if (held.get(p)) {
        mirror.valid.set(p, false);
        mirror.values[p] = std::numeric_limits<float>::quiet_NaN();
        held.set(p, false);
      }
  }
  ::testing::AssertionResult matches(int threads) {
    for (auto& u : s.remesh(threads)) m.apply(u);
    // The daemon's histories are state, as its data is: the whole-grid
    // surface is computed from both.
    const Mesh full = test::full_mesh(mirror, 0, opt, mo.policy, mo.estimate_radius,
                                      mo.policy == MissingPolicy::Hold ? &held : nullptr,
                                      s.histories().empty() ? nullptr : s.histories().data());
    const Mesh got = m.merged();
    auto r = test::same_surface(got, full);
    if (!r) return r;
    return test::same_flags(got, full);
  }
};

TEST(LiveSurface, IncrementalEqualsFullUnderEveryMissingPolicy) {
  const Grid g = sample_field(Field::SixPeaks, 30);
  for (MissingPolicy policy : {MissingPolicy::Hole, MissingPolicy::Estimate, MissingPolicy::Hold}) {
    for (Estimator e : {Estimator::Auto, Estimator::Spline}) {
      SCOPED_TRACE(std::string(missing_policy_name(policy)) + "/" + std::string(estimator_name(e)));
      server::MissingOptions mo;
      mo.policy = policy;
      mo.hold_ms = 1000;
      PolicyRun run(g, mo, e);
      ASSERT_TRUE(run.matches(1));
      for (int round = 0; round < 5; ++round) {
        run.frames(300 + std::uint64_t(e), round * 6, 6, 10 * round);
        ASSERT_TRUE(run.matches(round % 2 + 1)) << "round " << round;
        if (policy != MissingPolicy::Hole) {
          // The metric: as many estimated samples as a whole-grid fill makes.
          BitMask est;
          fill_missing(run.mirror, mo.estimate_radius, &est);
          EXPECT_EQ(run.s.estimated_samples(), est.count()) << "round " << round;
        }
      }
      if (policy == MissingPolicy::Hold) {
        EXPECT_GT(run.s.held_samples(), 0u);
        run.expire_all(5000);  // every hold runs out: held samples become estimated
        EXPECT_EQ(run.s.held_samples(), 0u);
        ASSERT_TRUE(run.matches(2)) << "after the holds expired";
      }
      if (policy != MissingPolicy::Hole) {
        EXPECT_GT(run.s.estimated_samples(), 0u);
      }
    }
  }
}

// Space-time estimation (sample_history.hpp), one rule at a time, on a
// frame that covers the whole grid: a sample that drops out is estimated
// from its own last value, moved by as much as its neighbourhood's
// prediction moved; its history ages by one per frame that covers it while
// it is missing and is dropped past history_frames; a measurement clears it.
struct WholeFrames {
  Grid g = sample_field(Field::SixPeaks, 24);
  std::size_t p = g.index(11, 12, 13);
  server::LiveSurface surface(int frames) const {
    server::MissingOptions mo;
    mo.policy = MissingPolicy::Estimate;
    mo.history_frames = frames;
    return server::LiveSurface(g, 0, NormalOptions{}, 8, mo);
  }
  // The field plus `shift`, with sample p lost.
  std::vector<float> frame(float shift, bool lose = true) const {
    std::vector<float> v(g.values.begin(), g.values.end());
    for (float& x : v) x += shift;
    if (lose) v[p] = std::numeric_limits<float>::quiet_NaN();
    return v;
  }
  PointBox all() const { return {{0, 0, 0}, g.dims}; }
};

TEST(LiveSurface, ADroppedSampleIsEstimatedFromItsOwnLastValue) {
  const WholeFrames w;
  server::LiveSurface st = w.surface(4), spatial = w.surface(0);
  for (server::LiveSurface* s : {&st, &spatial}) {
    s->write(w.all(), w.frame(0));
    s->remesh(1);
  }
  const float truth = w.g.values[w.p];
  const float with_history = st.surface_grid().values[w.p], without = spatial.surface_grid().values[w.p];
  EXPECT_TRUE(has_history(st.history(w.p)));
  EXPECT_EQ(st.history_samples(), 1u);
  EXPECT_EQ(spatial.history(w.p), kNoHistory);
  // Its last value, to the packing's precision (2^-15 of the residual) ...
  const double residual = double(truth) - double(without);
  EXPECT_LE(std::abs(with_history - truth), std::abs(residual) * 0x1p-15 + 1e-6) << "residual " << residual;
  // ... where the neighbours alone miss it by the residual.
  EXPECT_GT(std::abs(residual), 1e-4);
}

TEST(LiveSurface, TheNeighboursCarryTheMotionIntoTheEstimate) {
  // The whole field rises by 0.05 a frame while the sample stays lost: the
  // kriging weights sum to one, so its estimate rises with the neighbours
  // and stays on the current field (hold would stay on the first).
  const WholeFrames w;
  server::LiveSurface s = w.surface(8);
  s.write(w.all(), w.frame(0, false));
  for (int f = 1; f <= 4; ++f) {
    s.write(w.all(), w.frame(0.05f * float(f)));
    s.remesh(1);
    const double truth = double(w.g.values[w.p]) + 0.05 * f;
    EXPECT_NEAR(s.surface_grid().values[w.p], truth, 1e-5) << "frame " << f;
    EXPECT_EQ(history_age(s.history(w.p)), unsigned(f - 1));
  }
}

TEST(LiveSurface, AHistoryOlderThanTheBoundIsDroppedAndAMeasurementClearsIt) {
  const WholeFrames w;
  server::LiveSurface s = w.surface(3), spatial = w.surface(0);
  for (server::LiveSurface* t : {&s, &spatial}) t->write(w.all(), w.frame(0, false));
  // Lost in frames 1..5: used while its age is 0..3, dropped in frame 5.
  for (int f = 1; f <= 5; ++f) {
    for (server::LiveSurface* t : {&s, &spatial}) {
      t->write(w.all(), w.frame(0));
      t->remesh(1);
    }
    const bool used = f <= 4;
    EXPECT_EQ(has_history(s.history(w.p)), used) << "frame " << f;
    const bool same = s.surface_grid().values[w.p] == spatial.surface_grid().values[w.p];
    EXPECT_EQ(same, !used) << "frame " << f;
  }
  EXPECT_EQ(s.history_samples(), 0u);
  // Lost again after a measurement: a fresh history; measured: none.
  s.write(w.all(), w.frame(0, false));
  s.write(w.all(), w.frame(0));
  EXPECT_EQ(history_age(s.history(w.p)), 0u);
  EXPECT_TRUE(has_history(s.history(w.p)));
  s.write(w.all(), w.frame(0, false));
  EXPECT_EQ(s.history(w.p), kNoHistory);
  EXPECT_EQ(s.history_samples(), 0u);
}

TEST(LiveSurface, HistoriesAndTheirAgesSurviveTheStoresBlocks) {
  const WholeFrames w;
  server::LiveSurface s = w.surface(8);
  s.write(w.all(), w.frame(0, false));
  s.take_changed_blocks();
  s.write(w.all(), w.frame(0));
  s.write(w.all(), w.frame(0));  // age 1: the block that holds it is written again
  const std::vector<int> changed = s.take_changed_blocks();
  const int block = [&] {
    for (int b = 0; b < s.block_count(); ++b) {
      const PointBox bb = s.block_box(b);
      const Index3 c = w.g.coords(w.p);
      bool in = true;
      for (int a = 0; a < 3; ++a) in = in && c[a] >= bb.lo[a] && c[a] < bb.lo[a] + bb.size[a];
      if (in) return b;
    }
    return -1;
  }();
  EXPECT_NE(std::find(changed.begin(), changed.end(), block), changed.end()) << "an age change is stored";
  Grid restored = field_geometry(Field::SixPeaks, 24);
  server::RestoredSamples samples;
  for (int b = 0; b < s.block_count(); ++b) server::decode_block(server::encode_block(s, b), b, 8, restored, samples);
  ASSERT_EQ(samples.histories.size(), 1u);
  EXPECT_EQ(samples.histories[0].first, w.p);
  EXPECT_EQ(samples.histories[0].second, s.history(w.p));
  EXPECT_EQ(history_age(samples.histories[0].second), 1u);
  EXPECT_FALSE(restored.valid.get(w.p));
  // A surface restored from them estimates the sample as the original does.
  server::MissingOptions mo;
  mo.policy = MissingPolicy::Estimate;
  mo.history_frames = 8;
  server::LiveSurface back(restored, 0, NormalOptions{}, 8, mo);
  back.restore_history(samples.histories);
  back.remesh(1);
  s.remesh(1);
  EXPECT_EQ(back.surface_grid().values[w.p], s.surface_grid().values[w.p]);
}

TEST(LiveSurface, ANarrowerReestimationRegionThanTheDerivedOneBreaksIncrementalEqualsFull) {
  // The re-estimation region is estimate_reach(radius) around each change.
  // With dense dropouts (60 %), estimates chain over both rounds; one
  // sample less than the derived region and some estimate goes stale, so
  // the surface drifts from a full extraction, while the derived region
  // keeps them equal under the same frames.
  const Grid g = dropout_d2(sample_field(Field::SixPeaks, 30), 0.6, 3);
  for (int shrink : {0, 1}) {
    server::MissingOptions mo;
    mo.policy = MissingPolicy::Estimate;
    mo.reestimate_margin = estimate_reach(mo.estimate_radius) - shrink;
    PolicyRun run(g, mo, Estimator::Auto);
    ASSERT_TRUE(run.matches(1));
    bool diverged = false;
    for (int round = 0; round < 8 && !diverged; ++round) {
      run.frames(77, round * 6, 6, 0);
      diverged = !run.matches(2);
    }
    EXPECT_EQ(diverged, shrink == 1) << "region " << mo.reestimate_margin;
  }
}

TEST(LiveSurface, AChangeFarFromAnyDropoutDirtiesNoMoreBricksWithEstimation) {
  Grid g = sample_field(Field::Sphere, 33);
  server::MissingOptions est;
  est.policy = MissingPolicy::Estimate;
  server::LiveSurface hole(g, 0, NormalOptions{}, 8), estimate(g, 0, NormalOptions{}, 8, est);
  hole.remesh(1);
  estimate.remesh(1);
  const std::vector<float> v{5.0f};
  hole.write({{12, 12, 12}, {1, 1, 1}}, v);
  estimate.write({{12, 12, 12}, {1, 1, 1}}, v);
  EXPECT_EQ(hole.dirty_count(), 1u);
  EXPECT_EQ(estimate.dirty_count(), 1u);
}

// A Control (new isovalue and estimator) after frames: every brick that has
// a surface is reported again, each exactly as a surface started on the same
// data with the new settings makes it, and a brick whose surface went away is
// reported removed; the reclassification's thread count changes nothing.
TEST(LiveSurface, AControlRemeshesEveryBrickAsASurfaceStartedWithItsSettingsWould) {
  server::MissingOptions mo;
  mo.policy = MissingPolicy::Estimate;
  const Grid start = dropout_d2(sample_field(Field::SixPeaks, 30), 0.05, 11);
  Grid mirror = start;
  NormalOptions opt;
  opt.method = Estimator::Auto;
  server::LiveSurface s(start, 0, opt, 7, mo);
  Mirror m;
  for (auto& u : s.remesh(1)) m.apply(u);
  for (int f = 0; f < 5; ++f) random_write(s, mirror, 91, f);
  for (auto& u : s.remesh(2)) m.apply(u);
  const struct {
    float iso;
    Estimator e;
    int threads;
  } controls[] = {{0.2f, Estimator::Spline, 1}, {-0.1f, Estimator::Lsn, 2}, {0.05f, Estimator::Auto, 3}};
  for (const auto& c : controls) {
    SCOPED_TRACE(std::string(estimator_name(c.e)) + " iso " + std::to_string(c.iso));
    opt.method = c.e;
    const std::map<int, Mesh> before = m.bricks;
    s.reset_surface(c.iso, opt, c.threads);
    const std::vector<server::BrickChange> changes = s.remesh(c.threads);
    server::LiveSurface fresh(s.grid(), c.iso, opt, 7, mo);
    fresh.restore_history(histories_of(s));  // as a restart restores them
    std::map<int, const Mesh*> want;
    const std::vector<server::BrickChange> fresh_changes = fresh.remesh(1);
    for (const auto& u : fresh_changes) want[u.brick] = &u.mesh;
    std::size_t reported = 0;
    for (const auto& u : changes) {
      if (u.removed) {
        EXPECT_TRUE(before.count(u.brick)) << "brick " << u.brick << " removed but had no surface";
        EXPECT_FALSE(want.count(u.brick)) << "brick " << u.brick << " removed but has a surface";
        continue;
      }
      ++reported;
      ASSERT_TRUE(want.count(u.brick)) << "brick " << u.brick;
      const Mesh& w = *want[u.brick];
      EXPECT_EQ(u.mesh.keys, w.keys) << "brick " << u.brick;
      EXPECT_EQ(u.mesh.triangles, w.triangles) << "brick " << u.brick;
      EXPECT_EQ(u.mesh.flags, w.flags) << "brick " << u.brick;
      ASSERT_EQ(u.mesh.normals.size(), w.normals.size());
      EXPECT_EQ(std::memcmp(u.mesh.positions.data(), w.positions.data(), w.positions.size() * sizeof(Vec3f)), 0);
      EXPECT_EQ(std::memcmp(u.mesh.normals.data(), w.normals.data(), w.normals.size() * sizeof(Vec3f)), 0);
    }
    EXPECT_EQ(reported, want.size()) << "every brick with a surface is reported once more";
    EXPECT_GT(reported, 10u);
    for (auto& u : changes) m.apply(u);
    ASSERT_TRUE(test::same_surface(m.merged(), test::full_mesh(mirror, c.iso, opt, mo.policy, mo.estimate_radius, nullptr,
                                                               s.histories().data())));
  }
}

TEST(LiveSurface, AValidSampleThatIsNotFiniteInTheStartingGridIsMissing) {
  // write() takes a non-finite sample for a dropout; a starting grid (a
  // volume file, a restored state) can mark one valid. It is missing too:
  // estimated with --missing estimate, and the surface is a full pass's.
  Grid g = sample_field(Field::SixPeaks, 24);
  const std::size_t p = g.index(12, 12, 12), q = g.index(5, 17, 9);
  g.values[p] = std::numeric_limits<float>::quiet_NaN();
  g.values[q] = std::numeric_limits<float>::infinity();
  server::MissingOptions mo;
  mo.policy = MissingPolicy::Estimate;
  server::LiveSurface s(g, 0, NormalOptions{}, 8, mo);
  EXPECT_EQ(s.sample_state(p), server::SampleState::Missing);
  EXPECT_EQ(s.sample_state(q), server::SampleState::Missing);
  EXPECT_EQ(s.estimated_samples(), 2u);
  Mirror m;
  for (auto& u : s.remesh(1)) m.apply(u);
  const Mesh full = test::full_mesh(g, 0, NormalOptions{}, mo.policy, mo.estimate_radius, nullptr);
  EXPECT_TRUE(test::same_surface(m.merged(), full));
}

TEST(LiveSurface, AFrameIsReestimatedAsOneBoxHoweverItsChangedSamplesAreSplit) {
  // A frame's box where some samples do not change (dropouts that were
  // dropouts before) arrives as many runs of changed samples; it must be
  // re-estimated once, as one box, and two frames far apart as two. Both
  // stay exact.
  const Grid g = dropout_d2(sample_field(Field::SixPeaks, 40), 0.05, 4);
  server::MissingOptions mo;
  mo.policy = MissingPolicy::Estimate;
  server::LiveSurface s(g, 0, NormalOptions{}, 8, mo);
  Mirror m;
  for (auto& u : s.remesh(1)) m.apply(u);
  Grid now = g;
  auto frame = [&](Index3 lo, float shift) {
    const PointBox box{lo, {8, 8, 8}};
    std::vector<float> v;
    for (int z = 0; z < 8; ++z)
      for (int y = 0; y < 8; ++y)
        for (int x = 0; x < 8; ++x) {
          const std::size_t p = g.index(lo[0] + x, lo[1] + y, lo[2] + z);
          // Every third sample of the first row, and the old dropouts, keep
          // their value: the changed samples come in many runs.
          const bool same = (y == 0 && z == 0 && x % 3 == 1) || !g.valid.get(p);
          v.push_back(same ? now.values[p] : now.values[p] + shift);  // a dropout stays NaN
          if (!same) now.values[p] += shift;
        }
    s.write(box, v);
  };
  frame({10, 10, 10}, 0.25f);
  for (auto& u : s.remesh(1)) m.apply(u);
  EXPECT_EQ(s.last_remesh().fill_boxes, 1u);
  frame({2, 2, 2}, -0.5f);
  frame({28, 28, 28}, 0.5f);
  for (auto& u : s.remesh(1)) m.apply(u);
  EXPECT_EQ(s.last_remesh().fill_boxes, 2u);
  // The surface is still that of a full pass over the grid the frames made.
  const Mesh full = test::full_mesh(now, 0, NormalOptions{}, mo.policy, mo.estimate_radius, nullptr);
  EXPECT_TRUE(test::same_surface(m.merged(), full));
}

}  // namespace
}  // namespace isostream

namespace isostream {
namespace {

TEST(LiveSurface, StoredBlocksGiveBackEverySampleAndItsStateAndOnlyChangedBlocksAreNamed) {
  Grid g = sample_field(Field::SixPeaks, 21);  // 21 = 2 full blocks of 8 and a clipped one per axis
  server::MissingOptions mo;
  mo.policy = MissingPolicy::Hold;
  mo.hold_ms = 1000;
  server::LiveSurface s(g, 0, NormalOptions{}, 8, mo);
  EXPECT_EQ(s.take_changed_blocks().size(), 27u);  // after construction: all of them
  EXPECT_TRUE(s.take_changed_blocks().empty());
  // One sample of the last block drops out and its hold runs out; two of the
  // first drop out later and are still held.
  const float nan = std::numeric_limits<float>::quiet_NaN();
  s.write({{20, 20, 20}, {1, 1, 1}}, std::vector<float>{nan}, 0);
  s.write({{3, 3, 3}, {2, 1, 1}}, std::vector<float>{nan, nan}, 600);
  ASSERT_EQ(s.expire_holds(1200), 1u);
  EXPECT_EQ(s.sample_state(g.index(3, 3, 3)), server::SampleState::Held);
  auto changed = s.take_changed_blocks();
  std::sort(changed.begin(), changed.end());
  EXPECT_EQ(changed, (std::vector<int>{0, 26}));
  // A row that crosses a block boundary names both blocks, and only them.
  s.write({{6, 9, 1}, {4, 1, 1}}, std::vector<float>{1, 2, 3, 4}, 1300);
  changed = s.take_changed_blocks();
  std::sort(changed.begin(), changed.end());
  EXPECT_EQ(changed, (std::vector<int>{3, 4}));

  Grid restored = field_geometry(Field::SixPeaks, 21);
  server::RestoredSamples held;
  for (int b = 0; b < s.block_count(); ++b) server::decode_block(server::encode_block(s, b), b, 8, restored, held);
  EXPECT_EQ(held.held, (std::vector<std::size_t>{g.index(3, 3, 3), g.index(4, 3, 3)}));
  for (std::size_t p = 0; p < g.size(); ++p) {
    ASSERT_EQ(restored.valid.get(p), s.grid().valid.get(p)) << p;
    if (restored.valid.get(p)) ASSERT_EQ(restored.values[p], s.grid().values[p]) << p;
  }
  EXPECT_FALSE(restored.valid.get(g.index(20, 20, 20)));
  EXPECT_THROW(server::decode_block("short", 0, 8, restored, held), std::runtime_error);
}

}  // namespace
}  // namespace isostream
