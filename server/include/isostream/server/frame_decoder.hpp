// frame_decoder.hpp: turns one received ZeroMQ message into a validated
// sensor frame, or a rejection with its reason. A pure function of the
// message parts and the grid shape (no sockets, no daemon state), so every
// bad-input kind is testable on its own; order rules are FrameSequencer's.
#pragma once
#include <cstdint>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "isostream/grid.hpp"
#include "isostream/proto/messages.hpp"
#include "isostream/server/reject.hpp"

namespace isostream::server {

inline constexpr std::size_t kMaxGatewayIdBytes = 64;
// A finite sample beyond this magnitude is treated as a dropout (and
// counted): far beyond any sensor's range, and far enough below float's
// 3.4e38 that differences and interpolation cannot overflow.
inline constexpr float kMaxSampleMagnitude = 1e30f;

struct DecodedFrame {
  proto::SensorFrame frame;
  std::uint64_t sent_unix_ns = 0;   // Header.sent_unix_ns
  std::size_t wire_bytes = 0;
  std::size_t out_of_range = 0;     // samples beyond kMaxSampleMagnitude, now dropouts
};

struct Rejection {
  Reject reason;
  std::string detail;               // bounded: never echoes more than a short prefix of peer data
};

// `parts` are the message's parts as received ([topic][header][payload]);
// `parts_seen` is how many there were in all (parts may hold fewer). An
// accepted frame's samples are finite within kMaxSampleMagnitude or NaN:
// infinities and samples beyond the bound arrive as NaN (dropouts).
std::variant<DecodedFrame, Rejection> decode_frame(const std::vector<std::string_view>& parts, std::size_t parts_seen,
                                                   const Index3& dims, std::size_t max_part_bytes);

// A printable, length-bounded rendering of peer bytes for logs.
std::string printable_prefix(std::string_view s, std::size_t max = 64);

}  // namespace isostream::server
