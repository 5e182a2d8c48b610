// ack_ledger.cpp: see ack_ledger.hpp.
#include "isostream/server/ack_ledger.hpp"

namespace isostream::server {

void AckLedger::mark_resend(const StreamKey& key, bool gap) {
  if (marked_.size() >= max_marked_ && !marked_.count(key)) return;
  marked_.insert(key);
  if (gap) gaps_.insert(key);
}

void AckLedger::mark_shared(const StreamKey& key) {
  if (marked_.size() >= max_marked_ && !marked_.count(key)) return;
  marked_.insert(key);
  shared_.insert(key);
}

std::vector<std::pair<StreamKey, StreamRecord>> AckLedger::records(const FrameSequencer& seq) const {
  std::vector<std::pair<StreamKey, StreamRecord>> out;
  for (const auto& key : marked_) {
    const auto r = seq.record(key.first, key.second);
    if (r.last_seq) out.push_back({key, {r.last_seq, r.applied}});
  }
  return out;
}

std::vector<proto::Ack> AckLedger::settle(const FrameSequencer& seq, bool durable) {
  for (const auto& key : forget_) committed_.erase(key);
  forget_.clear();
  std::vector<proto::Ack> acks;
  for (const auto& key : marked_) {
    const auto r = seq.record(key.first, key.second);
    const bool gap = gaps_.count(key) > 0;
    if (!r.last_seq && !gap) continue;
    // A gap on a stream with no record is acknowledged as "0": its sender
    // resends from its oldest unacknowledged frame (or re-opens the stream).
    if (r.last_seq) committed_[key] = {r.last_seq, r.applied};
    acks.push_back({key.first, key.second, r.last_seq, r.applied, durable, gap, r.sender, shared_.count(key) > 0});
  }
  marked_.clear();
  gaps_.clear();
  shared_.clear();
  return acks;
}

proto::Ack AckLedger::query(const std::string& gateway, std::uint32_t array, bool durable) const {
  proto::Ack a{gateway, array, 0, 0, durable, false};
  if (const auto it = committed_.find(StreamKey{gateway, array}); it != committed_.end()) {
    a.durable_frame_seq = it->second.last_seq;
    a.frames_applied = it->second.applied;
  }
  return a;
}

}  // namespace isostream::server
