// frame_decoder.cpp: validation order follows the message structure, so the
// first problem found is the one reported.
#include "isostream/server/frame_decoder.hpp"

#include <cmath>
#include <limits>

#include "isostream/proto/codec.hpp"
#include "isostream/proto/transport.hpp"

namespace isostream::server {

std::string_view reject_name(Reject r) {
  switch (r) {
    case Reject::Frames: return "frames";
    case Reject::Oversize: return "oversize";
    case Reject::Header: return "header";
    case Reject::Schema: return "schema";
    case Reject::Kind: return "kind";
    case Reject::Payload: return "payload";
    case Reject::Box: return "box";
    case Reject::Count: return "count";
    case Reject::Index: return "index";
    case Reject::Topic: return "topic";
    case Reject::Identity: return "identity";
    case Reject::Seq: return "seq";
    case Reject::Stale: return "stale";
    case Reject::Duplicate: return "duplicate";
    case Reject::SeqJump: return "seq_jump";
    case Reject::Gap: return "gap";
    case Reject::Gateways: return "gateways";
    case Reject::Shared: return "shared";
  }
  return "?";
}

std::string printable_prefix(std::string_view s, std::size_t max) {
  std::string out;
  for (std::size_t i = 0; i < s.size() && i < max; ++i) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    out += (c >= 0x20 && c < 0x7f && c != '"' && c != '\\') ? char(c) : '?';
  }
  if (s.size() > max) out += "...(" + std::to_string(s.size()) + " bytes)";
  return out;
}

namespace {
Reject reject_for(proto::Fault f) {
  switch (f) {
    case proto::Fault::Header: return Reject::Header;
    case proto::Fault::Schema: return Reject::Schema;
    case proto::Fault::Kind: return Reject::Kind;
    case proto::Fault::Payload: return Reject::Payload;
    case proto::Fault::Count: return Reject::Count;
    case proto::Fault::Index: return Reject::Index;
    case proto::Fault::Range: return Reject::Box;  // the only ranged field of a frame
  }
  return Reject::Payload;
}

bool valid_gateway_id(std::string_view id) {
  if (id.empty() || id.size() > kMaxGatewayIdBytes) return false;
  for (char c : id)
    if (c <= 0x20 || c >= 0x7f) return false;
  return true;
}
}  // namespace

std::variant<DecodedFrame, Rejection> decode_frame(const std::vector<std::string_view>& parts, std::size_t parts_seen,
                                                   const Index3& dims, std::size_t max_part_bytes) {
  if (parts_seen != 3 || parts.size() != 3)
    return Rejection{Reject::Frames, "expected 3 parts, got " + std::to_string(parts_seen)};
  std::size_t bytes = 0;
  for (const auto& p : parts) {
    if (p.size() > max_part_bytes)
      return Rejection{Reject::Oversize, "part of " + std::to_string(p.size()) + " bytes exceeds " +
                                             std::to_string(max_part_bytes)};
    bytes += p.size();
  }
  DecodedFrame out;
  try {
    const proto::Header h = proto::decode_header(parts[1], proto::Kind::Frame);
    out.sent_unix_ns = h.sent_unix_ns;
    out.frame = proto::decode_frame(parts[2]);
  } catch (const proto::DecodeError& e) {
    return Rejection{reject_for(e.fault), e.what()};
  }
  const proto::SensorFrame& f = out.frame;
  for (int a = 0; a < 3; ++a)
    if (std::int64_t(f.box.lo[a]) + f.box.size[a] > dims[a])
      return Rejection{Reject::Box, "box axis " + std::to_string(a) + " [" + std::to_string(f.box.lo[a]) + ", " +
                                        std::to_string(std::int64_t(f.box.lo[a]) + f.box.size[a]) +
                                        ") is outside 0.." + std::to_string(dims[a])};
  if (!valid_gateway_id(f.gateway_id))
    return Rejection{Reject::Identity, "gateway_id \"" + printable_prefix(f.gateway_id) +
                                           "\" is empty, longer than 64 bytes or not printable ASCII"};
  if (parts[0] != proto::frame_topic(f.gateway_id))
    return Rejection{Reject::Topic, "topic \"" + printable_prefix(parts[0]) + "\" is not F/" + f.gateway_id};
  out.wire_bytes = bytes;
  // Every sample leaves finite within the bound or NaN (a dropout). An
  // infinity is a dropout as the protocol says (fuzz_frame_decoder found one
  // passed through as it came); a finite sample beyond the bound is one too,
  // and counted.
  for (float& v : out.frame.samples)
    if (!std::isfinite(v)) {
      v = std::numeric_limits<float>::quiet_NaN();
    } else if (std::fabs(v) > kMaxSampleMagnitude) {
      v = std::numeric_limits<float>::quiet_NaN();
      ++out.out_of_range;
    }
  return out;
}

}  // namespace isostream::server
