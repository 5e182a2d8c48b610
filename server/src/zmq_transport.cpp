// zmq_transport.cpp: the daemon's ZeroMQ sockets (see zmq_transport.hpp).
#include "isostream/server/zmq_transport.hpp"

#include <unistd.h>

#include <algorithm>

#include "isostream/proto/codec.hpp"
#include "isostream/proto/curve.hpp"
#include "isostream/proto/transport.hpp"

namespace isostream::server {

using Clock = std::chrono::steady_clock;

bool loopback_endpoint(const std::string& ep) {
  if (ep.rfind("ipc://", 0) == 0 || ep.rfind("inproc://", 0) == 0) return true;
  if (ep.rfind("tcp://", 0) != 0) return false;
  const std::string host = ep.substr(6, ep.rfind(':') == std::string::npos ? std::string::npos : ep.rfind(':') - 6);
  return host.rfind("127.", 0) == 0 || host == "localhost" || host == "[::1]";
}

std::size_t ingest_queue_bytes(const DaemonConfig& cfg) {
  if (cfg.ingest_queue_bytes) return cfg.ingest_queue_bytes;
  // Derived from memory: 1/16 of the machine's, between 64 MiB and 1 GiB.
  const long pages = ::sysconf(_SC_PHYS_PAGES), page = ::sysconf(_SC_PAGESIZE);
  const std::size_t ram = pages > 0 && page > 0 ? std::size_t(pages) * std::size_t(page) : std::size_t(4) << 30;
  return std::clamp<std::size_t>(ram / 16, std::size_t(64) << 20, std::size_t(1) << 30);
}

namespace {

// libzmq takes tcp ports above 65535 (it wraps them); they are refused here.
void bind_endpoint(zmq::socket_t& s, const char* flag, const std::string& ep) {
  if (ep.rfind("tcp://", 0) == 0) {
    const auto colon = ep.rfind(':');
    const std::string port = colon == std::string::npos || colon < 6 ? "" : ep.substr(colon + 1);
    const bool digits = !port.empty() && port.size() <= 5 &&
                        std::all_of(port.begin(), port.end(), [](char c) { return c >= '0' && c <= '9'; });
    if (port != "*" && (!digits || std::stoi(port) < 1 || std::stoi(port) > 65535))
      throw std::runtime_error(std::string(flag) + " '" + ep + "': the port must be 1-65535 or *");
  }
  try {
    s.bind(ep);
  } catch (const zmq::error_t& e) {
    throw std::runtime_error(std::string(flag) + " '" + ep + "': " + e.what());
  }
}

// The message's parts from `first` on (a ROUTER's identity is part 0).
InboundMessage view(const proto::Received& m, std::size_t first, bool authenticated) {
  InboundMessage in;
  in.parts.reserve(m.parts.size() - first);
  for (std::size_t i = first; i < m.parts.size(); ++i) in.parts.push_back(m.part(i));
  in.parts_seen = m.parts_seen - first;
  in.authenticated = authenticated;
  if (authenticated) in.user = proto::user_id(m);
  return in;
}

}  // namespace

ZeroMqTransport::ZeroMqTransport(zmq::context_t& ctx, const DaemonConfig& cfg, std::shared_ptr<spdlog::logger> log,
                                 Metrics& metrics)
    : ctx_(ctx), cfg_(cfg), log_(std::move(log)), metrics_(metrics),
      pull_(ctx_, zmq::socket_type::pull), pub_(ctx_, zmq::socket_type::pub), router_(ctx_, zmq::socket_type::router) {}

ZeroMqTransport::~ZeroMqTransport() { close(); }

void ZeroMqTransport::open() {
  for (zmq::socket_t* s : {&pull_, &pub_, &router_}) {
    s->set(zmq::sockopt::linger, 0);
    s->set(zmq::sockopt::heartbeat_ivl, 1000);
    s->set(zmq::sockopt::heartbeat_timeout, 3000);
    s->set(zmq::sockopt::heartbeat_ttl, 3000);
  }
  // libzmq enforces MAXMSGSIZE per part by disconnecting the peer; the
  // frame decoder's own limit below it rejects and counts instead.
  pull_.set(zmq::sockopt::maxmsgsize, std::int64_t(cfg_.max_frame_bytes) * 2 + 4096);
  // Short per-connection pipes: the intake thread keeps them drained into
  // its byte-bounded queue.
  const FrameIntakeLimits il{ingest_queue_bytes(cfg_), cfg_.ingest_queue_messages};
  pull_.set(zmq::sockopt::rcvhwm, frame_pipe_messages(il, cfg_.max_frame_bytes * 2 + 4096));
  intake_ = std::make_unique<FrameIntake>(pull_, il, metrics_);
  pub_.set(zmq::sockopt::sndhwm, cfg_.pub_hwm);
  // Snapshots stream through the ROUTER with their own generous queue: a tiny
  // PUB queue (which only makes a slow subscriber resync) must not starve them.
  router_.set(zmq::sockopt::sndhwm, cfg_.router_hwm);
  router_.set(zmq::sockopt::router_mandatory, 1);
  router_.set(zmq::sockopt::maxmsgsize, std::int64_t(1) << 20);
  const SecurityOptions& sec = cfg_.security;
  if (sec.enabled()) {
    // Fail closed: keys, allowlists and the ZAP handler must all be in place
    // before the first socket is bound, or the daemon does not start.
    const proto::CurveKey server = proto::read_certificate(sec.curve_secret);
    if (server.secret_key.empty())
      throw std::runtime_error("--curve-secret " + sec.curve_secret +
                               ": a public certificate; the daemon needs its secret one (NAME.key_secret)");
    if (server.secret_exposed) log_->warn("--curve-secret {} is readable by group or others: chmod 600 it", sec.curve_secret);
    auto ring = load_keys();
    if (ring->by_key.empty()) log_->warn("CURVE is on but the allowlists hold no key: every peer will be refused");
    zap_ = std::make_unique<ZapHandler>(ctx_, ring, metrics_, log_);
    for (zmq::socket_t* s : {&pull_, &pub_, &router_}) {
      s->set(zmq::sockopt::curve_server, 1);
      s->set(zmq::sockopt::curve_secretkey, server.secret_key);
    }
    secure(pull_, AuthSocket::Frames);
    secure(pub_, AuthSocket::Publish);
    secure(router_, AuthSocket::Snapshot);
    auto count = [&](unsigned role) {
      return std::count_if(ring->by_key.begin(), ring->by_key.end(), [&](const auto& e) { return e.second.roles & role; });
    };
    log_->info("CURVE on: {} keys ({} gateways, {} subscribers, {} operators)", ring->by_key.size(), count(kGateway),
               count(kSubscriber), count(kOperator));
  }
  bind_endpoint(pull_, "--frames", cfg_.frames_endpoint);
  intake_->start();
  bind_endpoint(pub_, "--publish", cfg_.publish_endpoint);
  bind_endpoint(router_, "--snapshot", cfg_.snapshot_endpoint);
  log_->info("bound frames={} publish={} snapshot={}", cfg_.frames_endpoint, cfg_.publish_endpoint, cfg_.snapshot_endpoint);
  insecure_ = insecure_exposure();  // the endpoints and CURVE are fixed for the run
  next_insecure_warning_ = Clock::now();
  warn_if_insecure();
}

void ZeroMqTransport::secure(zmq::socket_t& s, AuthSocket which) {
  s.set(zmq::sockopt::zap_domain, std::string(auth_socket_name(which)));
  // Handshakes that never reach ZAP (a client without CURVE, one with the
  // wrong server key, garbage) are seen only by a socket monitor.
  const std::string ep = "inproc://isostream-monitor-" + std::string(auth_socket_name(which)) + "-" +
                         std::to_string(reinterpret_cast<std::uintptr_t>(this));
  if (zmq_socket_monitor(s.handle(), ep.c_str(), ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL | ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL) != 0)
    throw std::runtime_error("cannot monitor the " + std::string(auth_socket_name(which)) + " socket");
  zmq::socket_t m(ctx_, zmq::socket_type::pair);
  m.set(zmq::sockopt::linger, 0);
  m.set(zmq::sockopt::rcvhwm, 1000);  // a flood of bad handshakes: libzmq drops monitor events past this
  m.connect(ep);
  monitors_.push_back(std::move(m));
}

void ZeroMqTransport::count_handshake_failures() {
  for (std::size_t i = 0; i < monitors_.size(); ++i) {
    // Monitor events: [u16 event][u32 value] then the endpoint.
    while (auto ev = proto::receive(monitors_[i], true)) {
      ++metrics_.auth_failures[i][std::size_t(AuthFailure::Handshake)];
      rate_log_.warn(*log_, "auth-handshake", std::string("connection refused socket=") +
                                                  auth_socket_name(AuthSocket(i)) +
                                                  " reason=handshake (no CURVE, wrong server key, or a broken handshake)");
    }
  }
}

bool ZeroMqTransport::insecure_exposure() const {
  if (cfg_.security.enabled()) return false;
  for (const auto& ep : {cfg_.frames_endpoint, cfg_.publish_endpoint, cfg_.snapshot_endpoint})
    if (!loopback_endpoint(ep)) return true;
  return false;
}

void ZeroMqTransport::warn_if_insecure() {
  if (!insecure_ || Clock::now() < next_insecure_warning_) return;
  log_->warn("CURVE is off and an endpoint is reachable from other machines: anyone who reaches it can write "
             "frames, change settings and read every mesh (see --curve-secret)");
  next_insecure_warning_ = Clock::now() + std::chrono::seconds(cfg_.insecure_warning_s);
}

std::shared_ptr<const KeyRing> ZeroMqTransport::load_keys() {
  auto ring = std::make_shared<const KeyRing>(load_key_ring(cfg_.security));
  for (const auto& why : ring->skipped) log_->warn("allowlist: skipped {}", why);
  if (ring->skipped_count > ring->skipped.size())
    log_->warn("allowlist: {} more files skipped", ring->skipped_count - ring->skipped.size());
  return ring;
}

void ZeroMqTransport::reload_access() {
  if (!zap_) {
    log_->info("SIGHUP: CURVE is off, no allowlists to reload");
    return;
  }
  std::shared_ptr<const KeyRing> after;
  try {
    after = load_keys();
  } catch (const std::exception& e) {
    log_->error("allowlist reload refused, the previous allowlists stay: {}", e.what());
    return;
  }
  const std::shared_ptr<const KeyRing> before = zap_->ring();
  zap_->set_ring(after);
  ++metrics_.key_reloads;
  const bool revoked = lost_any(*before, *after);
  log_->info("allowlists reloaded: {} keys{}", after->by_key.size(),
             revoked ? "; a key lost access, so every connection is closed and admitted anew" : "");
  if (revoked) rebind();
}

void ZeroMqTransport::rebind() {
  // libzmq cannot close one peer's connection on a bound socket, but
  // unbinding an endpoint closes every connection it accepted. Peers
  // reconnect within 100 ms and go through ZAP again; frames in flight are
  // resent by their gateways' links, and subscribers resync if they lost a
  // delta.
  if (intake_) intake_->stop();  // the PULL is the loop's while it is rebound
  for (zmq::socket_t* s : {&pull_, &pub_, &router_}) {
    if (!s->handle()) continue;
    const std::string ep = s->get(zmq::sockopt::last_endpoint);
    s->unbind(ep);
    s->bind(ep);
  }
  if (intake_ && pull_.handle()) intake_->start();
}

WaitResult ZeroMqTransport::wait(std::chrono::milliseconds timeout, bool frames, int stop_fd, int reload_fd) {
  std::vector<zmq::pollitem_t> items = {
      {router_.handle(), 0, ZMQ_POLLIN, 0},
      {nullptr, stop_fd, stop_fd >= 0 ? short(ZMQ_POLLIN) : short(0), 0},
      {nullptr, reload_fd, reload_fd >= 0 ? short(ZMQ_POLLIN) : short(0), 0},
  };
  for (auto& m : monitors_) items.push_back({m.handle(), 0, ZMQ_POLLIN, 0});
  if (frames && intake_) items.push_back({nullptr, intake_->fd(), ZMQ_POLLIN, 0});
  if (frames && frames_fd_ >= 0) items.push_back({nullptr, frames_fd_, ZMQ_POLLIN, 0});
  zmq::poll(items.data(), items.size(), timeout);
  WaitResult r;
  r.stop = items[1].revents & ZMQ_POLLIN;
  if (items[2].revents & ZMQ_POLLIN) {
    char drain[128];  // one signalfd_siginfo, or an eventfd's counter
    while (::read(reload_fd, drain, sizeof drain) > 0) {
    }
    r.reload = true;
  }
  if (!monitors_.empty()) count_handshake_failures();
  warn_if_insecure();
  return r;
}

std::size_t ZeroMqTransport::take_frames(std::size_t budget, Clock::time_point until, const OnMessage& on) {
  std::size_t n = 0;
  for (; n < budget && Clock::now() < until && intake_; ++n) {
    auto msg = intake_->take();
    if (!msg) break;
    InboundMessage in = view(*msg, 0, zap_ != nullptr);
    in.roles = roles_admitted(AuthSocket::Frames);  // ZAP admits nothing else on this socket
    on(in);
  }
  return n;
}

std::size_t ZeroMqTransport::take_requests(std::size_t budget, const OnMessage& on) {
  std::size_t n = 0;
  for (; n < budget; ++n) {
    auto msg = proto::receive(router_, true);
    if (!msg) break;
    if (msg->parts.empty()) continue;
    // ROUTER: [identity][topic][header][payload]; the identity is the peer,
    // the rest is the message.
    InboundMessage in = view(*msg, 1, zap_ != nullptr);
    in.peer = std::string(msg->part(0));
    in.roles = zap_ ? zap_->ring()->roles_of(in.user) : unsigned(kGateway | kSubscriber | kOperator);
    on(in);
  }
  return n;
}

void ZeroMqTransport::publish(std::string_view topic, const proto::Header& h, std::string_view payload) {
  proto::send(pub_, topic, h, payload);
}

void ZeroMqTransport::acknowledge(const proto::Ack& a, const proto::Header& h) {
  proto::send(pub_, proto::ack_topic(a.gateway_id), h, proto::encode_ack(a));
}

ReplyResult ZeroMqTransport::reply(const std::string& peer, std::string_view topic, std::string_view header,
                                   std::string_view payload) {
  switch (proto::send_to(router_, peer, topic, header, payload)) {
    case proto::RouteResult::Sent: return ReplyResult::Sent;
    case proto::RouteResult::WouldBlock: return ReplyResult::WouldBlock;
    case proto::RouteResult::Unreachable: break;
  }
  return ReplyResult::Gone;
}

std::string ZeroMqTransport::bound_publish() const { return pub_.get(zmq::sockopt::last_endpoint); }
std::string ZeroMqTransport::bound_snapshot() const { return router_.get(zmq::sockopt::last_endpoint); }

void ZeroMqTransport::close_frames() {
  if (intake_) intake_->stop();
  intake_.reset();  // frames read and not taken were never acknowledged: their gateways resend them
  if (pull_.handle()) pull_.close();
}

void ZeroMqTransport::close() {
  close_frames();
  if (pub_.handle()) pub_.close();
  if (router_.handle()) router_.close();
  monitors_.clear();
}

std::string ZeroMqTransport::failure() const {
  if (zap_ && zap_->failed()) return "the ZAP handler died (without it every peer would be admitted)";
  return {};
}

}  // namespace isostream::server
