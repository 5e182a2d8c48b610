// live_surface.cpp: sample writes, dirty marking, and brick re-extraction.
#include "isostream/server/live_surface.hpp"

#include "isostream/extract_normals.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <utility>

#include "isostream/parallel.hpp"
#include "isostream/surface.hpp"

namespace isostream::server {

LiveSurface::LiveSurface(Grid grid, float iso, NormalOptions options, int brick_size, MissingOptions missing, int threads)
    : grid_(std::move(grid)), kriging_(grid_.spacing), iso_(iso), options_(options), missing_(missing), brick_(brick_size) {
  if (brick_ < 1) throw std::invalid_argument("brick size must be at least 1");
  for (int a = 0; a < 3; ++a) {
    if (grid_.dims[a] < 2) throw std::invalid_argument("grid needs at least 2 samples per axis");
    nb_[a] = (grid_.dims[a] - 1 + brick_ - 1) / brick_;
  }
  missing_.estimate_radius = std::clamp(missing_.estimate_radius, 0, kMaxEstimateRadius);
  // A sample is valid exactly when it is finite, as write() keeps it: a
  // valid NaN or infinity in the starting grid is a missing sample.
  for (std::size_t p = 0; p < grid_.size(); ++p)
    if (grid_.valid.get(p) && !std::isfinite(grid_.values[p])) {
      grid_.valid.set(p, false);
      grid_.values[p] = std::numeric_limits<float>::quiet_NaN();
    }
  if (fills()) {
    filled_ = fill_missing(grid_, missing_.estimate_radius, &estimated_, threads);
    estimated_count_ = estimated_.count();
  }
  if (missing_.policy == MissingPolicy::Hold) held_.assign(grid_.size(), false);
  missing_.history_frames = std::clamp(missing_.history_frames, 0, int(kMaxHistoryAge) - 1);
  if (missing_.policy == MissingPolicy::Estimate && missing_.history_frames > 0) history_.assign(grid_.size(), kNoHistory);
  bricks_.resize(std::size_t(nb_[0]) * nb_[1] * nb_[2]);
  dirty_.assign(bricks_.size(), 0);
  nblocks_ = block_counts(grid_.dims, brick_);
  block_changed_.assign(std::size_t(block_count()), 1);
  changed_blocks_.resize(block_changed_.size());
  for (std::size_t b = 0; b < changed_blocks_.size(); ++b) changed_blocks_[b] = int(b);
  reset_surface(iso_, options_, threads);
}

Index3 block_counts(const Index3& dims, int edge) {
  return {(dims[0] + edge - 1) / edge, (dims[1] + edge - 1) / edge, (dims[2] + edge - 1) / edge};
}

PointBox block_box(const Index3& dims, int edge, int block) {
  const Index3 n = block_counts(dims, edge);
  const Index3 c{block % n[0], (block / n[0]) % n[1], block / (n[0] * n[1])};
  PointBox b;
  for (int a = 0; a < 3; ++a) {
    b.lo[a] = c[a] * edge;
    b.size[a] = std::min(edge, dims[a] - b.lo[a]);
  }
  return b;
}

int LiveSurface::block_count() const { return nblocks_[0] * nblocks_[1] * nblocks_[2]; }

std::vector<int> LiveSurface::take_changed_blocks() {
  std::vector<int> out;
  out.swap(changed_blocks_);
  for (int b : out) block_changed_[std::size_t(b)] = 0;
  return out;
}

void LiveSurface::restore_held(const std::vector<std::size_t>& points, std::int64_t now_ms) {
  if (missing_.policy != MissingPolicy::Hold) return;
  for (std::size_t p : points) {
    if (!grid_.valid.get(p) || held_.get(p)) continue;
    held_.set(p, true);
    held_until_[p] = now_ms + missing_.hold_ms;
    hold_queue_.emplace_back(now_ms + missing_.hold_ms, p);
  }
}

void LiveSurface::restore_history(const std::vector<std::pair<std::size_t, std::uint32_t>>& histories) {
  if (history_.empty()) return;
  for (const auto& [p, h] : histories) {
    if (p >= grid_.size() || grid_.valid.get(p) || !has_history(h)) continue;
    history_count_ += !has_history(history_[p]);
    history_[p] = h;
    const Index3 c = grid_.coords(p);
    note_changed(c[0], c[0], c[1], c[2]);
  }
}

Index3 LiveSurface::brick_coords(int b) const {
  return {b % nb_[0], (b / nb_[0]) % nb_[1], b / (nb_[0] * nb_[1])};
}

void LiveSurface::mark_brick(int b) {
  if (!dirty_[std::size_t(b)]) {
    dirty_[std::size_t(b)] = 1;
    dirty_list_.push_back(b);
  }
}

void LiveSurface::extract_only(const Index3& lo, const Index3& hi) {
  // A brick left out stays marked dirty and is never listed, so mark_brick()
  // skips it and bricks_dirty() counts it as done.
  std::vector<int> kept;
  for (std::size_t b = 0; b < bricks_.size(); ++b) {
    const Index3 c = brick_coords(int(b));
    bool in = true;
    for (int a = 0; a < 3; ++a) in = in && c[a] >= lo[a] && c[a] < hi[a];
    if (!in) dirty_[b] = 1;
    else if (dirty_[b]) kept.push_back(int(b));
  }
  dirty_list_.swap(kept);
}

void LiveSurface::mark_points(int x0, int x1, int y, int z) {
  const int p0[3] = {x0, y, z}, p1[3] = {x1, y, z};
  int lo[3], hi[3];
  for (int a = 0; a < 3; ++a) {
    const int cells = grid_.dims[a] - 1;
    lo[a] = std::max(0, p0[a] - 2) / brick_;
    hi[a] = std::min(cells - 1, p1[a] + 1) / brick_;
  }
  for (int k = lo[2]; k <= hi[2]; ++k)
    for (int j = lo[1]; j <= hi[1]; ++j)
      for (int i = lo[0]; i <= hi[0]; ++i) mark_brick((k * nb_[1] + j) * nb_[0] + i);
}

void LiveSurface::note_stored(int x0, int x1, int y, int z) {
  const int row = ((z / brick_) * nblocks_[1] + y / brick_) * nblocks_[0];
  for (int bx = x0 / brick_; bx <= x1 / brick_; ++bx) {
    const int blk = row + bx;
    if (!block_changed_[std::size_t(blk)]) {
      block_changed_[std::size_t(blk)] = 1;
      changed_blocks_.push_back(blk);
    }
  }
}

void LiveSurface::note_changed(int x0, int x1, int y, int z) {
  mark_points(x0, x1, y, z);
  note_stored(x0, x1, y, z);
  if (!fills()) return;
  // Grow the last pending box when the run touches it (a frame's box
  // arrives row by row), else start one; a long list collapses to its hull.
  const PointBox run{{x0, y, z}, {x1 - x0 + 1, 1, 1}};
  if (!pending_fill_.empty()) {
    PointBox& b = pending_fill_.back();
    bool near = true;
    for (int a = 0; a < 3 && near; ++a)
      near = run.lo[a] + run.size[a] >= b.lo[a] && run.lo[a] <= b.lo[a] + b.size[a];
    if (near) {
      for (int a = 0; a < 3; ++a) {
        const int hi = std::max(b.lo[a] + b.size[a], run.lo[a] + run.size[a]);
        b.lo[a] = std::min(b.lo[a], run.lo[a]);
        b.size[a] = hi - b.lo[a];
      }
      return;
    }
  }
  pending_fill_.push_back(run);
  if (pending_fill_.size() > 256) {
    PointBox hull = pending_fill_[0];
    for (const PointBox& b : pending_fill_)
      for (int a = 0; a < 3; ++a) {
        const int hi = std::max(hull.lo[a] + hull.size[a], b.lo[a] + b.size[a]);
        hull.lo[a] = std::min(hull.lo[a], b.lo[a]);
        hull.size[a] = hi - hull.lo[a];
      }
    pending_fill_.assign(1, hull);
  }
}

std::size_t LiveSurface::write(const PointBox& box, std::span<const float> samples, std::int64_t now_ms) {
  const bool hold = missing_.policy == MissingPolicy::Hold;
  const bool remember = !history_.empty();
  if (remember) histories_before(box, samples);
  std::size_t changed = 0, s = 0;
  for (int k = 0; k < box.size[2]; ++k)
    for (int j = 0; j < box.size[1]; ++j) {
      const int z = box.lo[2] + k, y = box.lo[1] + j;
      std::size_t p = grid_.index(box.lo[0], y, z);
      // Changed samples are noted a run of consecutive x at a time: a
      // frame's rows change mostly whole, and a run marks its bricks,
      // blocks and re-estimation box once.
      int run = -1;  // first x of the current run of changed samples
      auto end_run = [&](int i) {
        if (run >= 0) note_changed(box.lo[0] + run, box.lo[0] + i - 1, y, z);
        run = -1;
      };
      for (int i = 0; i < box.size[0]; ++i, ++p, ++s) {
        const float v = samples[s];
        const bool valid = std::isfinite(v);
        const bool was = grid_.valid.get(p);
        if (hold && !valid && was) {
          // A measured sample that drops out keeps its value, held; a held one
          // stays held until its time is up.
          if (held_.get(p)) {
            end_run(i);
            continue;
          }
          held_.set(p, true);
          held_until_[p] = now_ms + missing_.hold_ms;
          hold_queue_.emplace_back(now_ms + missing_.hold_ms, p);
          if (run < 0) run = i;  // its vertices are flagged now
          ++changed;
          continue;
        }
        const bool was_held = hold && held_.get(p);
        if (was_held && valid) {
          held_.set(p, false);
          held_until_.erase(p);
        }
        if (!was_held && valid == was && (!valid || std::memcmp(&v, &grid_.values[p], sizeof v) == 0)) {
          end_run(i);
          continue;
        }
        grid_.values[p] = valid ? v : std::numeric_limits<float>::quiet_NaN();
        grid_.valid.set(p, valid);
        if (!fills()) {
          classes_.known.set(p, valid);
          classes_.below.set(p, valid && v < iso_);
        }
        if (run < 0) run = i;
        ++changed;
      }
      end_run(box.size[0]);
    }
  if (remember) changed += histories_after(box);
  return changed;
}

std::size_t LiveSurface::expire_holds(std::int64_t now_ms) {
  std::size_t n = 0;
  while (!hold_queue_.empty() && hold_queue_.front().first <= now_ms) {
    const auto [when, p] = hold_queue_.front();
    hold_queue_.pop_front();
    auto it = held_until_.find(p);
    if (it == held_until_.end() || it->second != when) continue;  // measured again since
    held_until_.erase(it);
    held_.set(p, false);
    grid_.values[p] = std::numeric_limits<float>::quiet_NaN();
    grid_.valid.set(p, false);
    const Index3 c = grid_.coords(p);
    note_changed(c[0], c[0], c[1], c[2]);
    ++n;
  }
  return n;
}

std::int64_t LiveSurface::next_hold_expiry() const {
  // Entries measured again stay in the queue until they reach its front;
  // an early wake-up for one of them is harmless.
  return hold_queue_.empty() ? -1 : hold_queue_.front().first;
}

namespace {

// `b` grown by `margin` on every side, clamped to the grid.
PointBox grown(const PointBox& b, int margin, const Index3& dims) {
  PointBox g;
  for (int a = 0; a < 3; ++a) {
    g.lo[a] = std::max(0, b.lo[a] - margin);
    g.size[a] = std::min(dims[a], b.lo[a] + b.size[a] + margin) - g.lo[a];
  }
  return g;
}

PointBox hull(const PointBox& a, const PointBox& b) {
  PointBox h;
  for (int k = 0; k < 3; ++k) {
    h.lo[k] = std::min(a.lo[k], b.lo[k]);
    h.size[k] = std::max(a.lo[k] + a.size[k], b.lo[k] + b.size[k]) - h.lo[k];
  }
  return h;
}

// Merges changed boxes whose re-estimation boxes (grown by `margin`) are
// cheaper re-estimated as their hull than one by one. A frame's box arrives
// as runs of changed samples, and an unchanged sample (a dropout that was
// one before) starts a new run: without this, a frame's first run or two
// were re-estimated on their own, then again inside the frame's box (1.8
// windows per one-brick frame in isostream-bench, where one suffices).
// At most 256 boxes (note_changed), so the quadratic scan is bounded.
void coalesce(std::vector<PointBox>& boxes, int margin, const Index3& dims) {
  for (std::size_t i = 0; i < boxes.size(); ++i)
    for (std::size_t j = i + 1; j < boxes.size();) {
      const PointBox h = hull(boxes[i], boxes[j]);
      if (grown(h, margin, dims).count() <= grown(boxes[i], margin, dims).count() + grown(boxes[j], margin, dims).count()) {
        boxes[i] = h;
        boxes.erase(boxes.begin() + std::ptrdiff_t(j));
        j = i + 1;  // boxes[i] grew: look at the others again
      } else {
        ++j;
      }
    }
}

}  // namespace

void LiveSurface::refill() {
  if (!fills() || pending_fill_.empty()) return;
  const int reach = reestimate_margin();
  coalesce(pending_fill_, reach, grid_.dims);
  last_remesh_.fill_boxes = pending_fill_.size();
  std::vector<std::size_t> changed;
  for (const PointBox& source : pending_fill_) {
    const PointBox b = grown(source, reach, grid_.dims);
    changed.clear();
    std::ptrdiff_t more_estimated = 0;
    fill_missing(grid_, b, missing_.estimate_radius, kriging_, filled_, estimated_, &changed, &source, &more_estimated,
                 history_.empty() ? nullptr : history_.data());
    estimated_count_ = std::size_t(std::ptrdiff_t(estimated_count_) + more_estimated);
    // Exactly the samples whose surface value or validity changed dirty
    // their bricks (with the estimator halo), and only where a mesh can read
    // them: a vertex reads p only if a cell with minimum corner in
    // [p-2, p+1] has a crossing, so where every sample of [p-2, p+2] has one
    // known class, before and after the change, no brick's mesh moves.
    // (A point whose bricks are all dirty already needs no check: the
    // common case inside the written box. A changed point that is data needs
    // not even that: its value in `filled` is its data, which changed, so
    // write() or expire_holds() marked its bricks when it did.)
    // The classes of the points checked are read before any changed point's
    // class is updated, then after all are.
    checks_.clear();
    marks_.clear();
    for (std::size_t p : changed)
      if (!grid_.valid.get(p)) {
        checks_.push_back(p);
        marks_.push_back(std::uint8_t(!bricks_dirty(p) && crossing_near(p)));
      }
    for (std::size_t p : changed) {
      const bool valid = filled_.valid.get(p);
      classes_.known.set(p, valid);
      classes_.below.set(p, valid && filled_.values[p] < iso_);
    }
    for (std::size_t i = 0; i < checks_.size(); ++i) {
      const std::size_t p = checks_[i];
      if (bricks_dirty(p) || (!marks_[i] && !crossing_near(p))) continue;
      const Index3 c = grid_.coords(p);
      mark_points(c[0], c[0], c[1], c[2]);
    }
  }
  pending_fill_.clear();
}

bool LiveSurface::bricks_dirty(std::size_t p) const {
  const Index3 c = grid_.coords(p);
  int lo[3], hi[3];
  for (int a = 0; a < 3; ++a) {
    lo[a] = std::max(0, c[a] - 2) / brick_;
    hi[a] = std::min(grid_.dims[a] - 2, c[a] + 1) / brick_;
  }
  for (int k = lo[2]; k <= hi[2]; ++k)
    for (int j = lo[1]; j <= hi[1]; ++j)
      for (int i = lo[0]; i <= hi[0]; ++i)
        if (!dirty_[std::size_t((k * nb_[1] + j) * nb_[0] + i)]) return false;
  return true;
}

bool LiveSurface::crossing_near(std::size_t p) const {
  const Index3 c = grid_.coords(p);
  int lo[3], hi[3];
  for (int a = 0; a < 3; ++a) {
    lo[a] = std::max(0, c[a] - 2);
    hi[a] = std::min(grid_.dims[a] - 1, c[a] + 2);
  }
  // A row of the neighbourhood (at most 5 samples) at a time, as words.
  const int n = hi[0] - lo[0] + 1;
  const std::uint64_t all = (std::uint64_t{1} << n) - 1;
  const std::uint64_t first = classes_.below.bits(grid_.index(lo[0], lo[1], lo[2]), 1) ? all : 0;
  for (int z = lo[2]; z <= hi[2]; ++z)
    for (int y = lo[1]; y <= hi[1]; ++y) {
      const std::size_t q = grid_.index(lo[0], y, z);
      if (classes_.known.bits(q, n) != all) return true;  // a hole's edge: be safe
      if (classes_.below.bits(q, n) != first) return true;
    }
  return false;
}

void LiveSurface::reset_surface(float iso, const NormalOptions& options, int threads) {
  refill();
  iso_ = iso;
  options_ = options;
  classify(surface_grid(), iso_, classes_, threads);  // into the previous classes' memory
  for (std::size_t b = 0; b < bricks_.size(); ++b) {
    bricks_[b].force = true;  // every non-empty brick is reported once more
    mark_brick(int(b));
  }
}

namespace {
// Two independent 64-bit mixes over every array of a brick's mesh.
std::array<std::uint64_t, 2> hash_mesh(const Mesh& m) {
  std::uint64_t h1 = 0x9E3779B97F4A7C15ull, h2 = 0xD6E8FEB86659FD93ull;
  auto mix = [&](const void* data, std::size_t bytes) {
    const char* p = static_cast<const char*>(data);
    std::size_t i = 0;
    for (; i + 8 <= bytes; i += 8) {
      std::uint64_t w;
      std::memcpy(&w, p + i, 8);
      h1 = (h1 ^ w) * 0xBF58476D1CE4E5B9ull;
      h1 ^= h1 >> 31;
      h2 = (h2 + w) * 0x94D049BB133111EBull;
      h2 ^= h2 >> 29;
    }
    for (; i < bytes; ++i) {
      h1 = (h1 ^ std::uint8_t(p[i])) * 0x94D049BB133111EBull;
      h2 = (h2 + std::uint8_t(p[i])) * 0xBF58476D1CE4E5B9ull;
    }
    h1 ^= bytes;
    h2 += bytes * 0x9E3779B97F4A7C15ull;
  };
  mix(m.positions.data(), m.positions.size() * sizeof(Vec3f));
  mix(m.normals.data(), m.normals.size() * sizeof(Vec3f));
  mix(m.triangles.data(), m.triangles.size() * sizeof(std::uint32_t));
  mix(m.keys.data(), m.keys.size() * sizeof(std::uint64_t));
  mix(m.flags.data(), m.flags.size());
  return {h1, h2};
}
}  // namespace

std::vector<BrickChange> LiveSurface::remesh(int threads) {
  const auto t0 = std::chrono::steady_clock::now();
  last_remesh_.fill_boxes = 0;
  refill();
  last_remesh_.refill_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  last_remesh_.bricks = dirty_list_.size();
  std::sort(dirty_list_.begin(), dirty_list_.end());
  const Grid& g = surface_grid();
  // Vertices resting on a held or estimated sample are flagged.
  const bool flags = fills();
  const BitMask* held = missing_.policy == MissingPolicy::Hold ? &held_ : nullptr;
  const std::size_t n = dirty_list_.size();
  std::vector<OwnLines<Mesh>> meshes(n);  // built side by side by the workers (cache_line.hpp)
  std::vector<std::array<std::uint64_t, 2>> hashes(n);
  const int workers = std::max(1, threads);
  std::vector<ExtractWorkspace> ws(static_cast<std::size_t>(workers));
  std::vector<PointGradientCache> gradients(static_cast<std::size_t>(workers));
  parallel_for(n, workers, [&](std::size_t d, int w) {
    const Index3 bc = brick_coords(dirty_list_[d]);
    CellBox cells{{bc[0] * brick_, bc[1] * brick_, bc[2] * brick_},
                  {(bc[0] + 1) * brick_, (bc[1] + 1) * brick_, (bc[2] + 1) * brick_}};
    Mesh& m = meshes[d];
    // Central and auto normals come out of the brick's sweep, the same bits
    // as estimating every vertex afterwards (which the other estimators do).
    extract_box_with_normals(g, classes_, iso_, cells, options_, m, ws[std::size_t(w)], gradients[std::size_t(w)]);
    if (m.triangles.empty()) {
      m.clear();
      return;
    }
    if (flags) flag_inferred_vertices(m, g, estimated_, held);
    for (Vec3f& v : m.normals) v = direction_to_f(normalized(to_d(v)));
    hashes[d] = hash_mesh(m);
  });

  std::vector<BrickChange> changes;
  for (std::size_t d = 0; d < n; ++d) {
    const int b = dirty_list_[d];
    dirty_[std::size_t(b)] = 0;
    Brick& brick = bricks_[std::size_t(b)];
    Mesh& m = meshes[d];
    const bool was_empty = brick.empty;
    const bool now_empty = m.triangles.empty();
    const bool forced = std::exchange(brick.force, false);
    if (now_empty && was_empty) continue;
    if (!now_empty && !was_empty && !forced && hashes[d] == brick.hash) continue;
    BrickChange c;
    c.brick = b;
    c.coords = brick_coords(b);
    c.version = ++brick.version;
    c.removed = now_empty;
    const std::size_t nv = m.vertex_count(), nt = m.triangle_count();
    nonempty_ += std::size_t(!now_empty) - std::size_t(!was_empty);
    vertices_ += nv - brick.vertices;
    triangles_ += nt - brick.triangles;
    brick.vertices = nv;
    brick.triangles = nt;
    brick.hash = hashes[d];
    brick.empty = now_empty;
    c.mesh = std::move(m);
    changes.push_back(std::move(c));
  }
  dirty_list_.clear();
  return changes;
}

}  // namespace isostream::server
