// daemon.hpp: the isostreamd event loop. One thread owns every socket, the
// LiveSurface and the BrickCache: it takes frames from PULL (decode_frame,
// then FrameSequencer), answers snapshot and control requests on ROUTER,
// re-extracts dirty bricks when the PublishPacer allows (on a worker pool for
// the duration of the call), encodes them into the BrickCache, assigns seq
// and publishes on PUB. See docs/PROTOCOL.md for the wire rules and
// docs/ARCHITECTURE.md for the path.
#pragma once
#include <zmq.hpp>

#include <chrono>
#include <cstdint>
#include <deque>
#include <map>
#include <optional>
#include <set>
#include <memory>
#include <string>
#include <vector>

#include "isostream/proto/transport.hpp"
#include "isostream/server/brick_cache.hpp"
#include "isostream/server/frame_sequencer.hpp"
#include "isostream/server/key_ring.hpp"
#include "isostream/server/live_surface.hpp"
#include "isostream/server/logging.hpp"
#include "isostream/server/metrics.hpp"
#include "isostream/server/state_store.hpp"
#include "isostream/server/zap_handler.hpp"

namespace isostream::server {

struct DaemonConfig {
  std::string frames_endpoint = "tcp://*:5558";
  std::string publish_endpoint = "tcp://*:5557";
  std::string snapshot_endpoint = "tcp://*:5556";
  int tick_ms = 10;             // publish pacing (PublishPacer): at most 1.25 per tick on average, bursts of 2
  int threads = 2;              // remesh workers
  int heartbeat_ms = 1000;
  std::size_t max_frame_bytes = 64u << 20;
  SequencerLimits sequencer;
  int pub_hwm = 100000;
  // Snapshots. Each is streamed in chunks, round robin, never blocking: a
  // peer whose queue stays full for snapshot_stall_ms loses its snapshot.
  // More than max_snapshots at once: the request is answered "busy".
  std::size_t max_snapshots = 16;
  std::size_t snapshot_chunk = 64;       // messages per snapshot per loop pass
  int snapshot_stall_ms = 10000;
  // A peer whose snapshot was dropped for stalling is answered "busy" for
  // this long (at most max_stalled_peers remembered), so peers that never
  // read cannot keep every slot taken from those that do. One snapshot per
  // peer: a peer asking again restarts its own.
  int snapshot_penalty_ms = 30000;
  std::size_t max_stalled_peers = 4096;
  int router_hwm = 512;                  // ROUTER send queue per peer, messages
  // After a restart from the state store, frames wait this long so that
  // subscribers of the previous run (ZeroMQ reconnects every 100 ms) are
  // connected again before the first delta: they continue without a resync.
  int restore_grace_ms = 1000;
  // CURVE on all three sockets with per-role allowlists (key_ring.hpp);
  // off when curve_secret is empty.
  SecurityOptions security;
  int insecure_warning_s = 60;  // without CURVE on a non-loopback endpoint: warn at start and this often
};

// The state store and what it held at start-up (docs/ARCHITECTURE.md,
// "Durable state"). Without a store, acks say "applied" rather than
// "committed", and a restart starts a new epoch.
struct Durability {
  std::unique_ptr<StateStore> store;
  // A previous run's state; its samples are already in the LiveSurface's grid.
  std::optional<StoredState> restored;
  int sync_interval_ms = 1000;  // SyncMode::Periodic
};

class Daemon {
 public:
  Daemon(zmq::context_t& ctx, DaemonConfig cfg, LiveSurface surface, std::shared_ptr<spdlog::logger> log,
         Metrics& metrics, Durability durability = {});
  // Runs until `stop_fd` becomes readable (a signalfd or eventfd), then stops
  // intake, publishes what is pending, and returns 0 (1 if the ZAP handler
  // died: without it libzmq would admit everyone). Each time `reload_fd`
  // (a non-blocking signalfd for SIGHUP, or an eventfd; -1 = none) becomes
  // readable the allowlists are read again; when a key lost its access,
  // every connection is closed so that each peer is admitted anew.
  int run(int stop_fd, int reload_fd = -1);

 private:
  struct SnapshotJob {
    std::string identity;
    std::vector<BrickCache::Entry> bricks;
    std::size_t next = 0;
    std::uint64_t seq = 0, epoch = 0;
    bool info_sent = false;
    std::chrono::steady_clock::time_point progress{};  // last time the peer took a message
  };
  enum class Pump { Done, Blocked, Gone };
  Pump pump_one(SnapshotJob& j);
  void bind();
  void secure(zmq::socket_t& s, AuthSocket which);  // CURVE server + ZAP domain + handshake monitor
  std::shared_ptr<const KeyRing> load_keys();  // the allowlists, what was skipped logged
  void reload_keys();
  void rebind();                  // closes every connection (unbind + bind each endpoint)
  void count_handshake_failures();  // drains the monitors' events
  bool insecure_exposure() const;   // CURVE off on a non-loopback endpoint
  // The roles of the peer that sent `msg`; everything when CURVE is off.
  unsigned peer_roles(const proto::Received& msg) const;
  void handle_frame(const proto::Received& msg);
  void handle_request(const proto::Received& msg);
  void reply(const std::string& identity, std::string_view topic, proto::Kind kind, const std::string& payload);
  void reply_error(const std::string& identity, const std::string& why, int retry_after_ms = 0);
  void apply_control(const std::string& identity, std::string_view payload);
  bool pump_snapshots();  // true if any snapshot moved
  bool tick_due() const;  // something to remesh, commit or acknowledge
  // One publish tick: remesh the dirty bricks, commit what changed to the
  // store, then publish (GridInfo of a new epoch, bricks, acks). A failed
  // commit publishes nothing and keeps everything for the next try.
  void tick();
  void restore_published();  // start-up from a stored state: the cache, without publishing
  void store_failed(const std::string& why);
  void surface_gauges();  // the surface's gauges in Metrics
  void answer_stream_query(const std::string& identity, std::string_view payload);
  void publish_info();
  void heartbeat();
  std::string grid_info() const;
  void new_epoch();
  void remember_stalled(const std::string& identity, std::chrono::steady_clock::time_point now);

  zmq::context_t& ctx_;
  DaemonConfig cfg_;
  LiveSurface surface_;
  BrickCache cache_;
  FrameSequencer sequencer_;
  std::shared_ptr<spdlog::logger> log_;
  Metrics& metrics_;
  RateLimitedLog rate_log_;
  zmq::socket_t pull_, pub_, router_;
  std::unique_ptr<ZapHandler> zap_;        // with CURVE: answers the handshakes
  std::vector<zmq::socket_t> monitors_;    // with CURVE: failed handshakes, per socket (AuthSocket order)
  std::uint64_t epoch_ = 0, seq_ = 0;
  std::uint64_t frames_handled_ = 0;
  std::deque<SnapshotJob> jobs_;
  std::map<std::string, std::chrono::steady_clock::time_point> stalled_;  // identity -> refused until
  std::vector<std::uint64_t> pending_sent_ns_;  // send times of frames awaiting publish

  // Durability and acks. All bounded by the stream table (--max-gateways)
  // or the grid's block and brick counts.
  Durability durable_;
  std::set<StreamKey> to_ack_;                 // streams with news since the last tick
  std::set<StreamKey> gaps_;                   // of those, streams that saw a gap
  std::map<StreamKey, StreamRecord> acked_;    // each stream as of the last commit
  std::set<int> unsaved_blocks_;
  std::vector<StreamKey> forget_;
  std::map<int, BrickChange> unpublished_;     // remeshed, waiting for a commit that failed
  bool info_dirty_ = true;                     // settings or epoch not yet committed
  bool announce_info_ = true;                  // GridInfo of a new epoch not yet published
  bool store_ok_ = true;
  std::chrono::steady_clock::time_point store_retry_{}, next_sync_{};
};

// The epoch after `previous`: the current time in ns since 1970, or
// previous + 1 if the clock has not moved past it, so epochs only increase.
std::uint64_t next_epoch(std::uint64_t previous);

}  // namespace isostream::server
