// sample_histories.cpp: LiveSurface's space-time estimation around a frame
// (sample_history.hpp holds the rule; this is its bookkeeping).
//
// A missing sample with a history is estimated as K(data now) + d: the
// kriging estimate from the data taps around it, plus its residual d. A
// frame changes the data taps — their values, and which of them are
// present — so each frame that covers a missing sample re-bases d, keeping
//     K_after(values before) + d_new = its estimate before the frame,
// where K_after weighs the taps present after the frame (their values from
// before it where they had one). The estimate after the frame is then its
// estimate before plus the kriging-weighted change of the taps, with the
// same weights on both sides: a tap that drops out or comes back changes
// the weights but not the estimate, so a transient dropout next door adds
// no noise of its own. A sample the frame drops starts from its last
// measured value. The residuals depend only on the data before and after
// each frame, in frame order: a replay of the same frames, a restart from
// the store and an offline extraction of the stored state all agree.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include "isostream/server/live_surface.hpp"

namespace isostream::server {

void LiveSurface::histories_before(const PointBox& box, std::span<const float> samples) {
  rebase_.clear();
  std::size_t t = 0;
  for (int k = 0; k < box.size[2]; ++k)
    for (int j = 0; j < box.size[1]; ++j) {
      std::size_t p = grid_.index(box.lo[0], box.lo[1] + j, box.lo[2] + k);
      for (int i = 0; i < box.size[0]; ++i, ++p, ++t) {
        std::uint32_t& h = history_[p];
        if (std::isfinite(samples[t])) {
          if (has_history(h)) {  // measured again: data now (the write marks it)
            h = kNoHistory;
            --history_count_;
          }
          continue;
        }
        if (grid_.valid.get(p)) rebase_.push_back({p, -1});  // dropped now
        else if (has_history(h)) rebase_.push_back({p, int(history_age(h))});
      }
    }
  if (rebase_.empty()) return;
  // The box's values before the frame (the grid keeps NaN under missing
  // samples): the taps the frame changes are all inside it.
  box_before_.resize(box.count());
  float* out = box_before_.data();
  for (int k = 0; k < box.size[2]; ++k)
    for (int j = 0; j < box.size[1]; ++j, out += box.size[0])
      std::memcpy(out, &grid_.values[grid_.index(box.lo[0], box.lo[1] + j, box.lo[2] + k)],
                  std::size_t(box.size[0]) * sizeof(float));
}

float LiveSurface::value_before(const PointBox& box, int x, int y, int z) const {
  const int lx = x - box.lo[0], ly = y - box.lo[1], lz = z - box.lo[2];
  if (lx < 0 || ly < 0 || lz < 0 || lx >= box.size[0] || ly >= box.size[1] || lz >= box.size[2])
    return grid_.values[grid_.index(x, y, z)];  // outside the frame: unchanged
  return box_before_[(std::size_t(lz) * std::size_t(box.size[1]) + std::size_t(ly)) * std::size_t(box.size[0]) +
                     std::size_t(lx)];
}

void LiveSurface::rebase_taps(const PointBox& box, std::size_t p, std::uint32_t& before, std::uint32_t& after,
                              double* values) const {
  const Index3 c = grid_.coords(p);
  before = after = 0;
  for (int t = 0; t < kKrigingTaps; ++t) {
    const auto& o = kriging_taps()[std::size_t(t)];
    const int x = c[0] + o[0], y = c[1] + o[1], z = c[2] + o[2];
    values[t] = 0;
    if (x < 0 || y < 0 || z < 0 || x >= grid_.dims[0] || y >= grid_.dims[1] || z >= grid_.dims[2]) continue;
    const std::size_t q = grid_.index(x, y, z);
    const float was = value_before(box, x, y, z);
    const bool had = std::isfinite(was), has = grid_.valid.get(q);
    before |= std::uint32_t(had) << t;
    after |= std::uint32_t(has) << t;
    // Before the frame where the tap had a value; a tap new in this frame
    // has only its value now (so its arrival moves nothing).
    values[t] = had ? double(was) : has ? double(grid_.values[q]) : 0.0;
  }
}

std::size_t LiveSurface::histories_after(const PointBox& box) {
  std::size_t changed = 0;
  double values[kKrigingTaps];
  for (const Rebase& r : rebase_) {
    const std::uint32_t old = history_[r.p];
    const bool dropped_now = r.age < 0;  // its write already counted and noted it
    const int age = r.age + 1;           // 0 for a sample dropped now
    std::uint32_t now = kNoHistory;
    if (age <= missing_.history_frames) {
      std::uint32_t before = 0, after = 0;
      rebase_taps(box, r.p, before, after, values);
      double k_after = 0, k_before = 0;
      if (!dropped_now && before == after) {
        // The same taps before and after: the same weights, so the residual
        // stands (the estimate moves by the weighted change of the taps).
        now = (old & 0xFFFFFF00u) | std::min(unsigned(age), kMaxHistoryAge);
      } else if (kriging_.estimate(after, values, k_after) &&
                 (dropped_now || kriging_.estimate(before, values, k_before))) {
        // Its estimate before the frame: its last value, or the estimate
        // from the taps it had plus its residual.
        const Index3 c = grid_.coords(r.p);
        const double was = dropped_now ? double(value_before(box, c[0], c[1], c[2]))
                                       : k_before + double(history_residual(old));
        now = pack_history(was - k_after, unsigned(age));
      } else if (has_history(old)) {
        // No data taps before or after the frame (inside a lost region): the
        // residual is kept, one frame older, for when the data comes back.
        now = (old & 0xFFFFFF00u) | std::min(unsigned(age), kMaxHistoryAge);
      }
    }
    if (now == old) continue;
    history_count_ += std::size_t(has_history(now)) - std::size_t(has_history(old));
    history_[r.p] = now;
    if (dropped_now) continue;
    const Index3 c = grid_.coords(r.p);
    if ((now & 0xFFFFFF00u) != (old & 0xFFFFFF00u) || has_history(now) != has_history(old)) {
      note_changed(c[0], c[0], c[1], c[2]);  // its estimate moves
      ++changed;
    } else {
      note_stored(c[0], c[0], c[1], c[2]);  // only its age: the store keeps it
    }
  }
  return changed;
}

}  // namespace isostream::server
