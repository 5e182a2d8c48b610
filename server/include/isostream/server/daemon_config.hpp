// daemon_config.hpp: isostreamd's settings, as main() parses them and the
// tests set them: the loop's (pacing, workers, snapshots, limits) and the
// ZeroMQ transport's (endpoints, queues, CURVE), which reads its part.
#pragma once
#include <cstddef>
#include <string>

#include <optional>

#include "isostream/server/frame_sequencer.hpp"
#include "isostream/server/grid_window.hpp"
#include "isostream/server/key_ring.hpp"

namespace isostream::server {

struct DaemonConfig {
  std::string frames_endpoint = "tcp://*:5558";
  std::string publish_endpoint = "tcp://*:5557";
  std::string snapshot_endpoint = "tcp://*:5556";
  // A cluster shard: the surface is this window of a larger grid; frames
  // and published bricks are in the larger grid's terms. Unset: the whole grid.
  std::optional<GridWindow> window;
  int tick_ms = 10;             // publish pacing (PublishPacer): at most 1.25 per tick on average, bursts of 2
  int threads = 2;              // remesh workers
  int heartbeat_ms = 1000;
  std::size_t max_frame_bytes = 64u << 20;
  // Frames read from the socket and not yet applied: at most this many
  // bytes and messages (frame_intake.hpp); 0 bytes = derived from memory.
  std::size_t ingest_queue_bytes = 0;
  std::size_t ingest_queue_messages = 100000;
  SequencerLimits sequencer;
  int pub_hwm = 100000;
  // Snapshots (snapshot_service.hpp): at most max_snapshots at once, each
  // streamed snapshot_chunk messages per loop pass; a peer that takes
  // nothing for snapshot_stall_ms loses its snapshot and is answered "busy"
  // for snapshot_penalty_ms (at most max_stalled_peers remembered).
  std::size_t max_snapshots = 16;
  std::size_t snapshot_chunk = 64;
  int snapshot_stall_ms = 10000;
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

}  // namespace isostream::server
