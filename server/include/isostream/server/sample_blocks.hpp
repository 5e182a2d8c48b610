// sample_blocks.hpp: the data grid as the state store keeps it, in blocks of
// brick_size^3 samples (LiveSurface::block_box), each encoded as
//   u8 layout version (1) | n float32 values (NaN = missing) | n state bytes
// with n the block's sample count (x fastest) and states 0 missing,
// 1 measured, 2 held. Estimated samples are not stored: the estimate is a
// function of the data, recomputed on restore.
#pragma once
#include <cstddef>
#include <string>
#include <vector>

#include "isostream/grid.hpp"
#include "isostream/server/live_surface.hpp"
#include "isostream/server/state_store.hpp"

namespace isostream::server {

std::string encode_block(const LiveSurface& surface, int block);

// Writes block `block` of a grid of `dims` cut in blocks of `edge` into
// `grid` (values and validity) and appends the indices of held samples to
// `held`. Throws std::runtime_error when the bytes do not fit the block.
void decode_block(const std::string& bytes, int block, int edge, Grid& grid, std::vector<std::size_t>& held);

// Loads a stored state into `grid`, which the flags built (its dims,
// spacing and origin must match the store's, and `brick` its brick size; a
// mismatch or a damaged record throws StoreError naming the file). Sets the
// stored isovalue and estimator, which Control may have changed since the
// flags were written, and lists the held samples. A cluster shard's grid is
// a window: the store's GridInfo names the whole grid's dims, `stored_dims`.
void restore_grid(const StoredState& state, const std::string& file, int brick, Grid& grid, float& iso,
                  Estimator& estimator, std::vector<std::size_t>& held, const Index3* stored_dims = nullptr);

}  // namespace isostream::server
