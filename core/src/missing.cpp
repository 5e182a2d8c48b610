// missing.cpp: the outward fill of missing.hpp.
#include "isostream/missing.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <limits>

namespace iso {

std::string_view missing_policy_name(MissingPolicy p) {
  switch (p) {
    case MissingPolicy::Hole: return "hole";
    case MissingPolicy::Hold: return "hold";
    case MissingPolicy::Estimate: return "estimate";
  }
  return "?";
}

std::optional<MissingPolicy> parse_missing_policy(std::string_view s) {
  for (MissingPolicy p : {MissingPolicy::Hole, MissingPolicy::Hold, MissingPolicy::Estimate})
    if (s == missing_policy_name(p)) return p;
  return std::nullopt;
}

std::vector<std::string> missing_policy_names() { return {"hole", "hold", "estimate"}; }

namespace {

constexpr std::uint8_t kNone = 0xFF;

// The working window: `box` grown by estimate_reach(radius) and clamped to the grid, with
// a level per point (0 = data, r = estimated in round r, kNone = no value).
struct Window {
  Index3 lo, n;
  std::vector<float> value;
  std::vector<std::uint8_t> level;
  std::size_t index(int x, int y, int z) const {
    return (std::size_t(z - lo[2]) * std::size_t(n[1]) + std::size_t(y - lo[1])) * std::size_t(n[0]) + std::size_t(x - lo[0]);
  }
};

}  // namespace

std::size_t fill_missing(const Grid& data, const PointBox& box, int radius, const KrigingModel& model, Grid& filled,
                         BitMask& estimated, std::vector<std::size_t>* changed_points, const PointBox* source) {
  const auto& taps = kriging_taps();
  radius = std::clamp(radius, 0, kMaxEstimateRadius);
  const int reach = estimate_reach(radius);
  Index3 blo, bhi;  // the box, clamped, as [blo, bhi)
  Window w;
  for (int a = 0; a < 3; ++a) {
    blo[a] = std::clamp(box.lo[a], 0, data.dims[a]);
    bhi[a] = std::clamp(box.lo[a] + box.size[a], blo[a], data.dims[a]);
    w.lo[a] = std::max(0, blo[a] - reach);
    w.n[a] = std::min(data.dims[a], bhi[a] + reach) - w.lo[a];
  }
  if (bhi[0] <= blo[0] || bhi[1] <= blo[1] || bhi[2] <= blo[2]) return 0;
  const std::size_t count = std::size_t(w.n[0]) * w.n[1] * w.n[2];
  w.value.assign(count, std::numeric_limits<float>::quiet_NaN());
  w.level.assign(count, kNone);
  std::vector<std::size_t> open;  // window points still without a value
  for (int z = w.lo[2]; z < w.lo[2] + w.n[2]; ++z)
    for (int y = w.lo[1]; y < w.lo[1] + w.n[1]; ++y) {
      std::size_t q = w.index(w.lo[0], y, z);
      std::size_t p = data.index(w.lo[0], y, z);
      for (int x = 0; x < w.n[0]; ++x, ++q, ++p) {
        if (data.valid.get(p) && std::isfinite(data.values[p])) {
          w.value[q] = data.values[p];
          w.level[q] = 0;
        } else {
          open.push_back(q);
        }
      }
    }

  const std::ptrdiff_t stride[3] = {1, std::ptrdiff_t(w.n[0]), std::ptrdiff_t(w.n[0]) * w.n[1]};
  auto coords = [&](std::size_t q) {
    return std::array<int, 3>{int(q % std::size_t(w.n[0])), int((q / std::size_t(w.n[0])) % std::size_t(w.n[1])),
                              int(q / (std::size_t(w.n[0]) * std::size_t(w.n[1])))};
  };
  // Chebyshev distance from window point c to a box [lo, hi) of the grid.
  auto distance = [&](const std::array<int, 3>& c, const Index3& lo, const Index3& hi) {
    int d = 0;
    for (int a = 0; a < 3; ++a) {
      const int g = w.lo[a] + c[a];
      d = std::max({d, lo[a] - g, g - (hi[a] - 1)});
    }
    return d;
  };

  // Levels first, from the gate alone: in round r a point without a value
  // gets one when a 6-neighbour had one before round r (so exactly the
  // points within L1 distance `radius` of data get values).
  std::vector<std::vector<std::size_t>> by_level(std::size_t(radius) + 1);
  std::vector<std::size_t> fresh;
  for (int r = 1; r <= radius && !open.empty(); ++r) {
    fresh.clear();
    std::size_t keep = 0;
    for (const std::size_t q : open) {
      const auto c = coords(q);
      bool gate = false;
      for (int a = 0; a < 3 && !gate; ++a)
        for (int off : {-1, 1}) {
          const int nc = c[std::size_t(a)] + off;
          if (nc >= 0 && nc < w.n[a] && w.level[std::size_t(std::ptrdiff_t(q) + off * stride[a])] < r) gate = true;
        }
      if (gate) fresh.push_back(q);
      else open[keep++] = q;
    }
    open.resize(keep);
    for (const std::size_t q : fresh) w.level[q] = std::uint8_t(r);
    by_level[std::size_t(r)].swap(fresh);
  }

  // Which estimates to compute: those of the box (with `source`, only those
  // that can depend on it: an estimate of round r reads data within 2r), and
  // every estimate those read, round by round downwards. Nothing else can
  // reach the box, so the window's clipped margin never enters a value.
  std::vector<std::uint8_t> need(count, 0);
  Index3 slo{0, 0, 0}, shi{0, 0, 0};
  if (source)
    for (int a = 0; a < 3; ++a) {
      slo[a] = source->lo[a];
      shi[a] = source->lo[a] + source->size[a];
    }
  for (int r = 1; r <= radius; ++r)
    for (const std::size_t q : by_level[std::size_t(r)]) {
      const auto c = coords(q);
      if (distance(c, blo, bhi) == 0 && (!source || distance(c, slo, shi) <= 2 * r)) need[q] = 1;
    }
  auto tap_index = [&](std::size_t q, const std::array<int, 3>& c, int t, std::size_t& nq) {
    const auto& o = taps[std::size_t(t)];
    const int x = c[0] + o[0], y = c[1] + o[1], z = c[2] + o[2];
    if (x < 0 || y < 0 || z < 0 || x >= w.n[0] || y >= w.n[1] || z >= w.n[2]) return false;
    nq = std::size_t(std::ptrdiff_t(q) + o[0] * stride[0] + o[1] * stride[1] + o[2] * stride[2]);
    return true;
  };
  for (int r = radius; r >= 2; --r)
    for (const std::size_t q : by_level[std::size_t(r)]) {
      if (!need[q]) continue;
      const auto c = coords(q);
      for (int t = 0; t < kKrigingTaps; ++t) {
        std::size_t nq;
        if (tap_index(q, c, t, nq) && w.level[nq] >= 1 && w.level[nq] < r) need[nq] = 1;
      }
    }

  // Values, round by round: a point of round r reads only points of earlier
  // rounds (data or estimates computed above), so the order within a round
  // does not matter.
  for (int r = 1; r <= radius; ++r)
    for (const std::size_t q : by_level[std::size_t(r)]) {
      if (!need[q]) continue;
      const auto c = coords(q);
      // The taps with a value before round r; those outside the window (or
      // the grid) count as absent.
      std::uint32_t present = 0;
      double values[kKrigingTaps];
      for (int t = 0; t < kKrigingTaps; ++t) {
        std::size_t nq;
        if (!tap_index(q, c, t, nq) || w.level[nq] >= r) continue;
        present |= 1u << t;
        values[t] = w.value[nq];
      }
      double v = 0;
      model.estimate(present, values, v);  // the gate guarantees a present tap
      // Accepted data may be any finite float; an estimate near the range's
      // ends must not round to infinity.
      w.value[q] = float(std::clamp(v, double(-std::numeric_limits<float>::max()), double(std::numeric_limits<float>::max())));
    }

  // Write back the box (the window's margin only fed it). With `source`,
  // data outside it is unchanged since `filled` was exact, so `filled`
  // holds it already (most of the box: reading `filled` there was a fifth
  // of a one-brick frame's fill, in cache misses).
  std::size_t changed = 0;
  for (int z = blo[2]; z < bhi[2]; ++z)
    for (int y = blo[1]; y < bhi[1]; ++y) {
      std::size_t p = data.index(blo[0], y, z);
      std::size_t q = w.index(blo[0], y, z);
      const bool row_outside_source = source && (y < slo[1] || y >= shi[1] || z < slo[2] || z >= shi[2]);
      for (int x = blo[0]; x < bhi[0]; ++x, ++p, ++q) {
        if (w.level[q] != 0 && w.level[q] != kNone && !need[q]) continue;  // cannot depend on `source`: kept
        if (w.level[q] == 0 && source && (row_outside_source || x < slo[0] || x >= shi[0])) continue;  // unchanged data
        const bool valid = w.level[q] != kNone;
        const float v = valid ? w.value[q] : std::numeric_limits<float>::quiet_NaN();
        const bool was = filled.valid.get(p);
        if (valid != was || (valid && std::memcmp(&v, &filled.values[p], sizeof v) != 0)) {
          ++changed;
          if (changed_points) changed_points->push_back(p);
        }
        filled.values[p] = v;
        filled.valid.set(p, valid);
        estimated.set(p, valid && w.level[q] > 0);
      }
    }
  return changed;
}

Grid fill_missing(const Grid& data, int radius, BitMask* estimated) {
  Grid filled = data;
  BitMask est(data.size(), false);
  fill_missing(data, PointBox{{0, 0, 0}, data.dims}, radius, KrigingModel(data.spacing), filled, est);
  if (estimated) *estimated = std::move(est);
  return filled;
}

}  // namespace iso
