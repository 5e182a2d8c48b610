// clone_client.hpp: the subscriber side of the Clone pattern, in one place
// for every program that follows the mesh stream. Subscribe first, then ask
// for a snapshot; drop updates already in the snapshot; apply the rest in
// seq order; on a gap, a new epoch, or a heartbeat ahead of us, resync with
// a fresh snapshot. One thread owns a CloneClient (ZeroMQ sockets are not
// thread-safe).
#pragma once
#include <zmq.hpp>

#include <chrono>
#include <cstdint>
#include <deque>
#include <optional>
#include <map>
#include <string>
#include <vector>

#include "isostream/subscriber/mesh_store.hpp"
#include "isostream/proto/curve.hpp"
#include "isostream/proto/errors.hpp"
#include "isostream/proto/messages.hpp"
#include "isostream/proto/transport.hpp"

namespace isostream::subscriber {

struct CloneOptions {
  std::string publish_endpoint = "tcp://127.0.0.1:5557";
  std::string snapshot_endpoint = "tcp://127.0.0.1:5556";
  std::chrono::milliseconds snapshot_timeout{5000};
  int rcvhwm = 100000;
  // One poll() resyncs at most this often; the rest waits for the next poll.
  int max_resyncs_per_poll = 1;
  // Keep the keys of the bricks changed since take_changes() (a live view
  // forwards just those); off, nothing is kept.
  bool track_changes = false;
  proto::CurveClient curve;  // off unless set: then the SUB and every request use it
};

// What changed since the last take_changes(): `reset` = a snapshot replaced
// the whole store (send everything); else the bricks updated by deltas, each
// with the daemon's send time of its latest delta.
struct CloneChanges {
  bool reset = false;
  std::vector<std::pair<BrickKey, std::uint64_t>> bricks;  // key, sent_unix_ns
};

struct CloneStats {
  std::uint64_t deltas_applied = 0;   // brick updates applied from PUB
  std::uint64_t deltas_skipped = 0;   // already covered by the snapshot
  std::uint64_t snapshots = 0;        // snapshots loaded (the first one included)
  std::uint64_t resyncs = 0;          // snapshots after the first
  std::uint64_t gaps = 0;             // seq gaps seen
  std::uint64_t epoch_changes = 0;
  std::uint64_t heartbeats = 0;
  std::uint64_t daemon_seq = 0;       // latest seq the daemon announced
  double last_delta_age_s = 0;        // now - send time of the last applied delta
};

// What a request to the daemon throws (proto/errors.hpp), also by these names.
using proto::RequestRefused;
using proto::SnapshotTimeout;

class CloneClient {
 public:
  CloneClient(zmq::context_t& ctx, CloneOptions options);

  // Loads a snapshot (throws SnapshotTimeout if the daemon does not answer).
  void sync();
  // Processes SUB messages until at least one brick update was applied or
  // `timeout` passed; resyncs as needed (at most max_resyncs_per_poll times).
  // Returns the number applied.
  std::size_t poll(std::chrono::milliseconds timeout);

  const MeshStore& store() const { return store_; }
  const CloneStats& stats() const { return stats_; }
  std::uint64_t epoch() const { return epoch_; }
  std::uint64_t seq() const { return seq_; }
  const proto::GridInfo& grid_info() const { return info_; }
  CloneChanges take_changes();
  // Times of the resyncs (not the first snapshot), for "falling behind" checks.
  const std::deque<std::chrono::steady_clock::time_point>& resync_times() const { return resync_times_; }

 private:
  bool handle(const proto::Received& msg);  // false = resync needed
  zmq::context_t& ctx_;
  CloneOptions opt_;
  zmq::socket_t sub_;
  MeshStore store_;
  CloneStats stats_;
  proto::GridInfo info_;
  std::uint64_t epoch_ = 0, seq_ = 0;
  bool need_sync_ = false;                 // a resync was due when the last poll hit its limit
  std::deque<std::uint64_t> old_epochs_;  // messages still queued from these are ignored
  std::deque<std::chrono::steady_clock::time_point> resync_times_;
  bool reset_ = false;                            // track_changes: a snapshot since take_changes()
  std::map<BrickKey, std::uint64_t> changed_;     // track_changes: bounded by the store's bricks
};

// Sends a Control request (new isovalue and/or estimator) and waits for the
// reply. Returns the reply; throws SnapshotTimeout on no answer and
// RequestRefused when the daemon could not read the request.
proto::ControlReply send_control(zmq::context_t& ctx, const std::string& snapshot_endpoint,
                                 const proto::Control& control, std::chrono::milliseconds timeout,
                                 const proto::CurveClient& curve = {});

}  // namespace isostream::subscriber
