// piece_wire.hpp: a frame piece as one bus message. The single daemon's
// frame is three ZeroMQ parts ([topic][header][payload], docs/PROTOCOL.md);
// on the bus the same three byte strings travel in one message, each
// preceded by its length (u32, little-endian), so a shard decodes a piece
// with the single daemon's decoder and limits.
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <string_view>

#include "isostream/proto/messages.hpp"

namespace isostream::cluster {

// The message for frame `f` (its box is the piece's), from gateway `f.gateway_id`.
std::string pack_frame(const proto::SensorFrame& f);
std::string pack_parts(std::string_view topic, std::string_view header, std::string_view payload);

// The three parts of `data`; false when it is not three length-prefixed
// parts that fill it exactly. The views point into `data`.
bool unpack_parts(std::string_view data, std::array<std::string_view, 3>& parts);

// The de-duplication id of shard `shard`'s piece of a frame:
// "<gateway>.<array>.<frame_seq>.<shard>".
std::string piece_id(std::string_view gateway, std::uint32_t array, std::uint64_t frame_seq, int shard);

}  // namespace isostream::cluster
