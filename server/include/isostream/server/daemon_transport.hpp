// daemon_transport.hpp: what the daemon's event loop asks of a transport,
// and nothing more. Frames come in, requests come in and are answered, and
// deltas, heartbeats, GridInfo and acknowledgements go out. The loop
// (daemon.cpp) calls only this interface; ZeroMqTransport (zmq_transport.hpp)
// is the implementation behind the single daemon's PULL, PUB and ROUTER.
//
// Every call is made from the loop's thread. No call blocks on a peer: a
// send that cannot be queued now is dropped (publish, acknowledge, counted by
// the implementation) or reported (reply), and the loop decides.
#pragma once
#include <chrono>
#include <cstddef>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include "isostream/proto/messages.hpp"

namespace isostream::server {

// One message from a peer, valid only during the callback that receives it.
struct InboundMessage {
  // The message's parts as they came ([topic][header][payload]); at most a
  // few are kept, `parts_seen` counts all of them (more is malformed).
  std::vector<std::string_view> parts;
  std::size_t parts_seen = 0;
  // The name the sender was authenticated under (with CURVE: its
  // certificate's name); empty when the transport authenticates nobody.
  std::string user;
  bool authenticated = false;
  // What the sender may do (key_ring.hpp's Role bits); every role when the
  // transport authenticates nobody.
  unsigned roles = 0;
  // Who to answer (a request's peer); empty for frames.
  std::string peer;
  // A frame from a replicated stream (cluster shard): its sequence in that
  // stream, which the daemon commits with the samples; 0 otherwise.
  std::uint64_t bus_seq = 0;
};

// What the loop's wait saw on its own descriptors.
struct WaitResult {
  bool stop = false;    // stop_fd became readable
  bool reload = false;  // reload_fd became readable (drained)
};

enum class ReplyResult { Sent, WouldBlock, Gone };

class DaemonTransport {
 public:
  virtual ~DaemonTransport() = default;

  // Binds or connects every channel. Throws std::runtime_error naming the
  // flag and value that cannot be used; nothing is received before this.
  virtual void open() = 0;

  // Waits up to `timeout` for a frame (only while `frames` is true: a loop
  // that cannot apply frames leaves them queued, which is backpressure), a
  // request, or one of the two descriptors (-1 = none).
  virtual WaitResult wait(std::chrono::milliseconds timeout, bool frames, int stop_fd, int reload_fd) = 0;

  // Hands waiting frames, then requests, to `on` until none waits or
  // `budget` messages or `until` are reached; returns how many were handled.
  using OnMessage = std::function<void(const InboundMessage&)>;
  virtual std::size_t take_frames(std::size_t budget, std::chrono::steady_clock::time_point until,
                                  const OnMessage& on) = 0;
  virtual std::size_t take_requests(std::size_t budget, const OnMessage& on) = 0;

  // To every subscriber: [topic][header][payload].
  virtual void publish(std::string_view topic, const proto::Header& h, std::string_view payload) = 0;
  // To one gateway stream: where it stands (proto::Ack).
  virtual void acknowledge(const proto::Ack& a, const proto::Header& h) = 0;
  // To the peer of a request; never blocks.
  virtual ReplyResult reply(const std::string& peer, std::string_view topic, std::string_view header,
                            std::string_view payload) = 0;

  // The last commit made every frame taken so far durable, up to stream
  // sequence `bus_seq` (0 when no frame had one): a transport on a
  // replicated stream acknowledges them now. The single daemon's transport
  // does nothing (its acks travel as proto::Ack through acknowledge()).
  virtual void committed(std::uint64_t bus_seq) { (void)bus_seq; }

  // No more frames: what is queued is left to the gateways to resend.
  virtual void close_frames() = 0;
  virtual void close() = 0;

  // Re-reads whatever decides who may connect (the allowlists); a no-op for
  // a transport that authenticates nobody. Logs what it did.
  virtual void reload_access() = 0;
  // Non-empty when the transport can no longer enforce access (its
  // authenticator died) and the daemon must stop rather than admit everyone.
  virtual std::string failure() const = 0;
};

}  // namespace isostream::server
