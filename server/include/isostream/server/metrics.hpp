// metrics.hpp: the daemon's counters and gauges, written by the event loop
// and read by the HTTP thread (atomics only), rendered as Prometheus text
// exposition format 0.0.4. Every series is prefixed isostream_.
#pragma once
#include <array>
#include <atomic>
#include <cstdint>
#include <string>

#include "isostream/http/counters.hpp"
#include "isostream/server/key_ring.hpp"
#include "isostream/server/reject.hpp"

namespace isostream::server {

class Histogram {
 public:
  static constexpr std::array<double, 13> kBounds = {0.0002, 0.0005, 0.001, 0.002, 0.005, 0.01, 0.02,
                                                     0.05,   0.1,    0.2,   0.5,   1.0,   5.0};
  void observe(double seconds);
  std::string render(const std::string& name, const std::string& help) const;

 private:
  std::array<std::atomic<std::uint64_t>, kBounds.size() + 1> counts_{};
  std::atomic<double> sum_{0};
};

struct Metrics {
  std::atomic<std::uint64_t> frames_accepted{0};
  std::array<std::atomic<std::uint64_t>, kAllRejects.size()> frames_rejected{};
  std::atomic<std::uint64_t> frame_bytes{0};
  std::atomic<std::uint64_t> samples_received{0};
  std::atomic<std::uint64_t> samples_changed{0};
  std::atomic<std::uint64_t> samples_out_of_range{0};
  std::atomic<std::uint64_t> lost_frames{0};
  std::atomic<std::uint64_t> ingest_queue_bytes{0};  // frames read from the socket, not yet taken by the loop
  std::atomic<std::uint64_t> ingest_full{0};         // times the intake stopped reading: its queue was full
  // Frames whose Header.sent_unix_ns is more than 10 min behind or 5 s ahead
  // of the daemon's clock (Daemon::observe_latency): left out of
  // frame_to_publish_seconds.
  std::atomic<std::uint64_t> stamps_in_past{0}, stamps_in_future{0};
  std::atomic<std::uint64_t> bricks_remeshed{0};
  std::atomic<std::uint64_t> bricks_published{0};
  std::atomic<std::uint64_t> snapshots_served{0};
  std::atomic<std::uint64_t> snapshots_dropped{0};
  std::atomic<std::uint64_t> snapshots_busy{0};
  std::atomic<std::uint64_t> requests_rejected{0};
  std::atomic<std::uint64_t> replies_dropped{0};
  std::atomic<std::uint64_t> gateway_streams{0};
  std::atomic<std::uint64_t> controls_applied{0};
  std::atomic<std::uint64_t> heartbeats{0};
  std::atomic<std::uint64_t> publish_seq{0};
  std::atomic<std::uint64_t> epoch{0};
  std::atomic<std::uint64_t> bricks{0};
  std::atomic<std::uint64_t> vertices{0};
  std::atomic<std::uint64_t> triangles{0};
  std::atomic<std::uint64_t> dirty_bricks{0};
  std::atomic<std::uint64_t> held_samples{0};
  std::atomic<std::uint64_t> estimated_samples{0};
  std::atomic<std::uint64_t> history_samples{0};
  std::atomic<std::uint64_t> holds_expired{0};
  std::atomic<std::uint64_t> acks_published{0};
  std::atomic<std::uint64_t> store_commits{0};
  std::atomic<std::uint64_t> store_failures{0};
  std::atomic<std::uint64_t> store_bytes{0};
  std::atomic<bool> store_ok{true};
  Histogram store_commit_seconds;
  // Refused peers by socket and reason (key_ring.hpp); written by the ZAP
  // handler's thread and the event loop.
  std::array<std::array<std::atomic<std::uint64_t>, kAuthFailures>, kAuthSockets> auth_failures{};
  std::atomic<std::uint64_t> key_reloads{0};
  http::Counters http;  // written by the HTTP thread
  Histogram remesh_seconds;
  Histogram frame_to_publish_seconds;  // sender's send time to our publish
  std::atomic<std::int64_t> loop_heartbeat_ns{0};  // steady clock of the last loop pass
  // Frames handled (accepted or rejected) as of the last loop pass that left
  // nothing to remesh, commit, publish or acknowledge: every effect of the
  // first frames_settled frames is on the wire. Not rendered; tests wait on it.
  std::atomic<std::uint64_t> frames_settled{0};
  std::atomic<bool> ready{false};
  // A cluster shard's (cluster/shard_transport.hpp), rendered only when
  // shard >= 0; written by the fetcher thread and the loop.
  struct Bus {
    std::atomic<int> shard{-1};
    std::atomic<bool> connected{false};
    std::atomic<std::uint64_t> applied_seq{0};     // last stream sequence committed
    std::atomic<std::uint64_t> stream_last_seq{0}; // the stream's last sequence, as last seen
    std::atomic<std::uint64_t> redeliveries{0};    // messages delivered again and skipped
    std::atomic<std::uint64_t> lease_renewals{0};
    std::atomic<std::uint64_t> lease_takeovers{0}; // leases this process took (1 per start; a standby's takeover)
    std::atomic<std::uint64_t> queue_bytes{0};
    std::atomic<std::uint64_t> fetch_errors{0};
  } bus;

  std::string render() const;
};

}  // namespace isostream::server
