// zap_handler.hpp: the daemon's ZAP handler (ZeroMQ RFC 27). With CURVE on,
// libzmq asks it at every handshake on the daemon's sockets whether the
// client's public key may connect to that socket (the ZAP domain names the
// socket: frames, publish, snapshot); the answer's User-Id is the key's
// name, which every message from that connection then carries.
//
// It runs on its own thread with a REP socket at inproc://zeromq.zap.01 of
// the daemon's context, so a busy event loop never delays a handshake, and
// reads the KeyRing through a shared pointer the event loop swaps on reload.
// libzmq 4.3 admits every peer when no handler is bound (ZAP_ENFORCE_DOMAIN
// is a draft option), so failing closed is ours to do: the constructor
// throws when the endpoint cannot be bound, and failed() tells the event
// loop to stop if the thread ever dies.
#pragma once
#include <zmq.hpp>

#include <atomic>
#include <memory>
#include <mutex>
#include <thread>

#include "isostream/server/key_ring.hpp"
#include "isostream/server/logging.hpp"
#include "isostream/server/metrics.hpp"

namespace isostream::server {

class ZapHandler {
 public:
  ZapHandler(zmq::context_t& ctx, std::shared_ptr<const KeyRing> ring, Metrics& metrics,
             std::shared_ptr<spdlog::logger> log);
  ~ZapHandler();
  ZapHandler(const ZapHandler&) = delete;
  ZapHandler& operator=(const ZapHandler&) = delete;

  void set_ring(std::shared_ptr<const KeyRing> ring);
  std::shared_ptr<const KeyRing> ring() const;
  bool failed() const { return failed_.load(); }

 private:
  void serve(zmq::socket_t& rep);
  void answer(zmq::socket_t& rep, const std::vector<zmq::message_t>& req);

  zmq::context_t& ctx_;
  Metrics& metrics_;
  std::shared_ptr<spdlog::logger> log_;
  RateLimitedLog rate_log_;  // used by the handler thread only
  mutable std::mutex ring_mutex_;
  std::shared_ptr<const KeyRing> ring_;
  std::atomic<bool> stop_{false}, failed_{false};
  std::thread thread_;
};

}  // namespace isostream::server
