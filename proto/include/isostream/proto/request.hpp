// request.hpp: one request/answer exchange with the daemon's ROUTER, shared
// by the subscriber (snapshots, Control) and the gateway (StreamQuery).
#pragma once
#include <zmq.hpp>

#include <chrono>
#include <string>
#include <string_view>
#include <thread>

#include "isostream/proto/errors.hpp"
#include "isostream/proto/codec.hpp"
#include "isostream/proto/curve.hpp"
#include "isostream/proto/transport.hpp"

namespace isostream::proto::detail {

using Clock = std::chrono::steady_clock;
using proto::Kind;

// One request on a fresh DEALER, so a late answer to an earlier timed-out
// request can never be mistaken for this one. on_message(header, payload)
// returns true when the answer is complete.
//
// resend_after > 0 (idempotent requests only: snapshots, stream queries):
// when nothing at all comes back that long, the request is sent again on
// another fresh DEALER. A request sent to a daemon that then died is gone
// with it; without this, a client that asked just before a restart would
// wait out its whole timeout although the next daemon is up (the kill -9
// test under the sanitizers, where start-up is slow enough to straddle a
// kill). Control is never resent: a second copy would be a second epoch.
template <class OnMessage>
void request(zmq::context_t& ctx, const std::string& endpoint, const proto::CurveClient& curve, std::string_view topic, Kind kind,
             const std::string& payload, std::chrono::milliseconds timeout, OnMessage&& on_message,
             std::chrono::milliseconds resend_after = std::chrono::milliseconds(0)) {
  const auto deadline = Clock::now() + timeout;
  auto timed_out = [&] {
    return SnapshotTimeout("no answer from " + endpoint + " within " + std::to_string(timeout.count()) + " ms");
  };
  while (true) {  // once per "busy, retry after" answer
    zmq::socket_t dealer(ctx, zmq::socket_type::dealer);
    dealer.set(zmq::sockopt::linger, 0);
    dealer.set(zmq::sockopt::rcvhwm, 0);
    proto::apply_curve(dealer, curve);
    dealer.connect(endpoint);
    proto::send(dealer, topic, proto::make_header(kind, 0, 0), payload);
    const auto resend_at = Clock::now() + resend_after;
    bool heard = false, resend = false;
    int retry_after_ms = 0;
    while (retry_after_ms == 0) {
      auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
      if (left.count() <= 0) throw timed_out();
      if (resend_after.count() > 0 && !heard) {
        const auto to_resend = std::chrono::duration_cast<std::chrono::milliseconds>(resend_at - Clock::now());
        if (to_resend.count() <= 0) {
          resend = true;
          break;
        }
        left = std::min(left, to_resend);
      }
      zmq::pollitem_t item{dealer.handle(), 0, ZMQ_POLLIN, 0};
      zmq::poll(&item, 1, left);
      if (!(item.revents & ZMQ_POLLIN)) continue;
      auto msg = proto::receive(dealer, true);
      if (!msg) continue;
      heard = true;
      if (msg->parts_seen != 3) continue;
      try {
        const proto::Header h = proto::decode_header(msg->part(1));
        if (h.kind == Kind::RequestError) {
          const proto::RequestError e = proto::decode_request_error(msg->part(2));
          if (e.retry_after_ms <= 0) throw RequestRefused("daemon refused the request: " + e.error);
          retry_after_ms = e.retry_after_ms;
          continue;
        }
        if (on_message(h, msg->part(2))) return;
      } catch (const proto::DecodeError&) {
        continue;  // not an answer we can read; wait for the rest or the deadline
      }
    }
    if (resend) continue;  // silent: ask again on a fresh DEALER
    const auto wake = std::min(deadline, Clock::now() + std::chrono::milliseconds(retry_after_ms));
    std::this_thread::sleep_until(wake);
    if (Clock::now() >= deadline) throw timed_out();
  }
}

}  // namespace isostream::proto::detail
