// shard_daemon.hpp: `isostreamd --bus URLS --shard K | --standby`. Connects
// to the bus (retrying with backoff, a log line per try), reads the
// cluster's config, takes shard K's lease (or, as a standby, the first
// lapsed one), builds the shard's window from its starting samples or its
// state directory, and runs the single daemon's event loop on a
// ShardTransport. The shard's own state lives in STATE_DIR/shard-K, so a
// standby that served a shard before resumes from what it committed.
#pragma once
#include <memory>
#include <string>

#include "isostream/bus/bus.hpp"
#include "isostream/server/daemon_config.hpp"
#include "isostream/server/logging.hpp"
#include "isostream/server/metrics.hpp"
#include "isostream/server/state_store.hpp"

namespace isostream::cluster {

struct ShardDaemonOptions {
  bus::BusOptions bus;
  std::string array = "iso";
  int shard = -1;            // -1 = standby: serve whichever shard lapses first
  std::string advertise_host = "127.0.0.1";
  server::DaemonConfig daemon;  // its publish/snapshot endpoints; frames come from the bus
  server::StoreOptions store;   // dir empty = in memory only
  int sync_interval_ms = 1000;
};

// Runs until stop_fd is readable; returns the exit code (0 clean stop, 1
// when the lease was lost). Throws std::runtime_error on a bad config.
int serve_shard(const ShardDaemonOptions& options, int stop_fd, int reload_fd, std::shared_ptr<spdlog::logger> log,
                server::Metrics& metrics);

}  // namespace isostream::cluster
