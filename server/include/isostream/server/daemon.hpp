// daemon.hpp: the isostreamd event loop. One thread owns the LiveSurface,
// the BrickCache and every unit below, and drives them through the
// DaemonTransport (ZeroMQ for the single daemon):
//
//   frame    -> FrameAdmission (decode, identity, sequence, limits)
//            -> LiveSurface::write (grid, estimation, dirty bricks)
//   tick     -> 1. remesh_dirty   dirty bricks re-extracted on the worker pool
//               2. commit         grid blocks, streams and versions to the store
//               3. publish        GridInfo of a new epoch, then one BrickMesh per change
//               4. acknowledge    each marked gateway stream, as committed
//   request  -> SnapshotService (late joiners), Control, StreamQuery
//
// A tick runs when the PublishPacer allows (at most 1.25 per tick_ms on
// average, bursts of 2). A failed commit publishes and acknowledges nothing
// and keeps everything for the next try. See docs/ARCHITECTURE.md for the
// path and docs/PROTOCOL.md for the wire rules.
#pragma once
#include <zmq.hpp>

#include <chrono>
#include <cstdint>
#include <map>
#include <optional>
#include <set>
#include <memory>
#include <string>
#include <vector>

#include "isostream/server/ack_ledger.hpp"
#include "isostream/server/brick_cache.hpp"
#include "isostream/server/daemon_config.hpp"
#include "isostream/server/daemon_transport.hpp"
#include "isostream/server/frame_admission.hpp"
#include "isostream/server/live_surface.hpp"
#include "isostream/server/logging.hpp"
#include "isostream/server/metrics.hpp"
#include "isostream/server/snapshot_service.hpp"
#include "isostream/server/store_health.hpp"

namespace isostream::server {

class Daemon {
 public:
  // The single daemon: ZeroMQ sockets on cfg's endpoints (zmq_transport.hpp).
  Daemon(zmq::context_t& ctx, DaemonConfig cfg, LiveSurface surface, std::shared_ptr<spdlog::logger> log,
         Metrics& metrics, Durability durability = {});
  // Any transport; cfg's endpoint and socket fields are then unused.
  Daemon(std::unique_ptr<DaemonTransport> transport, DaemonConfig cfg, LiveSurface surface,
         std::shared_ptr<spdlog::logger> log, Metrics& metrics, Durability durability = {});
  // Runs until `stop_fd` becomes readable (a signalfd or eventfd), then stops
  // intake, publishes what is pending, and returns 0 (1 if the transport can
  // no longer enforce access: without its ZAP handler libzmq would admit
  // everyone). Each time `reload_fd` (a non-blocking signalfd for SIGHUP, or
  // an eventfd; -1 = none) becomes readable the transport re-reads its
  // allowlists. Throws std::runtime_error when the transport cannot open.
  int run(int stop_fd, int reload_fd = -1);

 private:
  void handle_frame(const InboundMessage& msg);
  void handle_request(const InboundMessage& msg);
  void reply(const std::string& peer, std::string_view topic, proto::Kind kind, const std::string& payload);
  void reply_error(const std::string& peer, const std::string& why, int retry_after_ms = 0);
  void apply_control(const std::string& peer, std::string_view payload);
  void answer_stream_query(const std::string& peer, std::string_view payload);
  bool tick_due() const;  // something to remesh, commit or acknowledge

  // One publish tick, its passes in order (see the top of this file).
  void tick();
  void remesh_dirty();
  bool commit();
  void publish_changes();
  void acknowledge_streams();
  void observe_latency();

  void restore_published();  // start-up from a stored state: the cache, without publishing
  void surface_gauges();     // the surface's gauges in Metrics
  void heartbeat();
  std::string grid_info() const;
  void new_epoch(std::optional<std::uint64_t> exact = std::nullopt);  // exact: a cluster-wide Control's epoch

  std::unique_ptr<DaemonTransport> transport_;
  DaemonConfig cfg_;
  LiveSurface surface_;
  BrickCache cache_;
  std::shared_ptr<spdlog::logger> log_;
  Metrics& metrics_;
  RateLimitedLog rate_log_;
  FrameAdmission admission_;
  AckLedger acks_;
  SnapshotService snapshots_;
  StoreHealth store_;
  std::uint64_t epoch_ = 0, seq_ = 0;
  std::uint64_t frames_handled_ = 0;
  std::uint64_t bus_seq_ = 0;        // cluster shard: the last stream sequence applied
  std::uint64_t bus_committed_ = 0;  // and the last one committed
  std::vector<std::uint64_t> pending_sent_ns_;  // send times of frames awaiting publish (one per applied frame)
  std::set<int> unsaved_blocks_;                // sample blocks changed since the last commit
  std::map<int, BrickChange> unpublished_;      // remeshed, waiting for a commit that failed
  bool info_dirty_ = true;                      // settings or epoch not yet committed
  bool announce_info_ = true;                   // GridInfo of a new epoch not yet published
};

// The epoch after `previous`: the current time in ns since 1970, or
// previous + 1 if the clock has not moved past it, so epochs only increase.
std::uint64_t next_epoch(std::uint64_t previous);

}  // namespace isostream::server
