// daemon_harness.hpp: runs the real isostreamd event loop on a thread of the
// test process, over ipc:// endpoints unique to the test, and gives the test
// a gateway PUSH socket and helpers to build frames.
#pragma once
#include <sys/eventfd.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <memory>
#include <string>
#include <thread>

#include "isostream/server/daemon.hpp"
#include "isostream/wire.hpp"

namespace iso::test {

inline std::string unique_ipc(const std::string& what) {
  static std::atomic<int> counter{0};
  return "ipc:///tmp/isostream-test-" + std::to_string(::getpid()) + "-" + std::to_string(counter++) + "-" + what;
}

class DaemonHarness {
 public:
  DaemonHarness(Grid grid, float iso, NormalOptions opt, int brick = 8, int tick_ms = 0, int pub_hwm = 100000)
      : log(server::make_json_logger("test-daemon", "off")) {
    cfg.frames_endpoint = unique_ipc("frames");
    cfg.publish_endpoint = unique_ipc("pub");
    cfg.snapshot_endpoint = unique_ipc("snap");
    cfg.tick_ms = tick_ms;
    cfg.threads = 2;
    cfg.heartbeat_ms = 200;
    cfg.max_frame_bytes = 1 << 20;
    cfg.pub_hwm = pub_hwm;
    stop_fd = eventfd(0, EFD_CLOEXEC);
    daemon = std::make_unique<server::Daemon>(ctx, cfg, server::LiveSurface(std::move(grid), iso, opt, brick), log,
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
  // Waits until `accepted + rejected` frames have been handled and published.
  bool wait_handled(std::uint64_t frames, std::chrono::milliseconds timeout = std::chrono::seconds(20)) {
    const auto until = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < until) {
      std::uint64_t n = metrics.frames_accepted;
      for (auto& r : metrics.frames_rejected) n += r;
      if (n >= frames && metrics.dirty_bricks == 0) {
        std::this_thread::sleep_for(std::chrono::milliseconds(30));  // let the publish finish
        return true;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    return false;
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

// A dense SensorFrame for `box` with values from `values` (NaN = dropout).
inline std::string dense_frame(const std::string& gateway, std::uint64_t seq, const server::PointBox& box,
                               const std::vector<float>& values) {
  wire::v1::SensorFrame f;
  f.set_gateway_id(gateway);
  f.set_array_id(0);
  f.set_frame_seq(seq);
  auto* b = f.mutable_box();
  b->set_x0(std::uint32_t(box.lo[0])); b->set_y0(std::uint32_t(box.lo[1])); b->set_z0(std::uint32_t(box.lo[2]));
  b->set_nx(std::uint32_t(box.size[0])); b->set_ny(std::uint32_t(box.size[1])); b->set_nz(std::uint32_t(box.size[2]));
  std::string bits((values.size() + 7) / 8, '\0');
  for (std::size_t i = 0; i < values.size(); ++i)
    if (values[i] == values[i]) bits[i >> 3] = char(bits[i >> 3] | (1 << (i & 7)));
  f.mutable_dense()->set_values_f32le(std::string(reinterpret_cast<const char*>(values.data()), values.size() * 4));
  f.mutable_dense()->set_valid_bits(bits);
  return f.SerializeAsString();
}

inline void send_frame(zmq::socket_t& push, const std::string& gateway, const std::string& payload) {
  wire::send3(push, wire::frame_topic(gateway), wire::make_header(wire::v1::KIND_FRAME, 0, 0), payload);
}

}  // namespace iso::test
