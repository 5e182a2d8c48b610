// cluster_bench.hpp: `isostream-bench --sections cluster`. Three nats-server
// processes on loopback (Debian's /usr/sbin/nats-server), then in one run:
// JetStream's own async publish rate for the piece sizes the cluster sends,
// the cluster's acknowledged and applied frames/s and frame -> delta latency
// for 1, 2 and 3 shards (isostreamd processes), and failover time (SIGKILL
// of a shard -> the standby advertising it). The single daemon's ZeroMQ
// figure is measured by the caller in the same process and passed in.
#pragma once

namespace isostream::bench {

struct ClusterBenchOptions {
  int threads = 1;      // each shard's remesh workers
  bool quick = false;
  double single_daemon_fps = 0;  // the ZeroMQ path, same run
  double single_daemon_median_ms = 0;
};

// Prints the table; returns 0, or 77 when nats-server is not installed.
int run_cluster_bench(const ClusterBenchOptions& o);

}  // namespace isostream::bench
