// frame_sequencer.hpp: the daemon's order policy for frames. Each
// (gateway_id, array_id) stream counts frame_seq from 1, +1 per frame; the
// sequencer accepts a frame whose seq is past the last accepted one (a jump
// counts the frames in between as lost), and rejects seq 0, a repeat, an
// older seq, or a jump beyond max_seq_jump (which would otherwise let one
// forged frame lock a stream out). It tracks at most max_streams streams;
// a stream idle for idle_expiry is forgotten (its next frame starts it anew),
// so throwaway ids cannot fill the table for good.
#pragma once
#include <chrono>
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <string_view>

#include "isostream/server/reject.hpp"

namespace iso::server {

struct SequencerLimits {
  std::size_t max_streams = 4096;
  std::uint64_t max_seq_jump = 1'000'000;
  std::chrono::seconds idle_expiry{600};
};

class FrameSequencer {
 public:
  using Clock = std::chrono::steady_clock;
  explicit FrameSequencer(SequencerLimits limits = {}) : limits_(limits) {}

  struct Verdict {
    std::optional<Reject> reject;   // empty = accepted
    std::uint64_t lost = 0;         // frames skipped by an accepted jump
    bool new_stream = false;
    std::uint64_t last = 0;         // the stream's last accepted seq before this frame
  };
  Verdict admit(std::string_view gateway, std::uint32_t array, std::uint64_t seq, Clock::time_point now);

  std::size_t streams() const { return streams_.size(); }
  std::size_t expired() const { return expired_; }
  const SequencerLimits& limits() const { return limits_; }

 private:
  struct Stream {
    std::uint64_t last_seq = 0;
    Clock::time_point last_seen{};
  };
  void expire(Clock::time_point now);
  SequencerLimits limits_;
  std::map<std::pair<std::string, std::uint32_t>, Stream, std::less<>> streams_;
  Clock::time_point last_sweep_{};
  std::size_t expired_ = 0;
};

}  // namespace iso::server
