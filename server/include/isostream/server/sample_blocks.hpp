// sample_blocks.hpp: the data grid as the state store keeps it, in blocks of
// brick_size^3 samples (LiveSurface::block_box), each encoded as
//   u8 layout version (2) | n 32-bit value slots | n state bytes
// with n the block's sample count (x fastest) and states 0 missing,
// 1 measured, 2 held (slot: the float32 value, NaN when missing) and
// 3 missing with a history (slot: the packed history, sample_history.hpp),
// so a history costs the store nothing. Layout 1 (no state 3) is still
// read. Estimated samples are not stored: the estimate is a function of the
// data and the histories, recomputed on restore.
#pragma once
#include <cstddef>
#include <string>
#include <vector>

#include "isostream/grid.hpp"
#include "isostream/proto/messages.hpp"
#include "isostream/server/live_surface.hpp"
#include "isostream/server/state_store.hpp"

namespace isostream::server {

std::string encode_block(const LiveSurface& surface, int block);

// What a stored state says beyond values and validity: the held samples and
// the histories of missing ones (index, packed), for LiveSurface's
// restore_held and restore_history.
struct RestoredSamples {
  std::vector<std::size_t> held;
  std::vector<std::pair<std::size_t, std::uint32_t>> histories;
};

// Writes block `block` of a grid of `dims` cut in blocks of `edge` into
// `grid` (values and validity) and appends its held samples and histories
// to `out`. Throws std::runtime_error when the bytes do not fit the block.
void decode_block(const std::string& bytes, int block, int edge, Grid& grid, RestoredSamples& out);

// Loads a stored state into `grid`, which the flags built (its dims,
// spacing and origin must match the store's, and `brick` its brick size; a
// mismatch or a damaged record throws StoreError naming the file). Sets the
// stored isovalue and estimator, which Control may have changed since the
// flags were written, and lists the held samples and histories. A cluster shard's grid is
// a window: the store's GridInfo names the whole grid's dims, `stored_dims`.
void restore_grid(const StoredState& state, const std::string& file, int brick, Grid& grid, float& iso,
                  Estimator& estimator, RestoredSamples& samples, const Index3* stored_dims = nullptr);

// A daemon's stored state as a whole grid, for an offline extraction that
// reproduces its surface (isostream extract --state-dir): the data, the
// settings it last published under, and every sample's packed history
// (kNoHistory where none; sample_history.hpp). Held samples count as data.
struct StoredGrid {
  Grid grid;
  proto::GridInfo info;   // dims, spacing, origin, brick, isovalue, estimator, missing policy and radius
  std::vector<std::uint32_t> history;
};

// Reads DIR's state store, which no daemon may hold open. Throws StoreError
// naming what is wrong: no store in DIR, a damaged record, a cluster shard's
// store (a window of a grid, not a whole one).
StoredGrid read_stored_grid(const std::string& dir);

}  // namespace isostream::server
