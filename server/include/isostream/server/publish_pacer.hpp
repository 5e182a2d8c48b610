// publish_pacer.hpp: a token bucket for publishing. It holds up to `burst`
// publishes and refills one per tick, so an isolated frame (or a steady
// stream of up to one frame per tick) is published as soon as it is applied
// and a flood is coalesced to one publish per tick. A fixed "publish once
// per tick" clock would lock onto the phase of a periodic stream and add up
// to a tick of latency to every frame.
#pragma once
#include <chrono>

namespace iso::server {

class PublishPacer {
 public:
  using Clock = std::chrono::steady_clock;
  PublishPacer(std::chrono::nanoseconds tick, double burst, Clock::time_point now);
  // Takes a token if one is there.
  bool try_take(Clock::time_point now);
  // How long until a token is there (zero if one is).
  Clock::duration wait(Clock::time_point now);

 private:
  void refill(Clock::time_point now);
  std::chrono::nanoseconds tick_;
  double burst_, tokens_;
  Clock::time_point refilled_;
};

}  // namespace iso::server
