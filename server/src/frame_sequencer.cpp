// frame_sequencer.cpp: see frame_sequencer.hpp.
#include "isostream/server/frame_sequencer.hpp"

namespace iso::server {

void FrameSequencer::expire(Clock::time_point now) {
  for (auto it = streams_.begin(); it != streams_.end();) {
    if (now - it->second.last_seen >= limits_.idle_expiry) {
      it = streams_.erase(it);
      ++expired_;
    } else {
      ++it;
    }
  }
  last_sweep_ = now;
}

FrameSequencer::Verdict FrameSequencer::admit(std::string_view gateway, std::uint32_t array, std::uint64_t seq,
                                              Clock::time_point now) {
  Verdict v;
  if (seq == 0) {
    v.reject = Reject::Seq;
    return v;
  }
  // Sweep idle streams at most once a second, and only when it matters
  // (the table is full), so the common path stays one map lookup.
  const auto key = std::make_pair(std::string(gateway), array);
  auto it = streams_.find(key);
  if (it == streams_.end()) {
    if (streams_.size() >= limits_.max_streams && now - last_sweep_ >= std::chrono::seconds(1)) expire(now);
    if (streams_.size() >= limits_.max_streams) {
      v.reject = Reject::Gateways;
      return v;
    }
    streams_.emplace(key, Stream{seq, now});
    v.new_stream = true;
    return v;
  }
  Stream& s = it->second;
  v.last = s.last_seq;
  if (seq == s.last_seq) v.reject = Reject::Duplicate;
  else if (seq < s.last_seq) v.reject = Reject::Stale;
  else if (seq - s.last_seq > limits_.max_seq_jump) v.reject = Reject::SeqJump;
  if (v.reject) return v;
  v.lost = seq - s.last_seq - 1;
  s.last_seq = seq;
  s.last_seen = now;
  return v;
}

}  // namespace iso::server
