// publisher.hpp: asynchronous JetStream publishing with de-duplication ids
// (bus.hpp). publish() returns at once while fewer than max_pending
// messages await their acks; JetStream's acks (the message is stored on a
// quorum of the stream's replicas, or was a duplicate of one that is)
// arrive on libnats's thread and are collected for take_results(). A
// message that fails (timeout, no leader, refused) is reported by id, so
// the caller, which keeps every unacknowledged frame, resends it.
#pragma once
#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "isostream/bus/bus.hpp"

namespace isostream::bus {

class AsyncPublisher {
 public:
  // A message not acknowledged within the connection's timeout fails (and
  // is reported for resending). `max_pending` bounds the messages in flight (publish() waits up to
  // `stall` for room, then throws BusError). Throws BusError.
  AsyncPublisher(Connection& c, int max_pending = 4096, std::chrono::milliseconds stall = std::chrono::milliseconds(5000));
  AsyncPublisher(AsyncPublisher&&) noexcept;
  ~AsyncPublisher();

  // Queues `data` for `subject` with Nats-Msg-Id `msg_id`. Throws BusError.
  void publish(const std::string& subject, std::string_view data, const std::string& msg_id);

  struct Results {
    std::vector<std::string> acked;     // ids JetStream stored (or had stored: duplicates)
    std::vector<std::string> failed;    // ids to resend, with why in `errors`
    std::vector<std::string> errors;
    std::uint64_t duplicates = 0;       // of `acked`, how many were duplicates
  };
  // What was acknowledged or failed since the last call.
  Results take_results();
  // Messages published and not yet acknowledged or failed.
  int pending() const;
  // Waits up to `wait` for every publish to be answered; true when none is left.
  bool drain(std::chrono::milliseconds wait);

  struct State;

 private:
  std::unique_ptr<State> state_;
};

}  // namespace isostream::bus
