// messages.hpp: the protocol's messages as plain C++ types. This is what the
// server and the clients exchange with proto/: no protobuf type crosses this
// boundary (codec.hpp converts, transport.hpp moves bytes over ZeroMQ).
// docs/PROTOCOL.md is the normative description of every field.
#pragma once
#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "isostream/grid.hpp"
#include "isostream/mesh.hpp"
#include "isostream/missing.hpp"
#include "isostream/normals.hpp"

namespace isostream::proto {

inline constexpr std::uint32_t kSchema = 1;

// Header.kind: which message the payload frame holds.
enum class Kind : std::uint32_t {
  Unspecified = 0,
  Frame = 1,            // SensorFrame, gateway -> daemon (PUSH -> PULL)
  Brick = 2,            // BrickMesh, daemon -> subscribers (PUB, snapshot)
  Heartbeat = 3,        // Heartbeat (PUB)
  GridInfo = 4,         // GridInfo (PUB at epoch start, first snapshot message)
  SnapshotRequest = 5,  // client DEALER -> daemon ROUTER
  SnapshotEnd = 6,      // last snapshot message
  Control = 7,          // client DEALER -> daemon ROUTER
  ControlReply = 8,
  RequestError = 9,     // the daemon's answer to a request it could not read
  Ack = 10,             // daemon -> gateways (PUB A/<gateway_id>), and StreamQuery's answer
  StreamQuery = 11,     // gateway DEALER -> daemon ROUTER
};

struct Header {
  std::uint32_t schema = kSchema;
  std::uint64_t epoch = 0;
  std::uint64_t seq = 0;
  std::uint64_t sent_unix_ns = 0;
  Kind kind = Kind::Unspecified;
};

// A box of samples, x fastest; nx*ny*nz samples. NaN = dropout.
struct SensorFrame {
  std::string gateway_id;
  std::uint32_t array_id = 0;
  std::uint64_t frame_seq = 0;
  std::uint64_t capture_unix_ns = 0;
  bool in_order = false;  // resent until acknowledged: frame_seq must be last + 1
  std::uint64_t sender = 0;  // the sending link's random id (0 = not given)
  PointBox box;
  std::vector<float> samples;
};

// The whole mesh of one brick. `mesh.normals` are sent as given (the daemon
// sends unit vectors, or zero = undefined); `mesh.flags` per vertex, empty
// when no vertex is flagged.
struct BrickMessage {
  Index3 coords{0, 0, 0};
  std::uint64_t version = 0;
  bool removed = false;
  Mesh mesh;
};

struct GridInfo {
  Index3 dims{0, 0, 0};
  std::array<double, 3> spacing{1, 1, 1};
  std::array<double, 3> origin{0, 0, 0};
  float isovalue = 0;
  Estimator estimator = Estimator::Spline;
  int brick_size = 0;
  std::uint64_t epoch = 0;
  MissingPolicy missing = MissingPolicy::Hole;
  int estimate_radius = 0;
  int hold_ms = 0;
};

struct Heartbeat {
  std::uint64_t seq = 0;     // last brick seq published in this epoch
  std::uint32_t bricks = 0;  // non-empty bricks held
};

struct SnapshotRequest {
  std::string prefix;        // topic prefix; empty = everything
};

struct SnapshotEnd {
  std::uint64_t seq = 0;
  std::uint64_t epoch = 0;
  std::uint32_t bricks = 0;
};

struct Control {
  std::optional<float> isovalue;
  std::optional<Estimator> estimator;  // empty = keep
  std::optional<std::uint64_t> epoch;  // cluster mode: switch to exactly this epoch
};

struct ControlReply {
  bool ok = false;
  std::string error;
  std::uint64_t epoch = 0;
};

struct RequestError {
  std::string error;
  int retry_after_ms = 0;  // > 0: busy, not malformed; try again after this
};

struct Ack {
  std::string gateway_id;
  std::uint32_t array_id = 0;
  std::uint64_t durable_frame_seq = 0;
  std::uint64_t frames_applied = 0;
  bool durable = false;
  bool gap = false;
  std::uint64_t sender = 0;  // whose frames the stream takes now
  bool shared = false;       // another live sender's frame was refused
};

struct StreamQuery {
  std::string gateway_id;
  std::uint32_t array_id = 0;
};

}  // namespace isostream::proto
