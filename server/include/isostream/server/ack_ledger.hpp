// ack_ledger.hpp: which gateway streams are owed an acknowledgement, and
// where each stood at the last commit. Frames mark their stream (admission);
// a tick commits the streams' records with the grid and then acknowledges
// each marked stream with what was committed. A StreamQuery is answered from
// the committed records, never from what is only in memory: a gateway that
// continues from there must not skip frames a crash could still lose.
//
// Bounded by the stream table: at most SequencerLimits::max_streams marked.
#pragma once
#include <cstddef>
#include <map>
#include <set>
#include <vector>

#include "isostream/proto/messages.hpp"
#include "isostream/server/frame_sequencer.hpp"
#include "isostream/server/state_store.hpp"

namespace isostream::server {

class AckLedger {
 public:
  explicit AckLedger(std::size_t max_marked) : max_marked_(max_marked) {}

  // A stream whose standing changed (a frame applied): always marked.
  void mark(const StreamKey& key) { marked_.insert(key); }
  // A stream that sent a resend or a frame past a gap: marked while the table
  // has room, so that its next ack tells its gateway where it stands (and to
  // resend from there after a gap).
  void mark_resend(const StreamKey& key, bool gap);
  // A stream that refused a frame of a second live sender: its next ack says
  // so (Ack.shared), with the sender it takes frames from.
  void mark_shared(const StreamKey& key);
  // Streams the sequencer forgot (idle expiry): deleted at the next commit.
  void forget(const StreamKey& key) { forget_.push_back(key); }
  // A stream restored from the store, as committed.
  void restore(const StreamKey& key, const StreamRecord& r) { committed_[key] = r; }

  bool due() const { return !marked_.empty() || !forget_.empty(); }
  std::size_t committed_streams() const { return committed_.size(); }

  // What the next commit writes: the marked streams' records, the forgotten ones.
  std::vector<std::pair<StreamKey, StreamRecord>> records(const FrameSequencer& seq) const;
  const std::vector<StreamKey>& forgotten() const { return forget_; }
  // After a commit (or, without a store, a tick): the acknowledgements of
  // the marked streams, which become the committed records. Clears the marks.
  std::vector<proto::Ack> settle(const FrameSequencer& seq, bool durable);
  // A StreamQuery's answer.
  proto::Ack query(const std::string& gateway, std::uint32_t array, bool durable) const;

 private:
  std::size_t max_marked_;
  std::set<StreamKey> marked_;                  // streams with news since the last tick
  std::set<StreamKey> gaps_;                    // of those, streams that saw a gap
  std::set<StreamKey> shared_;                  // of those, streams that refused a second sender
  std::map<StreamKey, StreamRecord> committed_; // each stream as of the last commit
  std::vector<StreamKey> forget_;
};

}  // namespace isostream::server
