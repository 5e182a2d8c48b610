// publish_pacer.hpp: a token bucket for publishing. It holds up to `burst`
// publishes and refills kHeadroom (1.25) per tick, so an isolated frame (or
// a steady stream of up to one frame per tick) is published as soon as it
// is applied and a flood is coalesced to at most 1.25 publishes per tick.
// A fixed "publish once per tick" clock would lock onto the phase of a
// periodic stream and add up to a tick of latency to every frame; so would
// a bucket refilled at exactly one per tick, for a stream of exactly one
// frame per tick that once fell behind (a start-up burst, one slow tick):
// nothing refills faster than that stream drains, so it stays behind by
// the same phase for ever. The headroom makes it catch up within a few
// frames.
#pragma once
#include <chrono>

namespace isostream::server {

class PublishPacer {
 public:
  static constexpr double kHeadroom = 1.25;  // refills per tick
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

}  // namespace isostream::server
