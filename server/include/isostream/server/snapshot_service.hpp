// snapshot_service.hpp: late joiners' snapshots. A request takes a copy of
// the BrickCache's current entries (shared payloads, no copy of the meshes)
// and the epoch and seq they stand at; the loop then streams every open
// snapshot in chunks, round robin, never blocking: GridInfo, the bricks, and
// SnapshotEnd{seq}. A peer whose queue stays full for stall_ms loses its
// snapshot and is answered "busy" for penalty_ms, so that peers that never
// read cannot keep every slot from those that do. One snapshot per peer: a
// peer asking again restarts its own.
//
// Bounded: max_snapshots open at once (more is "busy"), max_stalled_peers
// remembered.
#pragma once
#include <chrono>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "isostream/server/brick_cache.hpp"
#include "isostream/server/daemon_transport.hpp"
#include "isostream/server/logging.hpp"
#include "isostream/server/metrics.hpp"

namespace isostream::server {

struct SnapshotLimits {
  std::size_t max_snapshots = 16;
  std::size_t chunk = 64;        // messages per snapshot per loop pass
  int stall_ms = 10000;
  int penalty_ms = 30000;
  std::size_t max_stalled_peers = 4096;
};

class SnapshotService {
 public:
  using Clock = std::chrono::steady_clock;
  SnapshotService(SnapshotLimits limits, Metrics& metrics, std::shared_ptr<spdlog::logger> log);

  struct Refusal {
    std::string why;
    int retry_after_ms = 0;
  };
  // Opens (or restarts) `peer`'s snapshot of `cache` at (epoch, seq), or
  // says why not (busy: retry later).
  std::optional<Refusal> open(const std::string& peer, const std::string& prefix, const BrickCache& cache,
                              std::uint64_t epoch, std::uint64_t seq, Clock::time_point now);

  // Moves every open snapshot on by up to a chunk; `grid_info()` is the
  // GridInfo payload to open each with. Returns true if any moved.
  bool pump(DaemonTransport& t, const std::function<std::string()>& grid_info);

  bool busy() const { return !jobs_.empty(); }

 private:
  struct Job {
    std::string peer;
    std::vector<BrickCache::Entry> bricks;
    std::size_t next = 0;
    std::uint64_t seq = 0, epoch = 0;
    bool info_sent = false;
    Clock::time_point progress{};  // last time the peer took a message
  };
  enum class Pump { Done, Blocked, Gone };
  Pump pump_one(DaemonTransport& t, Job& j, const std::function<std::string()>& grid_info);
  void remember_stalled(const std::string& peer, Clock::time_point now);

  SnapshotLimits lim_;
  Metrics& metrics_;
  std::shared_ptr<spdlog::logger> log_;
  RateLimitedLog rate_log_;
  std::deque<Job> jobs_;
  std::map<std::string, Clock::time_point> stalled_;  // peer -> refused until
};

}  // namespace isostream::server
