// frame_sequencer.hpp: the daemon's order policy for frames. Each
// (gateway_id, array_id) stream counts frame_seq from 1, +1 per frame; the
// sequencer accepts a frame whose seq is past the last accepted one (a jump
// counts the frames in between as lost), and rejects seq 0, a repeat, an
// older seq, or a jump beyond max_seq_jump (which would otherwise let one
// forged frame lock a stream out). It tracks at most max_streams streams;
// a stream idle for idle_expiry is forgotten (its next frame starts it anew),
// so throwaway ids cannot fill the table for good.
//
// An in-order frame (SensorFrame::in_order: its sender resends what is not
// acknowledged) must be exactly the stream's last + 1; a later one is a
// gap (rejected, to be resent in order), so each frame is applied once. The
// table (last seq and frames applied per stream) is what the state store
// keeps and restores.
//
// One sender per stream: a frame carries its link's random `sender` id
// (0 = not given: a stream whose frames have none is not checked, but on a
// stream taken by a sender with an id a frame without one is another
// sender). While the sender a stream takes frames
// from has sent within sender_window, a frame of another sender is
// refused as `shared` (two gateways run with one id, or one key); once it
// has been silent that long, another sender takes the stream over with a
// frame the stream accepts (the same gateway restarted, continuing at the
// next seq); its frames the stream would refuse (behind it) stay `shared`.
#pragma once
#include <chrono>
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "isostream/server/reject.hpp"

namespace isostream::server {

struct SequencerLimits {
  std::size_t max_streams = 4096;
  std::uint64_t max_seq_jump = 1'000'000;
  std::chrono::seconds idle_expiry{600};
  std::chrono::milliseconds sender_window{3000};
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
    std::uint64_t owner = 0;        // Reject::Shared: the sender the stream takes frames from
  };
  Verdict admit(std::string_view gateway, std::uint32_t array, std::uint64_t seq, Clock::time_point now,
               bool in_order = false, std::uint64_t sender = 0);

  struct Record {
    std::uint64_t last_seq = 0;
    std::uint64_t applied = 0;
    std::uint64_t sender = 0;  // whose frames it takes now (not stored)
  };
  // The stream's standing; {0, 0} for one not tracked.
  Record record(std::string_view gateway, std::uint32_t array) const;
  // A stored stream, as if its frames had just been applied.
  void restore(const std::string& gateway, std::uint32_t array, Record r, Clock::time_point now);
  // Streams forgotten by idle expiry since the last call.
  std::vector<std::pair<std::string, std::uint32_t>> take_expired();

  std::size_t streams() const { return streams_.size(); }
  std::size_t expired() const { return expired_; }
  const SequencerLimits& limits() const { return limits_; }

 private:
  struct Stream {
    std::uint64_t last_seq = 0;
    std::uint64_t applied = 0;
    Clock::time_point last_seen{};
    std::uint64_t sender = 0;
    Clock::time_point sender_seen{};  // the sender's last frame, applied or not
  };
  void expire(Clock::time_point now);
  SequencerLimits limits_;
  std::map<std::pair<std::string, std::uint32_t>, Stream, std::less<>> streams_;
  Clock::time_point last_sweep_{};
  std::size_t expired_ = 0;
  std::vector<std::pair<std::string, std::uint32_t>> expired_keys_;
};

}  // namespace isostream::server
