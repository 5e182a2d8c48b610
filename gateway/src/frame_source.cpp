// gateway.cpp: sources, fault models and frame encoding.
#include "isostream/gateway/frame_source.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include "isostream/random.hpp"
#include "isostream/proto/codec.hpp"

namespace isostream::gateway {

namespace {

class FieldSource : public SampleSource {
 public:
  FieldSource(Field f, int n, Evolution e, double period)
      : field_(f), grid_(sample_field(f, n)), evolution_(e), period_(period) {
    const FieldInfo& info = field_info(f);
    extent_ = info.hi[0] - info.lo[0];
    // Pulse amplitude: 2 % of the sampled range, so every field breathes visibly.
    const auto [lo, hi] = std::minmax_element(grid_.values.begin(), grid_.values.end());
    amplitude_ = 0.02 * (double(*hi) - double(*lo));
  }
  const Grid& geometry() const override { return grid_; }
  float value(int x, int y, int z, double t) const override {
    if (evolution_ == Evolution::None || t == 0) return grid_.values[grid_.index(x, y, z)];
    const double phase = std::sin(2 * M_PI * t / period_);
    Vec3 p = grid_.position(x, y, z);
    if (evolution_ == Evolution::Drift) {
      p.x -= 0.08 * extent_ * phase;  // back and forth along x by 8 % of the domain
      return float(field_value(field_, p));
    }
    return float(field_value(field_, p) + amplitude_ * phase);
  }

 private:
  Field field_;
  Grid grid_;
  Evolution evolution_;
  double period_;
  double extent_ = 2, amplitude_ = 0;
};

class VolumeSource : public SampleSource {
 public:
  VolumeSource(Grid g, Evolution e, double period) : grid_(std::move(g)), evolution_(e), period_(period) {
    float lo = std::numeric_limits<float>::infinity(), hi = -lo;
    for (std::size_t p = 0; p < grid_.values.size(); ++p)
      if (grid_.valid.get(p)) lo = std::min(lo, grid_.values[p]), hi = std::max(hi, grid_.values[p]);
    amplitude_ = hi >= lo ? 0.02 * (double(hi) - double(lo)) : 0;
  }
  const Grid& geometry() const override { return grid_; }
  float value(int x, int y, int z, double t) const override {
    const float nan = std::numeric_limits<float>::quiet_NaN();
    if (evolution_ == Evolution::None || t == 0) return at(x, y, z);
    const double phase = std::sin(2 * M_PI * t / period_);
    if (evolution_ == Evolution::Pulse) {
      const float v = at(x, y, z);
      return std::isnan(v) ? nan : float(v + amplitude_ * phase);
    }
    // Drift: the value half a sample (at most) upstream along x.
    const double sx = std::clamp(double(x) - 0.5 * phase, 0.0, double(grid_.dims[0] - 1));
    const int x0 = int(std::floor(sx)), x1 = std::min(x0 + 1, grid_.dims[0] - 1);
    const double f = sx - x0;
    const float a = at(x0, y, z), b = at(x1, y, z);
    if (std::isnan(a) || std::isnan(b)) return nan;
    return float((1 - f) * a + f * b);
  }

 private:
  float at(int x, int y, int z) const {
    const std::size_t p = grid_.index(x, y, z);
    return grid_.valid.get(p) ? grid_.values[p] : std::numeric_limits<float>::quiet_NaN();
  }
  Grid grid_;
  Evolution evolution_;
  double period_;
  double amplitude_ = 0;
};

enum Stream : std::uint64_t { kDrop = 101, kFail = 102, kBurst = 103, kBurstAt = 104, kStuck = 105, kNoise = 106 };

}  // namespace

std::unique_ptr<SampleSource> make_field_source(Field f, int n, Evolution e, double period_s) {
  return std::make_unique<FieldSource>(f, n, e, period_s);
}

std::unique_ptr<SampleSource> make_volume_source(Grid grid, Evolution e, double period_s) {
  return std::make_unique<VolumeSource>(std::move(grid), e, period_s);
}

std::vector<std::pair<Index3, Index3>> tile_boxes(const Index3& dims, int box) {
  std::vector<std::pair<Index3, Index3>> out;
  for (int z = 0; z < dims[2]; z += box)
    for (int y = 0; y < dims[1]; y += box)
      for (int x = 0; x < dims[0]; x += box)
        out.push_back({{x, y, z}, {std::min(box, dims[0] - x), std::min(box, dims[1] - y), std::min(box, dims[2] - z)}});
  return out;
}

std::size_t tiles_in_part(const Index3& dims, const FrameBuilder& fb) {
  const std::size_t tiles = tile_boxes(dims, fb.box).size();
  const int parts = std::max(1, fb.parts), part = std::clamp(fb.part, 1, parts);
  const std::size_t first = tiles * std::size_t(part - 1) / std::size_t(parts);
  return std::max<std::size_t>(1, tiles * std::size_t(part) / std::size_t(parts) - first);
}

proto::SensorFrame build_frame(const SampleSource& src, const FaultModel& fm, const FrameBuilder& fb,
                     std::uint64_t frame_index, double t, std::uint64_t frame_seq) {
  const Grid& g = src.geometry();
  const auto tiles = tile_boxes(g.dims, fb.box);
  const int parts = std::max(1, fb.parts), part = std::clamp(fb.part, 1, parts);
  const std::size_t first = tiles.size() * std::size_t(part - 1) / std::size_t(parts);
  const std::size_t mine = tiles_in_part(g.dims, fb);
  const std::size_t tile = std::min(tiles.size() - 1, first + std::size_t(frame_index % mine));
  const std::uint64_t sweep = frame_index / mine;
  proto::SensorFrame out;
  out.box.lo = tiles[tile].first;
  out.box.size = tiles[tile].second;
  const std::size_t n = out.box.count();
  out.samples.resize(n);
  // Burst: one sub-box of this frame lost.
  const bool burst = fm.burst > 0 && uniform01(fm.seed, kBurst, frame_index) < fm.burst;
  Index3 blo{0, 0, 0};
  for (int a = 0; a < 3; ++a)
    blo[a] = int(uniform01(fm.seed, kBurstAt + std::uint64_t(a), frame_index) * std::max(1, out.box.size[a] - fm.burst_size + 1));
  const std::uint64_t window = fm.failure_frames > 0 ? sweep / std::uint64_t(fm.failure_frames) : sweep;
  std::size_t s = 0;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (int k = 0; k < out.box.size[2]; ++k)
    for (int j = 0; j < out.box.size[1]; ++j)
      for (int i = 0; i < out.box.size[0]; ++i, ++s) {
        const int x = out.box.lo[0] + i, y = out.box.lo[1] + j, z = out.box.lo[2] + k;
        const std::uint64_t p = g.index(x, y, z);
        const bool stuck = fm.stuck > 0 && uniform01(fm.seed, kStuck, p) < fm.stuck;
        float v = src.value(x, y, z, stuck ? 0.0 : t);
        if (fm.noise > 0 && std::isfinite(v)) v = float(v + fm.noise * gaussian(fm.seed, kNoise, frame_index * 1000003 + p));
        bool lost = fm.dropout > 0 && uniform01(fm.seed, kDrop, frame_index * 0x100000001ull + p) < fm.dropout;
        lost |= fm.sensor_failure > 0 && uniform01(fm.seed, kFail, p * 0x10001ull + window) < fm.sensor_failure;
        lost |= burst && i >= blo[0] && i < blo[0] + fm.burst_size && j >= blo[1] && j < blo[1] + fm.burst_size &&
                k >= blo[2] && k < blo[2] + fm.burst_size;
        out.samples[s] = lost || !std::isfinite(v) ? nan : v;
      }
  out.gateway_id = fb.gateway_id;
  out.array_id = fb.array_id;
  out.frame_seq = frame_seq;
  out.capture_unix_ns = proto::now_unix_ns();
  return out;
}

void apply_frame(Grid& grid, const proto::SensorFrame& f) {
  std::size_t s = 0;
  for (int k = 0; k < f.box.size[2]; ++k)
    for (int j = 0; j < f.box.size[1]; ++j)
      for (int i = 0; i < f.box.size[0]; ++i, ++s) {
        const std::size_t p = grid.index(f.box.lo[0] + i, f.box.lo[1] + j, f.box.lo[2] + k);
        const bool valid = std::isfinite(f.samples[s]);
        grid.values[p] = valid ? f.samples[s] : std::numeric_limits<float>::quiet_NaN();
        grid.valid.set(p, valid);
      }
}

}  // namespace isostream::gateway
