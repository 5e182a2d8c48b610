// zmq_transport.hpp: the single daemon's transport (daemon_transport.hpp)
// on ZeroMQ, on DaemonConfig's endpoints, queue sizes and security. Frames arrive on a PULL; deltas, heartbeats, GridInfo and
// acknowledgements leave on a PUB; snapshot, Control and StreamQuery
// requests arrive on a ROUTER and are answered there. With CURVE
// (SecurityOptions::curve_secret set) all three sockets are CURVE servers,
// a ZAP handler admits the keys of the allowlist folders, each by role
// (key_ring.hpp), and socket monitors count the handshakes that never reach
// ZAP. Without CURVE and with an endpoint other machines can reach, it warns
// at start and every insecure_warning_s. Frames are read off the PULL by a
// FrameIntake thread into a queue bounded in bytes (frame_intake.hpp).
#pragma once
#include <zmq.hpp>

#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include "isostream/server/daemon_config.hpp"
#include "isostream/server/daemon_transport.hpp"
#include "isostream/server/frame_intake.hpp"
#include "isostream/server/key_ring.hpp"
#include "isostream/server/logging.hpp"
#include "isostream/server/metrics.hpp"
#include "isostream/server/zap_handler.hpp"

namespace isostream::server {

class ZeroMqTransport final : public DaemonTransport {
 public:
  ZeroMqTransport(zmq::context_t& ctx, const DaemonConfig& cfg, std::shared_ptr<spdlog::logger> log, Metrics& metrics);
  ~ZeroMqTransport() override;

  void open() override;  // throws std::runtime_error naming --frames, --publish, --snapshot or --curve-secret
  WaitResult wait(std::chrono::milliseconds timeout, bool frames, int stop_fd, int reload_fd) override;
  std::size_t take_frames(std::size_t budget, std::chrono::steady_clock::time_point until,
                          const OnMessage& on) override;
  std::size_t take_requests(std::size_t budget, const OnMessage& on) override;
  void publish(std::string_view topic, const proto::Header& h, std::string_view payload) override;
  void acknowledge(const proto::Ack& a, const proto::Header& h) override;
  ReplyResult reply(const std::string& peer, std::string_view topic, std::string_view header,
                    std::string_view payload) override;
  void close_frames() override;
  void close() override;
  void reload_access() override;
  std::string failure() const override;
  // wait() also returns when `fd` becomes readable while frames are wanted
  // (a cluster shard's frames arrive from the bus; -1 = none).
  void also_wait_for(int fd) { frames_fd_ = fd; }
  // The endpoints the PUB and ROUTER sockets are bound to (after open(); a
  // "tcp://*:*" endpoint shows its port here).
  std::string bound_publish() const;
  std::string bound_snapshot() const;

 private:
  void secure(zmq::socket_t& s, AuthSocket which);  // ZAP domain + handshake monitor
  std::shared_ptr<const KeyRing> load_keys();        // the allowlists, what was skipped logged
  void rebind();                                     // closes every connection (unbind + bind each endpoint)
  void count_handshake_failures();                   // drains the monitors' events
  bool insecure_exposure() const;                    // CURVE off on a non-loopback endpoint
  void warn_if_insecure();

  zmq::context_t& ctx_;
  DaemonConfig cfg_;
  std::shared_ptr<spdlog::logger> log_;
  Metrics& metrics_;
  RateLimitedLog rate_log_;
  zmq::socket_t pull_, pub_, router_;
  std::unique_ptr<FrameIntake> intake_;  // reads pull_ on its thread once open()
  std::unique_ptr<ZapHandler> zap_;      // with CURVE: answers the handshakes
  std::vector<zmq::socket_t> monitors_;  // with CURVE: failed handshakes, per socket (AuthSocket order)
  bool insecure_ = false;
  int frames_fd_ = -1;
  std::chrono::steady_clock::time_point next_insecure_warning_{};
};

// DaemonConfig::ingest_queue_bytes, or when 0 the default derived from this
// machine's memory (1/16 of it, 64 MiB to 1 GiB).
std::size_t ingest_queue_bytes(const DaemonConfig& cfg);
// Reachable only from this machine: ipc, inproc, or tcp on a loopback address.
bool loopback_endpoint(const std::string& endpoint);

}  // namespace isostream::server
