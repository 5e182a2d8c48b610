// wire.hpp: what every ZeroMQ user of the protocol shares: the topic
// scheme, three-frame framing, and the codec between a brick's Mesh and its
// BrickMesh message. docs/PROTOCOL.md is the normative description.
#pragma once
#include <zmq.hpp>

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "isostream.pb.h"
#include "isostream/mesh.hpp"
#include "isostream/normals.hpp"

namespace iso::wire {

namespace v1 = ::isostream::v1;

inline constexpr std::uint32_t kSchema = 1;

// Topics (frame 0). A subscriber that checks seq must subscribe to every
// topic beginning "M/", "H/" and "I/" of a shard (shard "00" for now).
inline constexpr std::string_view kBrickPrefix = "M/00/";
inline constexpr std::string_view kHeartbeatTopic = "H/00";
inline constexpr std::string_view kInfoTopic = "I/00";
inline constexpr std::string_view kSnapshotRequestTopic = "ICANHAZ";
inline constexpr std::string_view kSnapshotEndTopic = "KTHXBAI";
inline constexpr std::string_view kControlTopic = "CONTROL";
inline std::string frame_topic(std::string_view gateway) { return "F/" + std::string(gateway); }
// "M/00/" + 21 octal digits of the Morton code of (bx, by, bz): one digit per
// octree level, so a topic prefix selects an octree-aligned region.
std::string brick_topic(int bx, int by, int bz);

std::uint64_t now_unix_ns();
v1::Header make_header(v1::Kind kind, std::uint64_t epoch, std::uint64_t seq);

// Sends [topic][header][payload]; returns false if the socket would block
// (only with dontwait) instead of throwing.
bool send3(zmq::socket_t& s, std::string_view topic, const v1::Header& h, const std::string& payload,
           bool dontwait = false);
bool send3(zmq::socket_t& s, std::string_view topic, const std::string& header, const std::string& payload,
           bool dontwait = false);

// Receives every part of one message (empty optional if none is waiting with
// dontwait). The caller checks the part count: anything but the expected
// count is a malformed message.
std::optional<std::vector<zmq::message_t>> recv_all(zmq::socket_t& s, bool dontwait = false);

// Brick codec. decode_brick throws std::invalid_argument on inconsistent sizes
// or out-of-range indices.
void encode_brick(const Mesh& mesh, v1::BrickMesh& out);
Mesh decode_brick(const v1::BrickMesh& in);

v1::Estimator to_wire(Estimator e);
std::optional<Estimator> from_wire(v1::Estimator e);

}  // namespace iso::wire
