// publish_pacer.cpp: see publish_pacer.hpp.
#include "isostream/server/publish_pacer.hpp"

#include <algorithm>

namespace isostream::server {

PublishPacer::PublishPacer(std::chrono::nanoseconds tick, double burst, Clock::time_point now)
    : tick_(tick), burst_(burst), tokens_(burst), refilled_(now) {}

void PublishPacer::refill(Clock::time_point now) {
  if (tick_.count() <= 0) {
    tokens_ = burst_;
  } else if (now > refilled_) {
    tokens_ = std::min(burst_, tokens_ + kHeadroom * (std::chrono::duration<double>(now - refilled_) / tick_));
  }
  refilled_ = std::max(refilled_, now);
}

bool PublishPacer::try_take(Clock::time_point now) {
  refill(now);
  if (tokens_ < 1) return false;
  tokens_ -= 1;
  return true;
}

PublishPacer::Clock::duration PublishPacer::wait(Clock::time_point now) {
  refill(now);
  if (tokens_ >= 1) return Clock::duration::zero();
  // Rounded up: at the returned time the token is there.
  return std::chrono::ceil<Clock::duration>((1 - tokens_) / kHeadroom * std::chrono::duration<double, std::nano>(tick_));
}

}  // namespace isostream::server
