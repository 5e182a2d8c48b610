// store_health.hpp: the daemon's state store as the loop sees it. Commits
// and periodic syncs go through here; a failure (a full disk, an I/O error)
// is logged once, counted, fails /readyz (Metrics::store_ok) and stops
// acknowledgements, and the loop retries a second later. Without a store
// every call succeeds and nothing is written.
#pragma once
#include <chrono>
#include <memory>
#include <optional>

#include "isostream/server/logging.hpp"
#include "isostream/server/metrics.hpp"
#include "isostream/server/state_store.hpp"

namespace isostream::server {

// The state store and what it held at start-up (docs/ARCHITECTURE.md,
// "Durable state"). Without a store, acks say "applied" rather than
// "committed", and a restart starts a new epoch.
struct Durability {
  std::unique_ptr<StateStore> store;
  // A previous run's state; its samples are already in the LiveSurface's grid.
  std::optional<StoredState> restored;
  int sync_interval_ms = 1000;  // SyncMode::Periodic
};

class StoreHealth {
 public:
  using Clock = std::chrono::steady_clock;
  StoreHealth(Durability d, Metrics& metrics, std::shared_ptr<spdlog::logger> log);

  bool enabled() const { return d_.store != nullptr; }
  bool ok() const { return ok_; }
  // When a failed store is tried again.
  Clock::time_point retry_at() const { return retry_; }
  // The next periodic sync, or time_point::max() when each commit syncs.
  Clock::time_point next_sync() const;

  // Commits `c`; false (logged, counted) when the store failed.
  bool commit(const StoreCommit& c);
  // With SyncMode::Periodic, syncs when due.
  void sync_if_due();

  std::optional<StoredState>& restored() { return d_.restored; }
  const StateStore& store() const { return *d_.store; }

 private:
  void failed(const std::string& why);
  Durability d_;
  Metrics& metrics_;
  std::shared_ptr<spdlog::logger> log_;
  RateLimitedLog rate_log_;
  bool ok_ = true;
  Clock::time_point retry_{}, next_sync_{};
};

}  // namespace isostream::server
