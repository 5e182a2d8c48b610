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

// Stencils per axis, best last; only the best tier present at a point is used.
enum Tier { kNearest, kExtrapolate, kMidpoint, kCubic, kTiers };
// Inverse-difference weights 1 / (floor + d^2): among axes of one tier, the
// one along which the data changes least (the surface's tangent) counts most.
// The floor only keeps equal neighbours from dividing by zero.
constexpr double kWeightFloor = 1e-12;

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

std::size_t fill_missing(const Grid& data, const PointBox& box, int radius, Grid& filled, BitMask& estimated,
                         std::vector<std::size_t>* changed_points) {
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
      // The value at offset `off` along axis a, if it had one before round r.
      auto at = [&](int a, int off, double& v) {
        const int nc = c[a] + off;
        if (nc < 0 || nc >= w.n[a]) return false;
        const std::size_t nq = std::size_t(std::ptrdiff_t(q) + off * stride[a]);
        if (w.level[nq] >= r) return false;
        v = w.value[nq];
        return true;
      };
      std::array<double, kTiers> sum{}, weight{};
      auto put = [&](int tier, double v, double difference) {
        const double wt = 1.0 / (kWeightFloor + difference * difference);
        sum[std::size_t(tier)] += wt * v;
        weight[std::size_t(tier)] += wt;
      };
      for (int a = 0; a < 3; ++a) {
        double m1, p1, m2, p2;
        const bool hm1 = at(a, -1, m1), hp1 = at(a, 1, p1), hm2 = at(a, -2, m2), hp2 = at(a, 2, p2);
        if (hm1 && hp1 && hm2 && hp2) {
          put(kCubic, (-m2 + 4 * m1 + 4 * p1 - p2) / 6, p1 - m1);
        } else if (hm1 && hp1) {
          put(kMidpoint, 0.5 * (m1 + p1), p1 - m1);
        } else {
          if (hm1 && hm2) put(kExtrapolate, 2 * m1 - m2, m1 - m2);
          if (hp1 && hp2) put(kExtrapolate, 2 * p1 - p2, p2 - p1);
          if (hm1 && !hm2) put(kNearest, m1, 0);
          if (hp1 && !hp2) put(kNearest, p1, 0);
        }
      }
      int top = kTiers - 1;
      while (top >= 0 && weight[std::size_t(top)] == 0) --top;
      if (top < 0) {
        open[keep++] = q;  // no neighbour with a value yet: maybe next round
        continue;
      }
      fresh.emplace_back(q, float(sum[std::size_t(top)] / weight[std::size_t(top)]));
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
  fill_missing(data, PointBox{{0, 0, 0}, data.dims}, radius, filled, est);
  if (estimated) *estimated = std::move(est);
  return filled;
}

}  // namespace iso
