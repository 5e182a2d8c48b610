// transport.hpp: topics and the three-part framing over ZeroMQ. Every
// message is [topic][Header][payload]; on a ROUTER the peer identity comes
// first. Only bytes move here: codec.hpp makes and reads them.
#pragma once
#include <zmq.hpp>

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "isostream/proto/messages.hpp"

namespace isostream::proto {

// Topics (frame 0). A subscriber that checks seq subscribes to every topic
// beginning "M/", "H/" and "I/" of a shard (shard "00" for now).
inline constexpr std::string_view kBrickPrefix = "M/00/";
inline constexpr std::string_view kHeartbeatTopic = "H/00";
inline constexpr std::string_view kInfoTopic = "I/00";
inline constexpr std::string_view kSnapshotRequestTopic = "ICANHAZ";
inline constexpr std::string_view kSnapshotEndTopic = "KTHXBAI";
inline constexpr std::string_view kControlTopic = "CONTROL";
inline constexpr std::string_view kStreamQueryTopic = "STREAM";
inline constexpr std::string_view kAckPrefix = "A/";
inline constexpr std::string_view kErrorTopic = "ERROR";
inline constexpr std::string_view kFramePrefix = "F/";
std::string frame_topic(std::string_view gateway);
std::string ack_topic(std::string_view gateway);  // "A/" + gateway
// "M/00/" + 21 octal digits of the Morton code of (bx, by, bz), most
// significant octree level first; inside a digit bit 0 is x, bit 1 y, bit 2 z.
std::string brick_topic(const Index3& brick);

// One received message: up to kMaxParts parts are kept, `parts_seen` counts
// all of them (a message with more parts is malformed, and costs no memory).
struct Received {
  static constexpr std::size_t kMaxParts = 8;
  std::vector<zmq::message_t> parts;
  std::size_t parts_seen = 0;
  std::string_view part(std::size_t i) const {
    return {static_cast<const char*>(parts[i].data()), parts[i].size()};
  }
};
// The ZAP User-Id the message's connection was admitted under (with CURVE:
// the name of the client's certificate); empty without one.
std::string user_id(const Received& m);
// Receives one whole message; empty when none is waiting (dontwait).
std::optional<Received> receive(zmq::socket_t& s, bool dontwait = false);

// Sends [topic][header][payload]. With dontwait, WouldBlock when the first
// part cannot be queued now (nothing was sent). Later parts never wait:
// libzmq checks the high-water mark at a message's first part, so they fail
// only when the connection died in the middle of the message. libzmq then
// discards what it took of it (Dropped); waiting instead would send the
// remaining parts to the next peer as a torn message of their own, and on
// a PUSH with immediate=1 and no peer it would wait for ever.
enum class SendResult { Sent, WouldBlock, Dropped };
SendResult send(zmq::socket_t& s, std::string_view topic, std::string_view header, std::string_view payload,
                bool dontwait = false);
SendResult send(zmq::socket_t& s, std::string_view topic, const Header& h, std::string_view payload,
                bool dontwait = false);

// ROUTER: [identity][topic][header][payload], never blocking. Unreachable:
// the peer is gone (router_mandatory); WouldBlock: its queue is full.
enum class RouteResult { Sent, WouldBlock, Unreachable };
RouteResult send_to(zmq::socket_t& router, std::string_view identity, std::string_view topic,
                    std::string_view header, std::string_view payload);

}  // namespace isostream::proto
