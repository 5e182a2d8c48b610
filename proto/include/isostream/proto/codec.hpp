// codec.hpp: the one place where protocol messages become bytes and back.
// Every decode checks what the bytes can be checked for on their own (the
// schema, sizes, indices, 32-bit ranges); checks against daemon state (the
// grid's dims, seq order) belong to the caller. Decoders throw DecodeError
// with a fault code and a detail sentence naming the bad value.
#pragma once
#include <stdexcept>
#include <string>
#include <string_view>

#include "isostream/proto/messages.hpp"

namespace isostream::proto {

enum class Fault {
  Header,    // the Header does not parse
  Schema,    // Header.schema is not kSchema
  Kind,      // Header.kind is not what the socket expects
  Payload,   // the payload message does not parse
  Count,     // array sizes disagree with each other or with the box
  Index,     // an index out of range or not increasing
  Range,     // a value outside the range its type allows here (box > 2^31, non-finite position)
};
std::string_view fault_name(Fault f);

class DecodeError : public std::invalid_argument {
 public:
  DecodeError(Fault f, const std::string& detail) : std::invalid_argument(detail), fault(f) {}
  Fault fault;
};

// Header. decode_header checks the schema (Fault::Schema); pass the kind the
// caller expects to have it checked too (Fault::Kind).
std::string encode_header(const Header& h);
Header decode_header(std::string_view bytes);
Header decode_header(std::string_view bytes, Kind expected);
// A header stamped now, with the current schema.
Header make_header(Kind kind, std::uint64_t epoch, std::uint64_t seq);
std::uint64_t now_unix_ns();

// SensorFrame. Auto picks whichever of dense (values + valid bits) and sparse
// (valid samples only) is smaller. NaN or infinite samples are sent as dropouts.
enum class SampleEncoding { Auto, Dense, Sparse };
std::string encode_frame(const SensorFrame& f, SampleEncoding enc = SampleEncoding::Auto);
SensorFrame decode_frame(std::string_view bytes);

// BrickMesh. decode checks array lengths, triangle indices and finiteness.
std::string encode_brick(const BrickMessage& b);
BrickMessage decode_brick(std::string_view bytes);

std::string encode_grid_info(const GridInfo& g);
GridInfo decode_grid_info(std::string_view bytes);
std::string encode_heartbeat(const Heartbeat& h);
Heartbeat decode_heartbeat(std::string_view bytes);
std::string encode_snapshot_request(const SnapshotRequest& r);
SnapshotRequest decode_snapshot_request(std::string_view bytes);
std::string encode_snapshot_end(const SnapshotEnd& e);
SnapshotEnd decode_snapshot_end(std::string_view bytes);
std::string encode_control(const Control& c);
Control decode_control(std::string_view bytes);  // unknown estimator: Fault::Range
std::string encode_control_reply(const ControlReply& r);
ControlReply decode_control_reply(std::string_view bytes);
std::string encode_request_error(const RequestError& e);
RequestError decode_request_error(std::string_view bytes);
std::string encode_ack(const Ack& a);
Ack decode_ack(std::string_view bytes);
std::string encode_stream_query(const StreamQuery& q);
StreamQuery decode_stream_query(std::string_view bytes);

}  // namespace isostream::proto
