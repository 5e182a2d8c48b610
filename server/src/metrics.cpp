// metrics.cpp: Prometheus text rendering.
#include "isostream/server/metrics.hpp"

#include <sstream>

namespace isostream::server {

void Histogram::observe(double s) {
  std::size_t i = 0;
  while (i < kBounds.size() && s > kBounds[i]) ++i;
  counts_[i].fetch_add(1, std::memory_order_relaxed);
  sum_.fetch_add(s, std::memory_order_relaxed);
}

std::string Histogram::render(const std::string& name, const std::string& help) const {
  std::ostringstream o;
  o << "# HELP " << name << " " << help << "\n# TYPE " << name << " histogram\n";
  std::uint64_t cum = 0;
  for (std::size_t i = 0; i < kBounds.size(); ++i) {
    cum += counts_[i].load(std::memory_order_relaxed);
    o << name << "_bucket{le=\"" << kBounds[i] << "\"} " << cum << "\n";
  }
  cum += counts_[kBounds.size()].load(std::memory_order_relaxed);
  o << name << "_bucket{le=\"+Inf\"} " << cum << "\n"
    << name << "_sum " << sum_.load(std::memory_order_relaxed) << "\n"
    << name << "_count " << cum << "\n";
  return o.str();
}

std::string Metrics::render() const {
  std::ostringstream o;
  auto counter = [&](const char* name, const char* help, const std::atomic<std::uint64_t>& v) {
    o << "# HELP isostream_" << name << " " << help << "\n# TYPE isostream_" << name << " counter\nisostream_"
      << name << " " << v.load() << "\n";
  };
  auto gauge = [&](const char* name, const char* help, const std::atomic<std::uint64_t>& v) {
    o << "# HELP isostream_" << name << " " << help << "\n# TYPE isostream_" << name << " gauge\nisostream_"
      << name << " " << v.load() << "\n";
  };
  counter("frames_accepted_total", "Sensor frames applied to the grid.", frames_accepted);
  o << "# HELP isostream_frames_rejected_total Sensor frames rejected, by reason.\n"
       "# TYPE isostream_frames_rejected_total counter\n";
  for (std::size_t i = 0; i < kAllRejects.size(); ++i)
    o << "isostream_frames_rejected_total{reason=\"" << reject_name(kAllRejects[i]) << "\"} "
      << frames_rejected[i].load() << "\n";
  o << "# HELP isostream_auth_failures_total Peers or messages refused by CURVE/ZAP policy, by socket and reason.\n"
       "# TYPE isostream_auth_failures_total counter\n";
  for (int s = 0; s < kAuthSockets; ++s)
    for (int r = 0; r < kAuthFailures; ++r)
      o << "isostream_auth_failures_total{socket=\"" << auth_socket_name(AuthSocket(s)) << "\",reason=\""
        << auth_failure_name(AuthFailure(r)) << "\"} " << auth_failures[std::size_t(s)][std::size_t(r)].load() << "\n";
  counter("key_reloads_total", "Allowlist reloads (SIGHUP) that took effect.", key_reloads);
  counter("frame_bytes_total", "Bytes of accepted frames.", frame_bytes);
  counter("samples_received_total", "Samples in accepted frames.", samples_received);
  counter("samples_changed_total", "Samples whose value or validity changed.", samples_changed);
  o << "# HELP isostream_samples_rejected_total Samples of accepted frames treated as dropouts, by reason.\n"
       "# TYPE isostream_samples_rejected_total counter\nisostream_samples_rejected_total{reason=\"range\"} "
    << samples_out_of_range.load() << "\n";
  counter("lost_frames_total", "Frames missing from gateways' frame_seq sequences.", lost_frames);
  gauge("ingest_queue_bytes", "Frame bytes read from the frames socket and waiting for the event loop.",
        ingest_queue_bytes);
  counter("ingest_backpressure_total",
          "Times the frames socket was left unread because the ingest queue was full (--ingest-queue-mib).",
          ingest_full);
  o << "# HELP isostream_frame_stamps_outside_window_total Frames whose send time is more than 10 min before "
       "or 5 s after the daemon's clock, left out of frame_to_publish_seconds.\n"
       "# TYPE isostream_frame_stamps_outside_window_total counter\n"
       "isostream_frame_stamps_outside_window_total{side=\"past\"} " << stamps_in_past.load() << "\n"
       "isostream_frame_stamps_outside_window_total{side=\"future\"} " << stamps_in_future.load() << "\n";
  counter("bricks_remeshed_total", "Dirty bricks re-extracted.", bricks_remeshed);
  counter("bricks_published_total", "Brick meshes published (changed or removed).", bricks_published);
  counter("snapshots_served_total", "Snapshots streamed to clients.", snapshots_served);
  counter("snapshots_dropped_total", "Snapshots abandoned: the client went away or stopped reading.", snapshots_dropped);
  counter("snapshots_busy_total", "Snapshot requests answered busy (--max-snapshots in progress).", snapshots_busy);
  counter("requests_rejected_total", "Malformed snapshot/control requests.", requests_rejected);
  counter("replies_dropped_total", "Replies to requests dropped: the peer was gone or not reading.", replies_dropped);
  counter("controls_applied_total", "Isovalue/estimator changes applied.", controls_applied);
  counter("heartbeats_total", "Heartbeats published.", heartbeats);
  gauge("gateway_streams", "(gateway, array) streams the sequencer tracks.", gateway_streams);
  gauge("epoch", "The current epoch (ns since 1970 at its start; kept across restarts with --state-dir).", epoch);
  gauge("publish_seq", "Last seq published in the current epoch.", publish_seq);
  gauge("bricks", "Non-empty bricks held.", bricks);
  gauge("vertices", "Vertices over all bricks (shared ones counted per brick).", vertices);
  gauge("triangles", "Triangles over all bricks.", triangles);
  gauge("dirty_bricks", "Bricks waiting to be re-extracted.", dirty_bricks);
  gauge("held_samples", "Samples that dropped out and keep their last measured value (--missing hold).", held_samples);
  gauge("estimated_samples", "Missing samples given a value from their neighbours.", estimated_samples);
  gauge("history_samples", "Missing samples estimated from their own history (--missing estimate, --history-frames).",
        history_samples);
  counter("holds_expired_total", "Held samples whose --hold-ms ran out.", holds_expired);
  counter("acks_published_total", "Acks published to gateways (one per stream per tick with news).", acks_published);
  counter("store_commits_total", "State store commits (one per publish tick with changes).", store_commits);
  counter("store_failures_total", "State store commits or syncs that failed (disk full, I/O error, map full).", store_failures);
  gauge("store_bytes", "Size of the state store's data file.", store_bytes);
  o << "# HELP isostream_store_ok 0 while the state store fails: nothing is acknowledged or published.\n"
       "# TYPE isostream_store_ok gauge\nisostream_store_ok " << (store_ok.load() ? 1 : 0) << "\n";
  o << store_commit_seconds.render("isostream_store_commit_seconds", "Time of one state store commit.");
  gauge("http_connections", "Open connections to this HTTP endpoint.", http.connections);
  counter("http_connections_evicted_total",
          "HTTP connections closed to admit a new one (--http-max-connections reached).", http.evicted);
  o << remesh_seconds.render("isostream_remesh_seconds", "Time to re-extract the dirty bricks of one publish.");
  o << frame_to_publish_seconds.render("isostream_frame_to_publish_seconds",
                                        "From a frame's send time to the publish that includes it.");
  o << "# HELP isostream_ready 1 once the sockets are bound and the first mesh is built.\n"
       "# TYPE isostream_ready gauge\nisostream_ready " << (ready.load() ? 1 : 0) << "\n";
  if (bus.shard.load() >= 0) {
    // What the cluster alerts in deploy/alerts.yml watch.
    o << "# HELP isostream_shard The cluster shard this daemon serves.\n# TYPE isostream_shard gauge\nisostream_shard "
      << bus.shard.load() << "\n";
    o << "# HELP isostream_bus_connected 1 while the bus connection is up.\n# TYPE isostream_bus_connected gauge\n"
      << "isostream_bus_connected " << (bus.connected.load() ? 1 : 0) << "\n";
    gauge("bus_applied_seq", "Last stream sequence committed to the state.", bus.applied_seq);
    const std::uint64_t last = bus.stream_last_seq.load(), applied = bus.applied_seq.load();
    o << "# HELP isostream_bus_consumer_lag Messages in the shard's stream not yet committed.\n"
      << "# TYPE isostream_bus_consumer_lag gauge\nisostream_bus_consumer_lag " << (last > applied ? last - applied : 0)
      << "\n";
    counter("bus_redeliveries_total", "Stream messages delivered again and skipped (applied once).", bus.redeliveries);
    counter("lease_renewals_total", "Shard lease renewals.", bus.lease_renewals);
    counter("lease_takeovers_total", "Shard leases this process took.", bus.lease_takeovers);
    gauge("bus_queue_bytes", "Fetched stream messages waiting for the loop, bytes.", bus.queue_bytes);
    counter("bus_fetch_errors_total", "Failed fetches from the stream (bus down or no leader).", bus.fetch_errors);
  }
  return o.str();
}

}  // namespace isostream::server
