// sample_blocks.cpp: see sample_blocks.hpp.
#include "isostream/server/sample_blocks.hpp"

#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>
#include <stdexcept>
#include <string>

#include "isostream/proto/codec.hpp"

namespace isostream::server {

namespace {
constexpr char kLayoutWithoutHistory = 1;  // still read: its missing samples have no history
constexpr char kLayout = 2;
constexpr char kMissingWithHistory = 3;   // a state byte: the value slot holds the packed history

template <class F>
void for_each_point(const Grid& g, const PointBox& b, F&& f) {
  std::size_t i = 0;
  for (int z = b.lo[2]; z < b.lo[2] + b.size[2]; ++z)
    for (int y = b.lo[1]; y < b.lo[1] + b.size[1]; ++y) {
      std::size_t p = g.index(b.lo[0], y, z);
      for (int x = 0; x < b.size[0]; ++x, ++p, ++i) f(i, p);
    }
}
}  // namespace

std::string encode_block(const LiveSurface& s, int block) {
  const PointBox b = s.block_box(block);
  const std::size_t n = std::size_t(b.size[0]) * b.size[1] * b.size[2];
  std::string out(1 + n * 5, '\0');
  out[0] = kLayout;
  char* values = out.data() + 1;
  char* states = values + n * 4;
  const Grid& g = s.grid();
  for_each_point(g, b, [&](std::size_t i, std::size_t p) {
    const SampleState st = s.sample_state(p);
    const std::uint32_t h = s.history(p);
    if (st == SampleState::Missing && has_history(h)) {
      std::memcpy(values + 4 * i, &h, 4);
      states[i] = kMissingWithHistory;
    } else {
      std::memcpy(values + 4 * i, &g.values[p], 4);
      states[i] = char(st);
    }
  });
  return out;
}

void decode_block(const std::string& bytes, int block, int edge, Grid& g, RestoredSamples& out) {
  const PointBox b = block_box(g.dims, edge, block);
  const std::size_t n = std::size_t(b.size[0]) * b.size[1] * b.size[2];
  if (b.size[0] <= 0 || bytes.size() != 1 + n * 5 || (bytes[0] != kLayout && bytes[0] != kLayoutWithoutHistory))
    throw std::runtime_error("block " + std::to_string(block) + " does not fit the grid");
  const bool layout_history = bytes[0] == kLayout;
  const char* values = bytes.data() + 1;
  const char* states = values + n * 4;
  for_each_point(g, b, [&](std::size_t i, std::size_t p) {
    if (layout_history && states[i] == kMissingWithHistory) {
      std::uint32_t h;
      std::memcpy(&h, values + 4 * i, 4);
      g.values[p] = std::numeric_limits<float>::quiet_NaN();
      g.valid.set(p, false);
      if (has_history(h)) out.histories.emplace_back(p, h);
      return;
    }
    float v;
    std::memcpy(&v, values + 4 * i, 4);
    const auto st = SampleState(states[i]);
    const bool valid = st != SampleState::Missing && std::isfinite(v);
    g.values[p] = valid ? v : std::numeric_limits<float>::quiet_NaN();
    g.valid.set(p, valid);
    if (valid && st == SampleState::Held) out.held.push_back(p);
  });
}

void restore_grid(const StoredState& state, const std::string& file, int brick, Grid& grid, float& iso,
                  Estimator& estimator, RestoredSamples& samples, const Index3* stored_dims) {
  auto fail = [&](const std::string& why) {
    throw StoreError("state store " + file + ": " + why + " (--state-reset starts fresh)");
  };
  proto::GridInfo info;
  try {
    info = proto::decode_grid_info(state.info);
  } catch (const std::exception& e) {
    fail(std::string("damaged settings record: ") + e.what());
  }
  auto dims = [](const Index3& d) {
    return std::to_string(d[0]) + "x" + std::to_string(d[1]) + "x" + std::to_string(d[2]);
  };
  const Index3& expected = stored_dims ? *stored_dims : grid.dims;
  if (info.dims != expected || info.brick_size != brick)
    fail("holds a " + dims(info.dims) + " grid in bricks of " + std::to_string(info.brick_size) +
         "; this daemon was started for " + dims(expected) + " in bricks of " + std::to_string(brick));
  if (info.spacing != grid.spacing || info.origin != grid.origin)
    fail("holds another grid spacing or origin than the flags give");
  const int blocks = [&] {
    const Index3 n = block_counts(grid.dims, brick);
    return n[0] * n[1] * n[2];
  }();
  if (int(state.blocks.size()) != blocks)
    fail("holds " + std::to_string(state.blocks.size()) + " sample blocks, the grid has " + std::to_string(blocks));
  for (const auto& [b, bytes] : state.blocks) {
    if (int(b) >= blocks) fail("block " + std::to_string(b) + " is outside the grid");
    try {
      decode_block(bytes, int(b), brick, grid, samples);
    } catch (const std::runtime_error& e) {
      fail(e.what());
    }
  }
  iso = info.isovalue;
  estimator = info.estimator;
}

StoredGrid read_stored_grid(const std::string& dir) {
  if (!std::filesystem::exists(std::filesystem::path(dir) / "isostream.store"))
    throw StoreError("no isostream state store in " + dir + " (isostreamd --state-dir makes one)");
  StoreOptions so;
  so.dir = dir;
  StateStore store(so);
  const std::optional<StoredState> state = store.load();
  if (!state) throw StoreError("state store " + store.data_file() + " holds no state yet");
  StoredGrid out;
  try {
    out.info = proto::decode_grid_info(state->info);
  } catch (const std::exception& e) {
    throw StoreError("state store " + store.data_file() + ": damaged settings record: " + e.what());
  }
  if (state->bus_seq != 0)
    throw StoreError("state store " + store.data_file() + " is a cluster shard's: it holds a window, not the grid");
  try {
    checked_grid_size(out.info.dims);
  } catch (const std::exception& e) {
    throw StoreError("state store " + store.data_file() + ": " + e.what());
  }
  out.grid = make_grid(out.info.dims, out.info.spacing, out.info.origin);
  RestoredSamples samples;
  float iso = out.info.isovalue;
  Estimator estimator = out.info.estimator;
  restore_grid(*state, store.data_file(), out.info.brick_size, out.grid, iso, estimator, samples);
  out.history.assign(out.grid.size(), kNoHistory);
  for (const auto& [p, h] : samples.histories) out.history[p] = h;
  return out;
}

}  // namespace isostream::server
