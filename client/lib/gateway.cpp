// gateway.cpp: sources, fault models and frame encoding.
#include "isostream/client/gateway.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include "isostream/random.hpp"
#include "isostream/wire.hpp"

namespace iso::client {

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
  explicit VolumeSource(Grid g) : grid_(std::move(g)) {}
  const Grid& geometry() const override { return grid_; }
  float value(int x, int y, int z, double) const override {
    const std::size_t p = grid_.index(x, y, z);
    return grid_.valid.get(p) ? grid_.values[p] : std::numeric_limits<float>::quiet_NaN();
  }

 private:
  Grid grid_;
};

enum Stream : std::uint64_t { kDrop = 101, kFail = 102, kBurst = 103, kBurstAt = 104, kStuck = 105, kNoise = 106 };

}  // namespace

std::unique_ptr<SampleSource> make_field_source(Field f, int n, Evolution e, double period_s) {
  return std::make_unique<FieldSource>(f, n, e, period_s);
}

std::unique_ptr<SampleSource> make_volume_source(Grid grid) { return std::make_unique<VolumeSource>(std::move(grid)); }

std::vector<std::pair<Index3, Index3>> tile_boxes(const Index3& dims, int box) {
  std::vector<std::pair<Index3, Index3>> out;
  for (int z = 0; z < dims[2]; z += box)
    for (int y = 0; y < dims[1]; y += box)
      for (int x = 0; x < dims[0]; x += box)
        out.push_back({{x, y, z}, {std::min(box, dims[0] - x), std::min(box, dims[1] - y), std::min(box, dims[2] - z)}});
  return out;
}

BoxFrame build_frame(const SampleSource& src, const FaultModel& fm, const FrameBuilder& fb,
                     std::uint64_t frame_index, double t, std::uint64_t frame_seq) {
  const Grid& g = src.geometry();
  const auto tiles = tile_boxes(g.dims, fb.box);
  const std::size_t tile = std::size_t(frame_index % tiles.size());
  const std::uint64_t sweep = frame_index / tiles.size();
  BoxFrame out;
  out.lo = tiles[tile].first;
  out.size = tiles[tile].second;
  const std::size_t n = std::size_t(out.size[0]) * out.size[1] * out.size[2];
  out.reported.resize(n);
  // Burst: one sub-box of this frame lost.
  const bool burst = fm.burst > 0 && uniform01(fm.seed, kBurst, frame_index) < fm.burst;
  Index3 blo{0, 0, 0};
  for (int a = 0; a < 3; ++a)
    blo[a] = int(uniform01(fm.seed, kBurstAt + std::uint64_t(a), frame_index) * std::max(1, out.size[a] - fm.burst_size + 1));
  const std::uint64_t window = fm.failure_frames > 0 ? sweep / std::uint64_t(fm.failure_frames) : sweep;
  std::size_t s = 0, valid = 0;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (int k = 0; k < out.size[2]; ++k)
    for (int j = 0; j < out.size[1]; ++j)
      for (int i = 0; i < out.size[0]; ++i, ++s) {
        const int x = out.lo[0] + i, y = out.lo[1] + j, z = out.lo[2] + k;
        const std::uint64_t p = g.index(x, y, z);
        const bool stuck = fm.stuck > 0 && uniform01(fm.seed, kStuck, p) < fm.stuck;
        float v = src.value(x, y, z, stuck ? 0.0 : t);
        if (fm.noise > 0 && std::isfinite(v)) v = float(v + fm.noise * gaussian(fm.seed, kNoise, frame_index * 1000003 + p));
        bool lost = fm.dropout > 0 && uniform01(fm.seed, kDrop, frame_index * 0x100000001ull + p) < fm.dropout;
        lost |= fm.sensor_failure > 0 && uniform01(fm.seed, kFail, p * 0x10001ull + window) < fm.sensor_failure;
        lost |= burst && i >= blo[0] && i < blo[0] + fm.burst_size && j >= blo[1] && j < blo[1] + fm.burst_size &&
                k >= blo[2] && k < blo[2] + fm.burst_size;
        out.reported[s] = lost || !std::isfinite(v) ? nan : v;
        valid += !lost && std::isfinite(v);
      }

  auto& f = out.frame;
  f.set_gateway_id(fb.gateway_id);
  f.set_array_id(fb.array_id);
  f.set_frame_seq(frame_seq);
  f.set_capture_unix_ns(wire::now_unix_ns());
  auto* b = f.mutable_box();
  b->set_x0(std::uint32_t(out.lo[0])); b->set_y0(std::uint32_t(out.lo[1])); b->set_z0(std::uint32_t(out.lo[2]));
  b->set_nx(std::uint32_t(out.size[0])); b->set_ny(std::uint32_t(out.size[1])); b->set_nz(std::uint32_t(out.size[2]));
  // Dense costs 4.125 B per sample, sparse about 5 B per valid one.
  if (valid * 5 < n * 4) {
    auto* sp = f.mutable_sparse();
    std::uint64_t prev = 0;
    bool first = true;
    for (std::size_t i = 0; i < n; ++i) {
      if (!std::isfinite(out.reported[i])) continue;
      sp->add_index_delta(std::uint32_t(first ? i : i - prev));
      sp->add_value(out.reported[i]);
      prev = i;
      first = false;
    }
  } else {
    auto* d = f.mutable_dense();
    d->set_values_f32le(std::string(reinterpret_cast<const char*>(out.reported.data()), n * 4));
    if (valid < n) {
      std::string bits((n + 7) / 8, '\0');
      for (std::size_t i = 0; i < n; ++i)
        if (std::isfinite(out.reported[i])) bits[i >> 3] = char(bits[i >> 3] | (1 << (i & 7)));
      d->set_valid_bits(std::move(bits));
    }
  }
  return out;
}

}  // namespace iso::client
