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
#include <memory>
#include <string>
#include <vector>

#include "isostream/proto/transport.hpp"
#include "isostream/server/brick_cache.hpp"
#include "isostream/server/frame_sequencer.hpp"
#include "isostream/server/live_surface.hpp"
#include "isostream/server/logging.hpp"
#include "isostream/server/metrics.hpp"

namespace iso::server {

struct DaemonConfig {
  std::string frames_endpoint = "tcp://*:5558";
  std::string publish_endpoint = "tcp://*:5557";
  std::string snapshot_endpoint = "tcp://*:5556";
  int tick_ms = 10;             // publish pacing: one per tick on average, bursts of 2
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
  int router_hwm = 512;                  // ROUTER send queue per peer, messages
};

class Daemon {
 public:
  Daemon(zmq::context_t& ctx, DaemonConfig cfg, LiveSurface surface, std::shared_ptr<spdlog::logger> log,
         Metrics& metrics);
  // Runs until `stop_fd` becomes readable (a signalfd or eventfd), then stops
  // intake, publishes what is pending, and returns 0.
  int run(int stop_fd);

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
  void handle_frame(const proto::Received& msg);
  void handle_request(const proto::Received& msg);
  void reply(const std::string& identity, std::string_view topic, proto::Kind kind, const std::string& payload);
  void reply_error(const std::string& identity, const std::string& why, int retry_after_ms = 0);
  void apply_control(const std::string& identity, std::string_view payload);
  bool pump_snapshots();  // true if any snapshot moved
  void publish_dirty();
  void publish_info();
  void heartbeat();
  std::string grid_info() const;
  void new_epoch();

  zmq::context_t& ctx_;
  DaemonConfig cfg_;
  LiveSurface surface_;
  BrickCache cache_;
  FrameSequencer sequencer_;
  std::shared_ptr<spdlog::logger> log_;
  Metrics& metrics_;
  RateLimitedLog rate_log_;
  zmq::socket_t pull_, pub_, router_;
  std::uint64_t epoch_ = 0, seq_ = 0;
  std::deque<SnapshotJob> jobs_;
  std::vector<std::uint64_t> pending_sent_ns_;  // send times of frames awaiting publish
};

// The epoch after `previous`: the current time in ns since 1970, or
// previous + 1 if the clock has not moved past it, so epochs only increase.
std::uint64_t next_epoch(std::uint64_t previous);

}  // namespace iso::server
