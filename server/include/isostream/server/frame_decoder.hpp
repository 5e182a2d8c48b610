// frame_decoder.hpp: turns one received ZeroMQ message into a validated
// sensor frame, or a rejection with its reason. Pure function of the bytes
// and the grid shape, so every bad-input kind is testable without sockets.
#pragma once
#include <zmq.hpp>

#include <array>
#include <cstdint>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "isostream/grid.hpp"
#include "isostream/server/live_surface.hpp"

namespace iso::server {

enum class Reject {
  Frames,     // not exactly [topic][header][payload]
  Oversize,   // a part larger than the configured limit
  Header,     // header does not parse
  Schema,     // unknown schema version
  Kind,       // not a SensorFrame
  Payload,    // payload does not parse
  Box,        // empty or outside the grid
  Count,      // sample count does not match the box
  Index,      // sparse index out of range or not increasing
  Stale,      // frame_seq below the last accepted one
  Duplicate,  // frame_seq equal to the last accepted one
  Gateways,   // too many distinct gateways
};
inline constexpr std::array<Reject, 12> kAllRejects = {
    Reject::Frames, Reject::Oversize, Reject::Header, Reject::Schema,    Reject::Kind,     Reject::Payload,
    Reject::Box,    Reject::Count,    Reject::Index,  Reject::Stale,     Reject::Duplicate, Reject::Gateways};
std::string_view reject_name(Reject r);

struct DecodedFrame {
  std::string gateway_id;
  std::uint32_t array_id = 0;
  std::uint64_t frame_seq = 0;
  std::uint64_t sent_unix_ns = 0;
  PointBox box;
  std::vector<float> samples;  // NaN = dropout
  std::size_t wire_bytes = 0;
};

struct Rejection {
  Reject reason;
  std::string detail;
};

std::variant<DecodedFrame, Rejection> decode_frame(const std::vector<zmq::message_t>& parts,
                                                   const Index3& dims, std::size_t max_part_bytes);

}  // namespace iso::server
