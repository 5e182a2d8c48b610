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
        if (grid_.valid.get(p)) {
          rebase_.push_back({p, double(grid_.values[p]), -1});  // dropped now: its last value
        } else if (has_history(h)) {
          double spatial = 0;
          const bool ok = spatial_estimate(grid_, p, kriging_, spatial);
          rebase_.push_back({p, ok ? spatial + double(history_residual(h)) : std::nan(""), int(history_age(h))});
        }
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

bool LiveSurface::rebase_estimate(const PointBox& box, std::size_t p, double& out) const {
  const Index3 c = grid_.coords(p);
  std::uint32_t present = 0;
  double values[kKrigingTaps];
  for (int t = 0; t < kKrigingTaps; ++t) {
    const auto& o = kriging_taps()[std::size_t(t)];
    const int x = c[0] + o[0], y = c[1] + o[1], z = c[2] + o[2];
    values[t] = 0;
    if (x < 0 || y < 0 || z < 0 || x >= grid_.dims[0] || y >= grid_.dims[1] || z >= grid_.dims[2]) continue;
    const std::size_t q = grid_.index(x, y, z);
    if (!grid_.valid.get(q)) continue;
    present |= 1u << t;
    float v = grid_.values[q];
    const int lx = x - box.lo[0], ly = y - box.lo[1], lz = z - box.lo[2];
    if (lx >= 0 && ly >= 0 && lz >= 0 && lx < box.size[0] && ly < box.size[1] && lz < box.size[2]) {
      const float before = box_before_[(std::size_t(lz) * std::size_t(box.size[1]) + std::size_t(ly)) * std::size_t(box.size[0]) +
                                       std::size_t(lx)];
      if (std::isfinite(before)) v = before;  // a tap new in this frame has only its value now
    }
    values[t] = double(v);
  }
  return kriging_.estimate(present, values, out);
}

std::size_t LiveSurface::histories_after(const PointBox& box) {
  std::size_t changed = 0;
  for (const Rebase& r : rebase_) {
    const std::uint32_t old = history_[r.p];
    const int age = r.age + 1;  // 0 for a sample dropped now
    std::uint32_t now = kNoHistory;
    double k = 0;
    if (age > missing_.history_frames) {
      now = kNoHistory;  // too old to predict
    } else if (std::isfinite(r.before) && rebase_estimate(box, r.p, k)) {
      now = pack_history(r.before - k, unsigned(age));
    } else if (has_history(old)) {
      // No data taps before or after the frame (inside a lost region): the
      // residual is kept, one frame older, for when the data comes back.
      now = (old & 0xFFFFFF00u) | std::min(unsigned(age), kMaxHistoryAge);
    }
    if (now == old) continue;
    history_count_ += std::size_t(has_history(now)) - std::size_t(has_history(old));
    history_[r.p] = now;
    const Index3 c = grid_.coords(r.p);
    const bool dropped_now = r.age < 0;  // its write already counted and noted it
    if (dropped_now) continue;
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
