// missing.cpp: the outward fill of missing.hpp.
#include "isostream/missing.hpp"
#include "isostream/parallel.hpp"
#include "isostream/sample_history.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <numeric>

namespace isostream {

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
// The largest region (points) whose cold lines fill_near_source requests
// ahead: a frame's (20^3 at the default radius) and then some.
constexpr std::size_t kRequestedPoints = std::size_t(1) << 16;
// The whole-grid fill's slab thickness (rounded up to whole mask words):
// its window adds 2 * estimate_reach layers, 25 % of 32 at the default radius.
constexpr int kFillSlabLayers = 32;

// The working window: `box` grown by estimate_reach(radius) and clamped to the grid, with
// a level per point (0 = data, r = estimated in round r, kNone = no value).
struct Window {
  Index3 lo, n;
  std::unique_ptr<float[]> value;  // not initialised: only copied rows and estimates are read
  std::vector<std::uint8_t> level;
  std::size_t index(int x, int y, int z) const {
    return (std::size_t(z - lo[2]) * std::size_t(n[1]) + std::size_t(y - lo[1])) * std::size_t(n[0]) + std::size_t(x - lo[0]);
  }
};

// A window point without data, with its window coordinates (kept so that no
// later step divides an index back into them).
struct Open {
  std::size_t q;
  int x, y, z;
};

// Whether (x, y, z) lies in [lo, hi) on every axis.
bool within(const Index3& lo, const Index3& hi, int x, int y, int z) {
  return x >= lo[0] && x < hi[0] && y >= lo[1] && y < hi[1] && z >= lo[2] && z < hi[2];
}

// The linear offsets of the kriging taps in an array with row stride `sy`
// and layer stride `sz` (the grid's, or a window's).
std::array<std::ptrdiff_t, kKrigingTaps> tap_offsets(std::ptrdiff_t sy, std::ptrdiff_t sz) {
  std::array<std::ptrdiff_t, kKrigingTaps> off{};
  for (int t = 0; t < kKrigingTaps; ++t) {
    const auto& o = kriging_taps()[std::size_t(t)];
    off[std::size_t(t)] = o[0] + o[1] * sy + o[2] * sz;
  }
  return off;
}

// An estimate as stored: accepted data may be any finite float, and an
// estimate near the range's ends must not round to infinity.
float stored_estimate(double v) {
  return float(std::clamp(v, double(-std::numeric_limits<float>::max()), double(std::numeric_limits<float>::max())));
}

// One point's new state written to `filled` and `estimated`. Its index is
// always stored at `next` and kept (next advances) only if its value or
// validity changed: the comparison reads cold memory, so it is branch-free.
struct WriteBack {
  Grid& filled;
  BitMask& estimated;
  std::size_t* next;
  std::ptrdiff_t est_change = 0;
  void operator()(std::size_t p, bool valid, float v, bool now_estimated) {
    if (!valid) v = std::numeric_limits<float>::quiet_NaN();
    std::uint32_t new_bits, old_bits;
    std::memcpy(&new_bits, &v, sizeof v);
    std::memcpy(&old_bits, &filled.values[p], sizeof v);
    const bool differs = (valid != filled.valid.get(p)) | (valid & (new_bits != old_bits));
    *next = p;
    next += differs;
    filled.values[p] = v;
    filled.valid.set(p, valid);
    est_change += std::ptrdiff_t(now_estimated) - std::ptrdiff_t(estimated.get(p));
    estimated.set(p, now_estimated);
  }
};

// The daemon's frame in its common case: every point of the box without data
// within 2 * radius of `source` has data among its 6 neighbours. Then all of
// them get their value in round 1, from data taps only, and those that can
// depend on `source` lie within 2 of it; the rest of the box keeps its
// values (the general path would rewrite points without any value, and they
// already have none). So they are estimated straight from `data`: no window,
// no levels, no copy. Same values and the same changed points as the
// general path (tests/test_missing.cpp compares the two).
// Returns false, having written nothing, when the case does not hold.
bool fill_near_source(const Grid& data, const Index3& blo, const Index3& bhi, const PointBox& source, int radius,
                      const KrigingModel& model, const std::uint32_t* history, Grid& filled, BitMask& estimated,
                      std::vector<std::size_t>& out, std::ptrdiff_t& est_change, std::size_t& changed) {
  const auto& taps = kriging_taps();
  Index3 slo, shi, clo, chi, wlo, whi;  // source; points checked (within 2r of it, in the box); written (in it)
  for (int a = 0; a < 3; ++a) {
    slo[a] = source.lo[a];
    shi[a] = source.lo[a] + source.size[a];
    clo[a] = std::max(blo[a], slo[a] - 2 * radius);
    chi[a] = std::max(clo[a], std::min(bhi[a], shi[a] + 2 * radius));
    wlo[a] = std::clamp(slo[a], blo[a], bhi[a]);
    whi[a] = std::clamp(shi[a], wlo[a], bhi[a]);
  }
  struct Need {
    std::size_t p;
    int x, y, z;
    float value;
  };
  std::vector<Need> need;
  // The cold-line requests below pay for a frame's box; a whole-grid slab's
  // lines would be evicted before they are read.
  const bool request = std::size_t(chi[0] - clo[0]) * std::size_t(chi[1] - clo[1]) * std::size_t(chi[2] - clo[2]) <=
                       kRequestedPoints;
  const std::size_t strides[3] = {1, data.stride(1), data.stride(2)};
  for (int z = clo[2]; z < chi[2]; ++z)
    for (int y = clo[1]; y < chi[1]; ++y) {
      const std::size_t row = data.index(0, y, z);
      // The taps' values are read below: requested now (2 lines a row).
      if (request) {
        for (int x = clo[0]; x < chi[0]; x += 16) __builtin_prefetch(&data.values[row + std::size_t(x)]);
        if (chi[0] > clo[0]) __builtin_prefetch(&data.values[row + std::size_t(chi[0] - 1)]);
      }
      for (int x0 = clo[0]; x0 < chi[0]; x0 += 64) {
        const int len = std::min(64, chi[0] - x0);
        const std::uint64_t in_chunk = len == 64 ? ~std::uint64_t{0} : (std::uint64_t{1} << len) - 1;
        for (std::uint64_t none = ~data.valid.bits(row + std::size_t(x0), len) & in_chunk; none; none &= none - 1) {
          const int x = x0 + std::countr_zero(none);
          const std::size_t p = row + std::size_t(x);
          const int c[3] = {x, y, z};
          bool gate = false;
          for (int a = 0; a < 3 && !gate; ++a)
            gate = (c[a] > 0 && data.valid.get(p - strides[a])) || (c[a] + 1 < data.dims[a] && data.valid.get(p + strides[a]));
          if (!gate) return false;  // a value from round 2 or later, or none: the general path
          if (x >= slo[0] - 2 && x < shi[0] + 2 && y >= slo[1] - 2 && y < shi[1] + 2 && z >= slo[2] - 2 && z < shi[2] + 2)
            need.push_back({p, x, y, z, 0.0f});
        }
      }
    }
  // The write-back's lines of `filled` and `estimated` are cold: requested
  // now, so that their misses overlap the estimates (as the general path).
  for (int z = wlo[2]; z < whi[2] && request; ++z)
    for (int y = wlo[1]; y < whi[1]; ++y) {
      const std::size_t p = data.index(wlo[0], y, z);
      for (int x = wlo[0]; x < whi[0]; x += 16) {
        __builtin_prefetch(&filled.values[p + std::size_t(x - wlo[0])], 1);
        __builtin_prefetch(&filled.valid.words()[(p + std::size_t(x - wlo[0])) >> 6], 1);
        __builtin_prefetch(&estimated.words()[(p + std::size_t(x - wlo[0])) >> 6], 1);
      }
    }
  // The estimates: the taps with data (those off the grid are absent).
  const auto tap_offset = tap_offsets(std::ptrdiff_t(strides[1]), std::ptrdiff_t(strides[2]));
  const std::ptrdiff_t sy = std::ptrdiff_t(strides[1]), sz = std::ptrdiff_t(strides[2]);
  for (Need& n : need) {
    std::uint32_t present = 0;
    double values[kKrigingTaps];
    const bool interior = n.x >= 2 && n.y >= 2 && n.z >= 2 && n.x + 2 < data.dims[0] && n.y + 2 < data.dims[1] &&
                          n.z + 2 < data.dims[2];
    if (interior) {
      // Every tap is on the grid: the block's presence as 9 rows of 3 bits
      // (taps 3r .. 3r + 2 in kriging_taps' order; the centre row keeps its
      // two ends), then the 6 axis taps; the values read without a test,
      // since estimate() ignores those of absent taps.
      const std::ptrdiff_t c = std::ptrdiff_t(n.p);
      int shift = 0;
      for (int dz = -1; dz <= 1; ++dz)
        for (int dy = -1; dy <= 1; ++dy) {
          const auto row = std::uint32_t(data.valid.bits(std::size_t(c + dz * sz + dy * sy - 1), 3));
          const bool centre = dz == 0 && dy == 0;
          present |= (centre ? (row & 1u) | ((row >> 1) & 2u) : row) << shift;
          shift += centre ? 2 : 3;
        }
      present |= std::uint32_t(data.valid.get(std::size_t(c - 2))) << 26 | std::uint32_t(data.valid.get(std::size_t(c + 2))) << 27 |
                 std::uint32_t(data.valid.get(std::size_t(c - 2 * sy))) << 28 |
                 std::uint32_t(data.valid.get(std::size_t(c + 2 * sy))) << 29 |
                 std::uint32_t(data.valid.get(std::size_t(c - 2 * sz))) << 30 |
                 std::uint32_t(data.valid.get(std::size_t(c + 2 * sz))) << 31;
      for (int t = 0; t < kKrigingTaps; ++t) values[t] = double(data.values[std::size_t(c + tap_offset[std::size_t(t)])]);
      double v = 0;
      model.estimate(present, values, v);  // the gate guarantees a present tap
      n.value = stored_estimate(history ? v + double(history_residual(history[n.p])) : v);
      continue;
    }
    for (int t = 0; t < kKrigingTaps; ++t) {
      const auto& o = taps[std::size_t(t)];
      const int x = n.x + o[0], y = n.y + o[1], z = n.z + o[2];
      const bool inside = interior || (x >= 0 && y >= 0 && z >= 0 && x < data.dims[0] && y < data.dims[1] && z < data.dims[2]);
      const std::size_t q = inside ? std::size_t(std::ptrdiff_t(n.p) + tap_offset[std::size_t(t)]) : n.p;
      const bool has = inside && data.valid.get(q);
      present |= std::uint32_t(has) << t;
      values[t] = has ? double(data.values[q]) : 0.0;
    }
    double v = 0;
    model.estimate(present, values, v);  // the gate guarantees a present tap
    n.value = stored_estimate(history ? v + double(history_residual(history[n.p])) : v);
  }
  // Write back: every point of the source (data or a needed estimate), then
  // the needed estimates outside it, each in scan order.
  const std::size_t out0 = out.size();
  std::size_t outside = 0;
  for (const Need& n : need) outside += !within(wlo, whi, n.x, n.y, n.z);
  out.resize(out0 + std::size_t(whi[0] - wlo[0]) * std::size_t(whi[1] - wlo[1]) * std::size_t(whi[2] - wlo[2]) + outside);
  WriteBack write{filled, estimated, out.data() + out0};
  // The source's points, a row of up to 64 at a time: every one gets a value
  // (its data, or an estimate, always needed there), so the row's validity
  // becomes all ones and its estimated bits the complement of its data's,
  // written as words; a point changed if it had no value or another one.
  std::size_t k = 0;  // the next needed estimate, in scan order
  for (int z = wlo[2]; z < whi[2]; ++z)
    for (int y = wlo[1]; y < whi[1]; ++y) {
      std::size_t p = data.index(wlo[0], y, z);
      for (int x0 = wlo[0]; x0 < whi[0]; x0 += 64) {
        const int len = std::min(64, whi[0] - x0);
        const std::uint64_t all = len == 64 ? ~std::uint64_t{0} : (std::uint64_t{1} << len) - 1;
        const std::size_t p0 = p;
        const std::uint64_t has = data.valid.bits(p0, len), had = filled.valid.bits(p0, len);
        const std::uint64_t was_estimated = estimated.bits(p0, len);
        for (int i = 0; i < len; ++i, ++p) {
          float v;
          if ((has >> i) & 1u) {
            v = data.values[p];
          } else {
            while (k + 1 < need.size() && need[k].p < p) ++k;
            v = need[k].value;  // need[k].p == p: within the source, always needed
          }
          std::uint32_t new_bits, old_bits;
          std::memcpy(&new_bits, &v, sizeof v);
          std::memcpy(&old_bits, &filled.values[p], sizeof v);
          *write.next = p;
          write.next += !((had >> i) & 1u) | (new_bits != old_bits);
          filled.values[p] = v;
        }
        filled.valid.set_bits(p0, len, all);
        estimated.set_bits(p0, len, ~has & all);
        write.est_change += std::popcount(~has & all) - std::popcount(was_estimated);
      }
    }
  for (const Need& n : need)
    if (!within(wlo, whi, n.x, n.y, n.z)) write(n.p, true, n.value, true);
  changed = std::size_t(write.next - (out.data() + out0));
  out.resize(out0 + changed);
  est_change = write.est_change;
  return true;
}

}  // namespace

std::size_t fill_missing(const Grid& data, const PointBox& box, int radius, const KrigingModel& model, Grid& filled,
                         BitMask& estimated, std::vector<std::size_t>* changed_points, const PointBox* source,
                         std::ptrdiff_t* estimated_change, const std::uint32_t* history) {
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
  if (estimated_change) *estimated_change = 0;
  if (bhi[0] <= blo[0] || bhi[1] <= blo[1] || bhi[2] <= blo[2]) return 0;
  if (source && radius >= 1) {
    std::vector<std::size_t> local;
    std::ptrdiff_t est_change = 0;
    std::size_t changed = 0;
    if (fill_near_source(data, blo, bhi, *source, radius, model, history, filled, estimated,
                         changed_points ? *changed_points : local, est_change, changed)) {
      if (estimated_change) *estimated_change = est_change;
      return changed;
    }
  }
  const std::size_t count = std::size_t(w.n[0]) * w.n[1] * w.n[2];
  w.value.reset(new float[count]);
  w.level.assign(count, 0);
  // The points without data, from the validity bits of every window row, a
  // word at a time; and the values of the rows an estimate can read as taps
  // (the box grown by the taps' reach of 2). The rest of the window only
  // feeds levels, except where an estimate outside that region is needed
  // (a chain through round 2 or later), which reads its data taps from
  // `data` itself. Most of the window lies outside the frame that changed,
  // so its rows are cold: copying (and scanning) only what is read took
  // about a third off a one-brick frame's fill, timed ad hoc.
  Index3 vlo, vhi;  // the copied region, in window coordinates
  for (int a = 0; a < 3; ++a) {
    vlo[a] = std::max(0, blo[a] - 2 - w.lo[a]);
    vhi[a] = std::min(w.n[a], bhi[a] + 2 - w.lo[a]);
  }
  std::vector<Open> open;  // window points still without a value
  const int chunks = (w.n[0] + 63) / 64;
  for (int z = 0; z < w.n[2]; ++z)
    for (int y = 0; y < w.n[1]; ++y) {
      const std::size_t q = w.index(w.lo[0], w.lo[1] + y, w.lo[2] + z);
      const std::size_t p = data.index(w.lo[0], w.lo[1] + y, w.lo[2] + z);
      if (y >= vlo[1] && y < vhi[1] && z >= vlo[2] && z < vhi[2])
        std::memcpy(&w.value[q + std::size_t(vlo[0])], &data.values[p + std::size_t(vlo[0])],
                    std::size_t(vhi[0] - vlo[0]) * sizeof(float));
      for (int c = 0; c < chunks; ++c) {
        const int x0 = 64 * c, len = std::min(64, w.n[0] - x0);
        const std::uint64_t in_chunk = len == 64 ? ~std::uint64_t{0} : (std::uint64_t{1} << len) - 1;
        for (std::uint64_t none = ~data.valid.bits(p + std::size_t(x0), len) & in_chunk; none; none &= none - 1) {
          const int x = x0 + std::countr_zero(none);
          w.level[q + std::size_t(x)] = kNone;
          open.push_back({q + std::size_t(x), x, y, z});
        }
      }
    }
  auto copied = [&](int x, int y, int z) { return within(vlo, vhi, x, y, z); };

  Index3 slo{0, 0, 0}, shi{0, 0, 0};
  if (source)
    for (int a = 0; a < 3; ++a) {
      slo[a] = source->lo[a];
      shi[a] = source->lo[a] + source->size[a];
    }
  // Where the write-back visits every point: the source within the box (all
  // of the box without one). Elsewhere it visits only points without data.
  Index3 clo = blo, chi = bhi;
  if (source)
    for (int a = 0; a < 3; ++a) {
      clo[a] = std::clamp(slo[a], blo[a], bhi[a]);
      chi[a] = std::clamp(shi[a], clo[a], bhi[a]);
    }
  // The points without data in the box but outside that region: the rest
  // of what the write-back may visit (the levels below consume `open`).
  std::vector<Open> outside;
  if (source)
    for (const Open& o : open) {
      const int x = w.lo[0] + o.x, y = w.lo[1] + o.y, z = w.lo[2] + o.z;
      if (within(blo, bhi, x, y, z) && !within(clo, chi, x, y, z)) outside.push_back(o);
    }
  // The write-back's lines of `filled` and `estimated` are cold too: they
  // are requested now, so that their misses overlap the estimation below
  // instead of stalling the write-back (a one-brick frame's: its source's
  // rows and a few hundred scattered points).
  auto prefetch_point = [&](std::size_t p) {
    __builtin_prefetch(&filled.values[p], 1);
    __builtin_prefetch(&filled.valid.words()[p >> 6], 1);
    __builtin_prefetch(&estimated.words()[p >> 6], 1);
  };
  if (source && chi[0] > clo[0]) {
    for (int z = clo[2]; z < chi[2]; ++z)
      for (int y = clo[1]; y < chi[1]; ++y) {
        const std::size_t p = data.index(clo[0], y, z);
        for (int x = 0; x < chi[0] - clo[0]; x += 16) prefetch_point(p + std::size_t(x));
        prefetch_point(p + std::size_t(chi[0] - clo[0] - 1));
      }
  }
  for (const Open& o : outside) prefetch_point(data.index(w.lo[0] + o.x, w.lo[1] + o.y, w.lo[2] + o.z));

  const std::ptrdiff_t stride[3] = {1, std::ptrdiff_t(w.n[0]), std::ptrdiff_t(w.n[0]) * w.n[1]};
  // Chebyshev distance from window point c to a box [lo, hi) of the grid.
  auto distance = [&](const Open& c, const Index3& lo, const Index3& hi) {
    int d = 0;
    const int g[3] = {w.lo[0] + c.x, w.lo[1] + c.y, w.lo[2] + c.z};
    for (int a = 0; a < 3; ++a) d = std::max({d, lo[a] - g[a], g[a] - (hi[a] - 1)});
    return d;
  };

  // Levels first, from the gate alone: in round r a point without a value
  // gets one when a 6-neighbour had one before round r (so exactly the
  // points within L1 distance `radius` of data get values).
  std::vector<std::vector<Open>> by_level(std::size_t(radius) + 1);
  std::vector<Open> fresh;
  for (int r = 1; r <= radius && !open.empty(); ++r) {
    fresh.clear();
    std::size_t keep = 0;
    for (const Open& o : open) {
      const int c[3] = {o.x, o.y, o.z};
      bool gate = false;
      for (int a = 0; a < 3 && !gate; ++a)
        for (int off : {-1, 1}) {
          const int nc = c[a] + off;
          if (nc >= 0 && nc < w.n[a] && w.level[std::size_t(std::ptrdiff_t(o.q) + off * stride[a])] < r) gate = true;
        }
      if (gate) fresh.push_back(o);
      else open[keep++] = o;
    }
    open.resize(keep);
    for (const Open& o : fresh) w.level[o.q] = std::uint8_t(r);
    by_level[std::size_t(r)].swap(fresh);
  }

  // Which estimates to compute: those of the box (with `source`, only those
  // that can depend on it: an estimate of round r reads data within 2r), and
  // every estimate those read, round by round downwards. Nothing else can
  // reach the box, so the window's clipped margin never enters a value.
  std::vector<std::uint8_t> need(count, 0);
  for (int r = 1; r <= radius; ++r)
    for (const Open& o : by_level[std::size_t(r)])
      if (distance(o, blo, bhi) == 0 && (!source || distance(o, slo, shi) <= 2 * r)) need[o.q] = 1;
  // The taps' offsets in the window; a point at least 2 from every window
  // face has all 32 inside, the rest check each tap.
  const auto tap_offset = tap_offsets(stride[1], stride[2]);
  auto tap_inside = [&](const Open& c, int t) {
    const auto& o = taps[std::size_t(t)];
    const int x = c.x + o[0], y = c.y + o[1], z = c.z + o[2];
    return x >= 0 && y >= 0 && z >= 0 && x < w.n[0] && y < w.n[1] && z < w.n[2];
  };
  auto interior = [&](const Open& c) {
    return c.x >= 2 && c.y >= 2 && c.z >= 2 && c.x < w.n[0] - 2 && c.y < w.n[1] - 2 && c.z < w.n[2] - 2;
  };
  for (int r = radius; r >= 2; --r)
    for (const Open& o : by_level[std::size_t(r)]) {
      if (!need[o.q]) continue;
      const bool all_inside = interior(o);
      for (int t = 0; t < kKrigingTaps; ++t) {
        if (!all_inside && !tap_inside(o, t)) continue;
        const std::size_t nq = std::size_t(std::ptrdiff_t(o.q) + tap_offset[std::size_t(t)]);
        if (w.level[nq] >= 1 && w.level[nq] < r) need[nq] = 1;
      }
    }

  // Values, round by round: a point of round r reads only points of earlier
  // rounds (data or estimates computed above), so the order within a round
  // does not matter.
  for (int r = 1; r <= radius; ++r)
    for (const Open& o : by_level[std::size_t(r)]) {
      if (!need[o.q]) continue;
      // The taps with a value before round r; those outside the window (or
      // the grid) count as absent.
      std::uint32_t present = 0;
      double values[kKrigingTaps];
      const bool all_inside = interior(o);
      // Data taps outside the copied region are read from `data`.
      const bool all_copied = copied(o.x - 2, o.y - 2, o.z - 2) && copied(o.x + 2, o.y + 2, o.z + 2);
      for (int t = 0; t < kKrigingTaps; ++t) {
        const bool inside = all_inside || tap_inside(o, t);
        const std::size_t nq = inside ? std::size_t(std::ptrdiff_t(o.q) + tap_offset[std::size_t(t)]) : o.q;
        const bool has = inside && w.level[nq] < r;
        present |= std::uint32_t(has) << t;
        float v = has ? w.value[nq] : 0.0f;
        if (has && !all_copied && w.level[nq] == 0) {
          const auto& d = taps[std::size_t(t)];
          if (!copied(o.x + d[0], o.y + d[1], o.z + d[2]))
            v = data.values[data.index(w.lo[0] + o.x + d[0], w.lo[1] + o.y + d[1], w.lo[2] + o.z + d[2])];
        }
        values[t] = double(v);
      }
      double v = 0;
      model.estimate(present, values, v);  // the gate guarantees a present tap
      // A residual is kept against the round-1 estimate (data taps only):
      // it is added there and nowhere else (sample_history.hpp).
      if (history && r == 1) v += double(history_residual(history[data.index(w.lo[0] + o.x, w.lo[1] + o.y, w.lo[2] + o.z)]));
      w.value[o.q] = stored_estimate(v);
    }

  // Write back the box (the window's margin only fed it). The comparison
  // with `filled` reads cold memory, so it is branch-free: a point's index is
  // always written to the output, and kept only if the point changed.
  std::vector<std::size_t> local_changed;
  std::vector<std::size_t>& out = changed_points ? *changed_points : local_changed;
  const std::size_t out0 = out.size();
  out.resize(out0 + std::size_t(bhi[0] - blo[0]) * std::size_t(bhi[1] - blo[1]) * std::size_t(bhi[2] - blo[2]));
  WriteBack write_back{filled, estimated, out.data() + out0};
  auto write = [&](std::size_t p, std::size_t q) {
    const bool valid = w.level[q] != kNone;
    write_back(p, valid, valid ? w.value[q] : 0.0f, valid && w.level[q] > 0);  // no value read where none was set
  };
  // What can change: every point where `data` changed (all of the box
  // without `source`), and elsewhere the points without data whose value can
  // depend on `source` or that have none; an estimate that cannot depend on
  // it is kept, and so is data outside it (`filled` holds it already).
  for (int z = clo[2]; z < chi[2]; ++z)
    for (int y = clo[1]; y < chi[1]; ++y) {
      std::size_t p = data.index(clo[0], y, z);
      std::size_t q = w.index(clo[0], y, z);
      for (int x = clo[0]; x < chi[0]; ++x, ++p, ++q) {
        if (w.level[q] != 0 && w.level[q] != kNone && !need[q]) continue;  // cannot depend on `source`: kept
        write(p, q);
      }
    }
  for (const Open& o : outside)
    if (w.level[o.q] == kNone || need[o.q]) write(data.index(w.lo[0] + o.x, w.lo[1] + o.y, w.lo[2] + o.z), o.q);
  const std::size_t changed = std::size_t(write_back.next - (out.data() + out0));
  out.resize(out0 + changed);
  if (estimated_change) *estimated_change = write_back.est_change;
  return changed;
}

Grid fill_missing(const Grid& data, int radius, BitMask* estimated, int threads, const std::uint32_t* history) {
  // The box version reads valid samples as data: a valid sample that is not
  // finite is made missing first (on a copy, and only if there is one).
  const Grid* source = &data;
  Grid clean;
  for (std::size_t p = 0; p < data.size(); ++p)
    if (data.valid.get(p) && !std::isfinite(data.values[p])) {
      if (source == &data) clean = data, source = &clean;
      clean.valid.set(p, false);
      clean.values[p] = std::numeric_limits<float>::quiet_NaN();
    }
  Grid filled = *source;
  BitMask est(data.size(), false);
  // In slabs of z layers, each filled as a box: a box's result equals the
  // whole-grid pass's there (missing.hpp), and a slab's window is a few
  // megabytes where the whole grid's would be four arrays of the grid's
  // size. Slabs start on a 64-sample boundary, so no two workers write one
  // word of the validity and estimated masks.
  const KrigingModel model(data.spacing);
  const std::size_t layer = std::size_t(data.dims[0]) * std::size_t(data.dims[1]);
  const int align = int(64 / std::gcd<std::size_t>(layer, 64));  // layers per 64-sample boundary
  const int thick = std::max(align, (kFillSlabLayers + align - 1) / align * align);
  const int slabs = (data.dims[2] + thick - 1) / thick;
  parallel_for(std::size_t(slabs), threads, [&](std::size_t k, int) {
    const int z0 = int(k) * thick;
    const PointBox slab{{0, 0, z0}, {data.dims[0], data.dims[1], std::min(thick, data.dims[2] - z0)}};
    // The slab is where `filled` differs from a fill of `data` (it holds no
    // estimates yet): told so, the fill takes its fast path where it holds.
    fill_missing(*source, slab, radius, model, filled, est, nullptr, &slab, nullptr, history);
  });
  if (estimated) *estimated = std::move(est);
  return filled;
}

}  // namespace isostream
