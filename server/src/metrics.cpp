// metrics.cpp: Prometheus text rendering.
#include "isostream/server/metrics.hpp"

#include <sstream>

namespace iso::server {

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
  counter("frame_bytes_total", "Bytes of accepted frames.", frame_bytes);
  counter("samples_received_total", "Samples in accepted frames.", samples_received);
  counter("samples_changed_total", "Samples whose value or validity changed.", samples_changed);
  o << "# HELP isostream_samples_rejected_total Samples of accepted frames treated as dropouts, by reason.\n"
       "# TYPE isostream_samples_rejected_total counter\nisostream_samples_rejected_total{reason=\"range\"} "
    << samples_out_of_range.load() << "\n";
  counter("lost_frames_total", "Frames missing from gateways' frame_seq sequences.", lost_frames);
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
  gauge("publish_seq", "Last seq published in the current epoch.", publish_seq);
  gauge("bricks", "Non-empty bricks held.", bricks);
  gauge("vertices", "Vertices over all bricks (shared ones counted per brick).", vertices);
  gauge("triangles", "Triangles over all bricks.", triangles);
  gauge("dirty_bricks", "Bricks waiting to be re-extracted.", dirty_bricks);
  gauge("held_samples", "Samples that dropped out and keep their last measured value (--missing hold).", held_samples);
  gauge("estimated_samples", "Missing samples given a value from their neighbours.", estimated_samples);
  counter("holds_expired_total", "Held samples whose --hold-ms ran out.", holds_expired);
  o << remesh_seconds.render("isostream_remesh_seconds", "Time to re-extract the dirty bricks of one publish.");
  o << frame_to_publish_seconds.render("isostream_frame_to_publish_seconds",
                                        "From a frame's send time to the publish that includes it.");
  o << "# HELP isostream_ready 1 once the sockets are bound and the first mesh is built.\n"
       "# TYPE isostream_ready gauge\nisostream_ready " << (ready.load() ? 1 : 0) << "\n";
  return o.str();
}

}  // namespace iso::server
