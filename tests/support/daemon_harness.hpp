// daemon_harness.hpp: runs the real isostreamd event loop on a thread of the
// test process, over ipc:// endpoints unique to the test, and gives the test
// a gateway PUSH socket and helpers to build frames.
#pragma once
#include <optional>
#include <sys/eventfd.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <functional>
#include <memory>
#include <string>
#include <thread>

#include "isostream/server/daemon.hpp"
#include "isostream/proto/codec.hpp"
#include "isostream/proto/transport.hpp"

namespace isostream::test {

inline std::string unique_ipc(const std::string& what) {
  static std::atomic<int> counter{0};
  return "ipc:///tmp/isostream-test-" + std::to_string(::getpid()) + "-" + std::to_string(counter++) + "-" + what;
}

// The next message on a SUB, waiting up to `quiet` for it (what was published
// may still be in flight between the sockets); empty once nothing more comes.
inline std::optional<proto::Received> next_message(zmq::socket_t& sub,
                                                  std::chrono::milliseconds quiet = std::chrono::milliseconds(300)) {
  zmq::pollitem_t item{sub.handle(), 0, ZMQ_POLLIN, 0};
  if (zmq::poll(&item, 1, quiet) <= 0) return std::nullopt;
  return proto::receive(sub, true);
}

class DaemonHarness {
 public:
  DaemonHarness(Grid grid, float iso, NormalOptions opt, int brick = 8, int tick_ms = 0, int pub_hwm = 100000,
                server::MissingOptions missing = {}, std::function<void(server::DaemonConfig&)> configure = {})
      : log(server::make_json_logger("test-daemon", "off")) {
    cfg.frames_endpoint = unique_ipc("frames");
    cfg.publish_endpoint = unique_ipc("pub");
    cfg.snapshot_endpoint = unique_ipc("snap");
    cfg.tick_ms = tick_ms;
    cfg.threads = 2;
    cfg.heartbeat_ms = 200;
    cfg.max_frame_bytes = 1 << 20;
    cfg.pub_hwm = pub_hwm;
    if (configure) configure(cfg);
    stop_fd = eventfd(0, EFD_CLOEXEC);
    daemon = std::make_unique<server::Daemon>(ctx, cfg, server::LiveSurface(std::move(grid), iso, opt, brick, missing), log,
                                              metrics);
    thread = std::thread([this] { rc = daemon->run(stop_fd); });
    while (!metrics.ready) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  ~DaemonHarness() { stop(); close(stop_fd); }
  void stop() {
    if (!thread.joinable()) return;
    const std::uint64_t one = 1;
    (void)!write(stop_fd, &one, sizeof one);
    thread.join();
  }
  // Waits until one of `metrics`' counters reaches `value`. The daemon's
  // thread counts an event after sending what shows it (a snapshot's end, a
  // frame's deltas), so a peer can see it before the count does.
  bool wait_count(const std::atomic<std::uint64_t>& counter, std::uint64_t value,
                  std::chrono::milliseconds timeout = std::chrono::seconds(20)) {
    const auto until = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < until) {
      if (counter >= value) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    return false;
  }
  // Waits until `accepted + rejected` frames have been handled and everything
  // they caused is published (Metrics::frames_settled).
  bool wait_handled(std::uint64_t frames, std::chrono::milliseconds timeout = std::chrono::seconds(20)) {
    return wait_count(metrics.frames_settled, frames, timeout);
  }
  std::uint64_t rejected(server::Reject r) const { return metrics.frames_rejected[std::size_t(r)]; }

  zmq::context_t ctx{1};
  server::DaemonConfig cfg;
  server::Metrics metrics;
  std::shared_ptr<spdlog::logger> log;
  std::unique_ptr<server::Daemon> daemon;
  std::thread thread;
  int stop_fd = -1;
  int rc = -1;
};

// A frame of a grid's first 8x8x8 corner whose samples move with seq (for
// a GatewayLink, which sets the gateway id itself).
inline proto::SensorFrame corner_frame(std::uint64_t seq) {
  proto::SensorFrame f;
  f.frame_seq = seq;
  f.box = {{0, 0, 0}, {8, 8, 8}};
  for (int i = 0; i < 512; ++i) f.samples.push_back(float((i % 17) - 8) + 0.05f * float(seq % 40));
  return f;
}

// A dense SensorFrame for `box` with values from `values` (NaN = dropout).
inline std::string dense_frame(const std::string& gateway, std::uint64_t seq, const PointBox& box,
                               const std::vector<float>& values) {
  proto::SensorFrame f;
  f.gateway_id = gateway;
  f.frame_seq = seq;
  f.box = box;
  f.samples = values;
  return proto::encode_frame(f, proto::SampleEncoding::Dense);
}

inline void send_frame(zmq::socket_t& push, const std::string& gateway, const std::string& payload) {
  proto::send(push, proto::frame_topic(gateway), proto::make_header(proto::Kind::Frame, 0, 0), payload);
}

}  // namespace isostream::test
