// reject.hpp: why a frame was refused: the `reason` label of
// isostream_frames_rejected_total. The decoder finds the first group (the
// bytes themselves are wrong), the FrameSequencer the second (daemon policy
// on order and on how many gateways it tracks).
#pragma once
#include <array>
#include <string_view>

namespace isostream::server {

enum class Reject {
  // decode_frame: the message
  Frames,     // not exactly [topic][header][payload]
  Oversize,   // a part larger than --max-frame-bytes
  Header,     // header does not parse
  Schema,     // unknown schema version
  Kind,       // not a SensorFrame
  Payload,    // payload does not parse
  Box,        // empty, beyond 2^30, or outside the grid
  Count,      // sample count does not match the box
  Index,      // sparse index out of range or not increasing
  Topic,      // topic is not "F/" + the frame's gateway_id
  Identity,   // gateway_id empty, longer than 64 bytes, or not printable ASCII
  // FrameSequencer: the order
  Seq,        // frame_seq 0 (it counts from 1)
  Stale,      // frame_seq below the last accepted one
  Duplicate,  // frame_seq equal to the last accepted one
  SeqJump,    // frame_seq more than --max-seq-jump past the last accepted one
  Gap,        // an in-order frame that is not the last accepted one + 1 (resend expected)
  Gateways,   // too many (gateway, array) streams active at once
  Shared,     // the stream's frames come from another live sender (SensorFrame.sender)
};
inline constexpr std::array<Reject, 18> kAllRejects = {
    Reject::Frames, Reject::Oversize, Reject::Header,    Reject::Schema,  Reject::Kind, Reject::Payload,
    Reject::Box,    Reject::Count,    Reject::Index,     Reject::Topic,   Reject::Identity, Reject::Seq,
    Reject::Stale,  Reject::Duplicate, Reject::SeqJump,  Reject::Gap,     Reject::Gateways, Reject::Shared};
std::string_view reject_name(Reject r);

}  // namespace isostream::server
