// gateway_link.hpp: a gateway's at-least-once link to isostreamd. Frames go
// out on PUSH; the daemon acknowledges each (gateway, array) stream after the
// commit that made its frames durable (Ack on PUB, topic A/<gateway_id>). The
// link keeps every frame not yet acknowledged (at most max_unacked; then
// send() waits: backpressure), and resends all of them in order when acks
// stop advancing for resend_after or the daemon reports a gap (it restarted
// and lost frames that were in flight). The daemon applies a frame only when
// it is the next of its stream (the first of a stream it has no record of
// must be seq 1), so every frame is applied exactly once. When the daemon
// has forgotten a stream it acknowledged (idle expiry, --state-reset) the
// link re-opens it at its oldest unacknowledged frame.
//
// open() asks the daemon (Request on ROUTER) where the stream stands, so a
// restarted gateway continues after the last frame the daemon applied.
// Without acks (LinkOptions::acks = false) it is the old fire-and-forget
// PUSH: frames the daemon never got are lost and later ones jump ahead.
//
// One sender per stream: every frame carries this link's random `sender`
// id. An ack of the stream naming another sender is not ours (a second
// gateway runs with our id): it acknowledges none of our frames, and when
// the daemon keeps refusing ours as `shared` for shared_timeout, send()
// and pump() throw LinkError saying so, instead of taking the other
// gateway's progress for our own; so they do when the stream comes back to
// us having applied fewer frames than the seqs it acknowledges (the other
// gateway's frames filled them). A restarted gateway (its predecessor
// silent) takes the stream over within the daemon's --sender-window-ms.
#pragma once
#include <zmq.hpp>

#include <chrono>
#include <cstdint>
#include <deque>
#include <string>

#include "isostream/proto/curve.hpp"
#include "isostream/proto/messages.hpp"

namespace isostream::gateway {

struct LinkOptions {
  std::string frames_endpoint = "tcp://127.0.0.1:5558";
  std::string publish_endpoint = "tcp://127.0.0.1:5557";   // acks
  std::string snapshot_endpoint = "tcp://127.0.0.1:5556";  // open()'s question
  bool acks = true;
  std::size_t max_unacked = 10000;
  std::chrono::milliseconds resend_after{1000};    // no ack progress this long: resend
  std::chrono::milliseconds ack_timeout{30000};    // no ack progress this long while frames wait: give up
  std::chrono::milliseconds connect_timeout{5000};
  std::chrono::milliseconds shared_timeout{10000};  // refused as shared this long: another live gateway has our id
  proto::CurveClient curve;  // off unless set: then every socket of the link uses it
};

struct LinkStats {
  std::uint64_t sent = 0;             // first sends
  std::uint64_t resent = 0;           // frames sent again
  std::uint64_t resend_rounds = 0;
  std::uint64_t backpressure_waits = 0;  // send() calls that had to wait for acks
  std::uint64_t acks = 0;
  std::uint64_t reopens = 0;          // the daemon had forgotten the stream; re-opened at the oldest unacked frame
  std::uint64_t daemon_applied = 0;   // frames of this stream the daemon has applied, per its last ack
  std::uint64_t dropped = 0;          // without acks: frames whose connection died while they were sent (lost)
  std::uint64_t foreign_acks = 0;     // acks of our stream naming another sender
};

class LinkError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class GatewayLink {
 public:
  GatewayLink(zmq::context_t& ctx, LinkOptions options, std::string gateway_id, std::uint32_t array_id);

  // The first frame_seq to use: 1 + the last the daemon applied for this
  // stream (1 without acks). Throws LinkError when the daemon does not answer.
  std::uint64_t open();
  // Sends one frame (gateway_id, array_id and the in-order flag are set
  // here); frame_seq must be the previous one + 1. Throws LinkError after
  // ack_timeout without progress, or when the daemon is unreachable.
  void send(proto::SensorFrame frame);
  // Takes acks, resends when due; waits up to `wait` for something to do
  // (a negative wait is no wait, never an unbounded one).
  void pump(std::chrono::milliseconds wait);
  // Waits until every frame sent is acknowledged; false after `timeout`.
  bool flush(std::chrono::milliseconds timeout);

  std::uint64_t acked_seq() const { return acked_; }
  std::uint64_t sender() const { return sender_; }
  std::size_t unacked() const { return pending_.size(); }
  const LinkStats& stats() const { return stats_; }

 private:
  struct Pending {
    std::uint64_t seq;
    std::string payload;
  };
  void send_due();        // what has not gone out since the last (re)send
  void take_acks(std::chrono::milliseconds wait);
  void check_progress();  // resend or give up
  void reopen();          // the daemon forgot the stream: restart it at the oldest frame waiting

  zmq::context_t& ctx_;
  LinkOptions opt_;
  std::string gateway_, topic_;
  std::uint32_t array_;
  zmq::socket_t push_, sub_;
  std::deque<Pending> pending_;
  std::size_t next_send_ = 0;  // index in pending_ of the first frame not sent since the last resend
  std::uint64_t acked_ = 0;
  std::chrono::steady_clock::time_point progress_{}, last_resend_{};
  bool gap_reported_ = false;
  bool resent_since_progress_ = false;  // a gap after our own resend is its old frames draining
  std::uint64_t sender_ = 0;             // random, this link's
  std::uint64_t foreign_applied_ = 0;    // frames_applied of the last ack naming another sender, since our progress
  std::chrono::steady_clock::time_point shared_since_{};  // first "shared" refusal of ours since progress; {} = none
  LinkStats stats_;
};

}  // namespace isostream::gateway
