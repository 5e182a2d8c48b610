// live_surface.hpp: the daemon's model of the world, with no sockets: the
// data grid (measured and held samples), the surface grid Marching Cubes
// reads (the data with missing samples estimated, per the MissingPolicy),
// its classification, and the version and hash of every brick's mesh.
// Frames write samples; a change dirties exactly the bricks whose cells or
// vertex normals can read it; remesh() re-estimates what the change can
// reach, re-extracts the dirty bricks and returns the meshes of the ones that
// changed. It knows nothing of the wire: the daemon's BrickCache encodes
// what remesh() returns.
//
// Halo. A brick's mesh is the triangles of the cells whose minimum corner m
// lies in it. MC reads the cell corners m..m+1; every estimator reads, for a
// vertex on an edge of that cell, samples within m-1..m+2 on each axis
// (spline/LSN/auto: the <= 4 cells around the edge and their face
// neighbours; central: the endpoints' 6-neighbourhoods). So a change of the
// surface grid at p dirties the cells with minimum corner in [p-2, p+1] on
// each axis, and the bricks that hold them. A change of the data at q can
// change surface-grid samples within R = estimate_reach(radius) of q
// (missing.hpp; R = 0 with MissingPolicy::Hole): remesh() first re-estimates
// the samples within R of every changed data sample (reading data within
// 2R; of those, only the estimates that can depend on the change are
// recomputed: round r within 2r of it), then dirties the bricks around each
// sample whose surface value or validity actually changed — exact, so a
// change far from any dropout costs no more than without estimation.
#pragma once
#include <array>
#include <cstdint>
#include <deque>
#include <span>
#include <string>
#include <unordered_map>
#include <vector>

#include "isostream/grid.hpp"
#include "isostream/marching_cubes.hpp"
#include "isostream/missing.hpp"
#include "isostream/normals.hpp"
#include "isostream/sample_history.hpp"

namespace isostream::server {

// One brick whose mesh changed: its new mesh (unit normals, zero where
// undefined; flags when a vertex rests on a held or estimated sample), or
// removed = it has no triangles now.
struct BrickChange {
  int brick = 0;                 // linear brick index
  Index3 coords{0, 0, 0};
  std::uint64_t version = 0;     // per brick, +1 per change
  bool removed = false;
  Mesh mesh;
};

// What a data sample is. Estimated samples are not data: they live in the
// surface grid only.
enum class SampleState : std::uint8_t { Missing = 0, Measured = 1, Held = 2 };

// The data grid in blocks of `edge` samples per axis (the state store's unit
// of writing): how many, and the samples of block b (clipped at the far faces).
Index3 block_counts(const Index3& dims, int edge);
PointBox block_box(const Index3& dims, int edge, int block);

// How many frames a missing sample's history is used for (sample_history.hpp)
// unless told otherwise: docs/RESULTS.md ("Error by the age of a history")
// measures the history still helping at 63 frames on every real volume.
inline constexpr int kDefaultHistoryFrames = 32;

struct MissingOptions {
  MissingPolicy policy = MissingPolicy::Hole;
  int estimate_radius = kDefaultEstimateRadius;
  std::int64_t hold_ms = 5000;   // MissingPolicy::Hold
  // MissingPolicy::Estimate: a sample that drops out keeps its history for
  // this many frames that cover it while it is missing (at most
  // kMaxHistoryAge - 1); 0 = spatial estimation only.
  int history_frames = kDefaultHistoryFrames;
  // How far around a data change samples are re-estimated; -1 = the derived
  // estimate_reach(radius). Only tests set it, to show that a narrower
  // region breaks incremental == full.
  int reestimate_margin = -1;
};

class LiveSurface {
 public:
  // `threads` bounds the start-up work (the whole-grid fill); remesh()
  // takes its own count.
  LiveSurface(Grid grid, float iso, NormalOptions options, int brick_size, MissingOptions missing = {}, int threads = 1);

  // The data: measured and held samples (valid), NaN elsewhere.
  const Grid& grid() const { return grid_; }
  // What Marching Cubes and the estimators read: the data, plus estimates.
  const Grid& surface_grid() const { return fills() ? filled_ : grid_; }
  float iso() const { return iso_; }
  const NormalOptions& options() const { return options_; }
  const MissingOptions& missing() const { return missing_; }
  int brick_size() const { return brick_; }
  Index3 brick_counts() const { return nb_; }

  // Writes a box of samples (x fastest); NaN/Inf = dropout. With
  // MissingPolicy::Hold a measured sample that drops out is held until
  // now_ms + hold_ms. With MissingPolicy::Estimate and history_frames > 0 it
  // keeps a history (sample_history.hpp): a residual that, added to the
  // kriging estimate from the data, gives its last value; each later frame
  // that covers it while it is missing re-bases the residual so that its
  // estimate moves by the kriging-weighted change of the data around it
  // (sample_histories.cpp), and ages it by one; a history older than
  // history_frames is dropped. Returns how many samples changed value or
  // state (a history whose residual moved counts: its estimate changes).
  // The box must lie inside the grid (the caller validated).
  std::size_t write(const PointBox& box, std::span<const float> samples, std::int64_t now_ms = 0);
  // Held samples whose time is up (<= now_ms) become missing (then estimated).
  // Returns how many expired.
  std::size_t expire_holds(std::int64_t now_ms);
  // The earliest hold expiry, or -1 when nothing is held.
  std::int64_t next_hold_expiry() const;

  // New isovalue and/or estimator: reclassifies (on `threads` threads) and
  // dirties every brick; every non-empty brick is reported by the next remesh().
  void reset_surface(float iso, const NormalOptions& options, int threads = 1);

  std::size_t dirty_count() const { return dirty_list_.size(); }

  // Only the bricks with coordinates in [lo, hi) are ever extracted; the
  // others carry data and estimates only (a cluster shard's ghost layer,
  // whose meshes another shard publishes). Call before the first remesh().
  void extract_only(const Index3& lo, const Index3& hi);

  // Re-extracts the dirty bricks on `threads` threads. Returns the bricks
  // whose mesh changed, in brick order, with versions already advanced.
  std::vector<BrickChange> remesh(int threads);

  std::size_t nonempty_bricks() const { return nonempty_; }
  std::size_t total_vertices() const { return vertices_; }
  std::size_t total_triangles() const { return triangles_; }
  // What the last remesh() did: bricks re-extracted, the boxes it
  // re-estimated and the time that step took (zero with MissingPolicy::Hole).
  struct RemeshStats {
    std::size_t bricks = 0;
    std::size_t fill_boxes = 0;
    double refill_seconds = 0;
  };
  const RemeshStats& last_remesh() const { return last_remesh_; }
  std::size_t held_samples() const { return held_until_.size(); }
  SampleState sample_state(std::size_t p) const {
    return !grid_.valid.get(p) ? SampleState::Missing
           : (missing_.policy == MissingPolicy::Hold && held_.get(p)) ? SampleState::Held
                                                                       : SampleState::Measured;
  }

  // For the state store: blocks of brick_size^3 samples whose data changed
  // since the last call (all of them after construction), in no order.
  std::vector<int> take_changed_blocks();
  bool has_changed_blocks() const { return !changed_blocks_.empty(); }
  int block_count() const;
  PointBox block_box(int block) const { return server::block_box(grid_.dims, brick_, block); }
  // Restoring a stored state: samples that were held (valid in the grid
  // passed to the constructor) are held again, until now_ms + hold_ms (the
  // hold restarts; ignored unless MissingPolicy::Hold); brick versions
  // continue from what was published.
  void restore_held(const std::vector<std::size_t>& points, std::int64_t now_ms);
  // Restoring a stored state: the histories of missing samples (index,
  // packed history). Ignored without space-time estimation, and for samples
  // that are not missing. Their estimates are recomputed by the next remesh().
  void restore_history(const std::vector<std::pair<std::size_t, std::uint32_t>>& histories);
  // The packed history of sample p (kNoHistory when none, or without
  // space-time estimation).
  std::uint32_t history(std::size_t p) const { return history_.empty() ? kNoHistory : history_[p]; }
  // Per sample, or empty without space-time estimation.
  const std::vector<std::uint32_t>& histories() const { return history_; }
  std::size_t history_samples() const { return history_count_; }
  void set_brick_version(int brick, std::uint64_t version) { bricks_[std::size_t(brick)].version = version; }
  std::uint64_t brick_version(int brick) const { return bricks_[std::size_t(brick)].version; }
  std::size_t brick_total() const { return bricks_.size(); }
  std::size_t estimated_samples() const { return estimated_count_; }

 private:
  // Change detection keeps no copy of a mesh: a 128-bit hash of its arrays
  // (two independent 64-bit mixes; a false "unchanged" needs a collision of
  // both, about 2^-128 per remesh).
  struct Brick {
    std::uint64_t version = 0;
    std::array<std::uint64_t, 2> hash{0, 0};
    bool empty = true;
    bool force = false;      // report on the next remesh even if unchanged (new surface definition)
    std::size_t vertices = 0, triangles = 0;
  };
  bool fills() const { return missing_.policy != MissingPolicy::Hole; }
  int reestimate_margin() const {
    return missing_.reestimate_margin >= 0 ? missing_.reestimate_margin
                                           : (fills() ? estimate_reach(missing_.estimate_radius) : 0);
  }
  void mark_points(int x0, int x1, int y, int z);  // the bricks samples x0..x1 of one row can dirty
  void mark_brick(int b);
  void note_changed(int x0, int x1, int y, int z);  // samples x0..x1 of a row changed: dirty bricks, blocks, region to re-estimate
  void note_stored(int x0, int x1, int y, int z);   // only their stored state changed (a history's age): blocks
  void refill();
  bool crossing_near(std::size_t p) const;  // some sample of [p-2, p+2] differs in class, or is unknown
  bool bricks_dirty(std::size_t p) const;   // every brick mark_points(p) would mark is dirty already
  Index3 brick_coords(int b) const;

  Grid grid_;
  KrigingModel kriging_;     // the estimate's system for grid_.spacing (missing.hpp)
  Grid filled_;              // fills() only
  std::vector<std::uint32_t> history_;  // per sample, space-time estimation only (sample_history.hpp)
  std::size_t history_count_ = 0;       // samples with a history
  // Space-time estimation around a frame (sample_histories.cpp): the missing
  // samples the frame covers with their history's age (-1: the frame drops
  // them), and the box's values before it (NaN where missing).
  struct Rebase {
    std::size_t p;
    int age;
  };
  std::vector<Rebase> rebase_;
  std::vector<float> box_before_;
  void histories_before(const PointBox& box, std::span<const float> samples);
  std::size_t histories_after(const PointBox& box);  // returns the samples whose estimate moved
  float value_before(const PointBox& box, int x, int y, int z) const;
  // p's kriging taps present before and after the frame, and their values
  // before it (now, for a tap the frame brought).
  void rebase_taps(const PointBox& box, std::size_t p, std::uint32_t& before, std::uint32_t& after, double* values) const;
  BitMask estimated_, held_; // per sample; held_ only with MissingPolicy::Hold
  std::unordered_map<std::size_t, std::int64_t> held_until_;
  std::deque<std::pair<std::int64_t, std::size_t>> hold_queue_;  // (expiry, sample), in write order
  std::vector<PointBox> pending_fill_;  // data changed in these boxes since the last refill
  std::vector<std::size_t> checks_;     // refill scratch: the changed estimates
  std::vector<std::uint8_t> marks_;     // and whether a crossing was near each before
  RemeshStats last_remesh_;
  std::size_t estimated_count_ = 0;
  Classes classes_;
  float iso_;
  NormalOptions options_;
  MissingOptions missing_;
  int brick_;
  Index3 nb_{0, 0, 0};
  std::vector<Brick> bricks_;
  std::vector<std::uint8_t> dirty_;
  std::vector<int> dirty_list_;
  Index3 nblocks_{0, 0, 0};
  std::vector<std::uint8_t> block_changed_;
  std::vector<int> changed_blocks_;
  std::size_t nonempty_ = 0, vertices_ = 0, triangles_ = 0;
};

}  // namespace isostream::server
