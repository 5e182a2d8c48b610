// missing.cpp: the outward fill of missing.hpp.
#include "isostream/missing.hpp"

#include <algorithm>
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
                         BitMask& estimated, std::vector<std::size_t>* changed_points) {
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

  // Rounds: compute every new value from earlier rounds, then commit them.
  const std::ptrdiff_t stride[3] = {1, std::ptrdiff_t(w.n[0]), std::ptrdiff_t(w.n[0]) * w.n[1]};
  std::vector<std::pair<std::size_t, float>> fresh;
  for (int r = 1; r <= radius && !open.empty(); ++r) {
    fresh.clear();
    std::size_t keep = 0;
    for (std::size_t i = 0; i < open.size(); ++i) {
      const std::size_t q = open[i];
      const int c[3] = {int(q % std::size_t(w.n[0])), int((q / std::size_t(w.n[0])) % std::size_t(w.n[1])),
                        int(q / (std::size_t(w.n[0]) * std::size_t(w.n[1])))};
      // A value set in round r is read only within 2 (radius - r) rounds'
      // reach of it, so samples farther than that from the box cannot reach
      // it: they are skipped, which also keeps the window's clipped margin
      // out of every computation.
      int far = 0;
      for (int a = 0; a < 3; ++a) {
        const int g = w.lo[a] + c[a];
        far = std::max({far, blo[a] - g, g - (bhi[a] - 1)});
      }
      if (far > 2 * (radius - r)) {
        open[keep++] = q;
        continue;
      }
      // The gate: a 6-neighbour with a value before round r (so exactly the
      // samples within L1 distance `radius` of data get values).
      bool gate = false;
      for (int a = 0; a < 3 && !gate; ++a)
        for (int off : {-1, 1}) {
          const int nc = c[a] + off;
          if (nc >= 0 && nc < w.n[a] && w.level[std::size_t(std::ptrdiff_t(q) + off * stride[a])] < r) gate = true;
        }
      if (!gate) {
        open[keep++] = q;  // no neighbour with a value yet: maybe next round
        continue;
      }
      // The taps with a value before round r; those outside the window (or
      // the grid) count as absent.
      std::uint32_t present = 0;
      double values[kKrigingTaps];
      for (int t = 0; t < kKrigingTaps; ++t) {
        const auto& o = taps[std::size_t(t)];
        const int x = c[0] + o[0], y = c[1] + o[1], z = c[2] + o[2];
        if (x < 0 || y < 0 || z < 0 || x >= w.n[0] || y >= w.n[1] || z >= w.n[2]) continue;
        const std::size_t nq = std::size_t(std::ptrdiff_t(q) + o[0] * stride[0] + o[1] * stride[1] + o[2] * stride[2]);
        if (w.level[nq] >= r) continue;
        present |= 1u << t;
        values[t] = w.value[nq];
      }
      double v = 0;
      model.estimate(present, values, v);  // the gate guarantees a present tap
      fresh.emplace_back(q, float(v));
    }
    open.resize(keep);
    for (const auto& [q, v] : fresh) {
      w.value[q] = v;
      w.level[q] = std::uint8_t(r);
    }
  }

  // Write back the box (the window's margin only fed it).
  std::size_t changed = 0;
  for (int z = blo[2]; z < bhi[2]; ++z)
    for (int y = blo[1]; y < bhi[1]; ++y) {
      std::size_t p = data.index(blo[0], y, z);
      std::size_t q = w.index(blo[0], y, z);
      for (int x = blo[0]; x < bhi[0]; ++x, ++p, ++q) {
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
