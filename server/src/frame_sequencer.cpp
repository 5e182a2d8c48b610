// frame_sequencer.cpp: see frame_sequencer.hpp.
#include "isostream/server/frame_sequencer.hpp"

namespace isostream::server {

void FrameSequencer::expire(Clock::time_point now) {
  for (auto it = streams_.begin(); it != streams_.end();) {
    if (now - it->second.last_seen >= limits_.idle_expiry) {
      if (expired_keys_.size() < limits_.max_streams) expired_keys_.push_back(it->first);
      it = streams_.erase(it);
      ++expired_;
    } else {
      ++it;
    }
  }
  last_sweep_ = now;
}

FrameSequencer::Verdict FrameSequencer::admit(std::string_view gateway, std::uint32_t array, std::uint64_t seq,
                                              Clock::time_point now, bool in_order, std::uint64_t sender) {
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
    // An in-order stream the daemon has no record of starts at 1: a later
    // first seq means the frames before it were applied by a daemon that
    // died before committing them, and they are about to be resent. (A
    // sender that knows it was forgotten re-opens with in_order = false.)
    if (in_order && seq != 1) {
      v.reject = Reject::Gap;
      return v;
    }
    if (streams_.size() >= limits_.max_streams && now - last_sweep_ >= std::chrono::seconds(1)) expire(now);
    if (streams_.size() >= limits_.max_streams) {
      v.reject = Reject::Gateways;
      return v;
    }
    streams_.emplace(key, Stream{seq, 1, now, sender, now});
    v.new_stream = true;
    return v;
  }
  Stream& s = it->second;
  v.last = s.last_seq;
  // A frame without a sender id on a stream whose sender has one is
  // another sender too (an older peer, or a forged frame).
  const bool foreign = s.sender != 0 && sender != s.sender;
  if (foreign && now - s.sender_seen < limits_.sender_window) {
    v.reject = Reject::Shared;
    v.owner = s.sender;
    return v;
  }
  if (seq == s.last_seq) v.reject = Reject::Duplicate;
  else if (seq < s.last_seq) v.reject = Reject::Stale;
  else if (in_order && seq != s.last_seq + 1) v.reject = Reject::Gap;
  else if (seq - s.last_seq > limits_.max_seq_jump) v.reject = Reject::SeqJump;
  if (v.reject) {
    // A successor takes the stream over only with a frame it accepts: a
    // restarted gateway continues at the next seq, while a second gateway
    // whose seqs the stream has passed is still a second one.
    if (foreign) {
      v.reject = Reject::Shared;
      v.owner = s.sender;
    } else if (sender != 0 && sender == s.sender) {
      s.sender_seen = now;  // the owner's resend: alive
    }
    return v;
  }
  if (sender != 0) {
    s.sender = sender;  // the stream's own sender, or a successor after its silence
    s.sender_seen = now;
  }
  v.lost = seq - s.last_seq - 1;
  s.last_seq = seq;
  ++s.applied;
  s.last_seen = now;
  return v;
}

FrameSequencer::Record FrameSequencer::record(std::string_view gateway, std::uint32_t array) const {
  const auto it = streams_.find(std::make_pair(std::string(gateway), array));
  return it == streams_.end() ? Record{} : Record{it->second.last_seq, it->second.applied, it->second.sender};
}

void FrameSequencer::restore(const std::string& gateway, std::uint32_t array, Record r, Clock::time_point now) {
  streams_[{gateway, array}] = Stream{r.last_seq, r.applied, now, 0, {}};
}

std::vector<std::pair<std::string, std::uint32_t>> FrameSequencer::take_expired() {
  std::vector<std::pair<std::string, std::uint32_t>> out;
  out.swap(expired_keys_);
  return out;
}

}  // namespace isostream::server
