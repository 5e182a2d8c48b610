// store_health.cpp: see store_health.hpp.
#include "isostream/server/store_health.hpp"

namespace isostream::server {

StoreHealth::StoreHealth(Durability d, Metrics& metrics, std::shared_ptr<spdlog::logger> log)
    : d_(std::move(d)), metrics_(metrics), log_(std::move(log)) {}

StoreHealth::Clock::time_point StoreHealth::next_sync() const {
  if (d_.store && d_.store->options().sync == SyncMode::Periodic) return next_sync_;
  return Clock::time_point::max();
}

void StoreHealth::failed(const std::string& why) {
  if (ok_) log_->error("state store failed, frames are no longer acknowledged: {}", why);
  else rate_log_.warn(*log_, "store", "state store still failing: " + why);
  ok_ = false;
  metrics_.store_ok = false;
  ++metrics_.store_failures;
  retry_ = Clock::now() + std::chrono::seconds(1);
}

bool StoreHealth::commit(const StoreCommit& c) {
  if (!d_.store) return true;
  const auto t0 = Clock::now();
  try {
    d_.store->commit(c);
  } catch (const StoreError& e) {
    failed(e.what());
    return false;
  }
  metrics_.store_commit_seconds.observe(std::chrono::duration<double>(Clock::now() - t0).count());
  ++metrics_.store_commits;
  metrics_.store_bytes = d_.store->bytes();
  if (!ok_) log_->info("state store recovered: acknowledging again");
  ok_ = true;
  metrics_.store_ok = true;
  return true;
}

void StoreHealth::sync_if_due() {
  if (!d_.store || d_.store->options().sync != SyncMode::Periodic || Clock::now() < next_sync_) return;
  next_sync_ = Clock::now() + std::chrono::milliseconds(d_.sync_interval_ms);
  try {
    d_.store->sync();
  } catch (const StoreError& e) {
    failed(e.what());
  }
}

}  // namespace isostream::server
