// sample_blocks.cpp: see sample_blocks.hpp.
#include "isostream/server/sample_blocks.hpp"

#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <string>

#include "isostream/proto/codec.hpp"

namespace isostream::server {

namespace {
constexpr char kLayout = 1;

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
    std::memcpy(values + 4 * i, &g.values[p], 4);
    states[i] = char(s.sample_state(p));
  });
  return out;
}

void decode_block(const std::string& bytes, int block, int edge, Grid& g, std::vector<std::size_t>& held) {
  const PointBox b = block_box(g.dims, edge, block);
  const std::size_t n = std::size_t(b.size[0]) * b.size[1] * b.size[2];
  if (b.size[0] <= 0 || bytes.size() != 1 + n * 5 || bytes[0] != kLayout)
    throw std::runtime_error("block " + std::to_string(block) + " does not fit the grid");
  const char* values = bytes.data() + 1;
  const char* states = values + n * 4;
  for_each_point(g, b, [&](std::size_t i, std::size_t p) {
    float v;
    std::memcpy(&v, values + 4 * i, 4);
    const auto st = SampleState(states[i]);
    const bool valid = st != SampleState::Missing && std::isfinite(v);
    g.values[p] = valid ? v : std::numeric_limits<float>::quiet_NaN();
    g.valid.set(p, valid);
    if (valid && st == SampleState::Held) held.push_back(p);
  });
}

void restore_grid(const StoredState& state, const std::string& file, int brick, Grid& grid, float& iso,
                  Estimator& estimator, std::vector<std::size_t>& held, const Index3* stored_dims) {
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
      decode_block(bytes, int(b), brick, grid, held);
    } catch (const std::runtime_error& e) {
      fail(e.what());
    }
  }
  iso = info.isovalue;
  estimator = info.estimator;
}

}  // namespace isostream::server
