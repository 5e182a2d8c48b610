// zap_handler.cpp: see zap_handler.hpp.
#include "isostream/server/zap_handler.hpp"

#include <array>
#include <future>
#include <optional>

namespace isostream::server {

namespace {

constexpr const char* kZapEndpoint = "inproc://zeromq.zap.01";

std::string_view view(const zmq::message_t& m) { return {static_cast<const char*>(m.data()), m.size()}; }

std::optional<AuthSocket> socket_of_domain(std::string_view d) {
  for (AuthSocket s : {AuthSocket::Frames, AuthSocket::Publish, AuthSocket::Snapshot})
    if (d == auth_socket_name(s)) return s;
  return std::nullopt;
}

}  // namespace

ZapHandler::ZapHandler(zmq::context_t& ctx, std::shared_ptr<const KeyRing> ring, Metrics& metrics,
                       std::shared_ptr<spdlog::logger> log)
    : ctx_(ctx), metrics_(metrics), log_(std::move(log)), ring_(std::move(ring)) {
  std::promise<void> bound;
  auto ready = bound.get_future();
  thread_ = std::thread([this, &bound] {
    zmq::socket_t rep(ctx_, zmq::socket_type::rep);
    try {
      rep.set(zmq::sockopt::linger, 0);
      rep.bind(kZapEndpoint);
    } catch (const zmq::error_t& e) {
      failed_ = true;
      bound.set_exception(std::make_exception_ptr(
          std::runtime_error(std::string("ZAP handler: cannot bind ") + kZapEndpoint + ": " + e.what())));
      return;
    }
    bound.set_value();
    try {
      serve(rep);
    } catch (const std::exception& e) {
      failed_ = true;
      log_->error("ZAP handler stopped: {}", e.what());
    }
  });
  try {
    ready.get();
  } catch (...) {
    thread_.join();
    throw;
  }
}

ZapHandler::~ZapHandler() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
}

void ZapHandler::set_ring(std::shared_ptr<const KeyRing> ring) {
  std::lock_guard<std::mutex> lock(ring_mutex_);
  ring_ = std::move(ring);
}

std::shared_ptr<const KeyRing> ZapHandler::ring() const {
  std::lock_guard<std::mutex> lock(ring_mutex_);
  return ring_;
}

void ZapHandler::serve(zmq::socket_t& rep) {
  while (!stop_) {
    zmq::pollitem_t item{rep.handle(), 0, ZMQ_POLLIN, 0};
    zmq::poll(&item, 1, std::chrono::milliseconds(100));
    if (!(item.revents & ZMQ_POLLIN)) continue;
    // libzmq's own requests: at most 7 parts for CURVE; read a few more to
    // tell a malformed one, then answer it "500".
    std::vector<zmq::message_t> req;
    do {
      zmq::message_t part;
      if (!rep.recv(part, zmq::recv_flags::none)) break;
      const bool more = part.more();
      if (req.size() < 16) req.push_back(std::move(part));
      if (!more) break;
    } while (true);
    answer(rep, req);
  }
}

void ZapHandler::answer(zmq::socket_t& rep, const std::vector<zmq::message_t>& req) {
  // Request: version, request id, domain, address, routing id, mechanism,
  // credentials (CURVE: the client's 32-byte public key).
  // Reply: version, request id, status code, status text, user id, metadata.
  auto reply = [&](const char* code, const std::string& text, const std::string& user) {
    const std::string request_id = req.size() > 1 ? std::string(view(req[1])) : std::string();
    rep.send(zmq::buffer(std::string_view("1.0")), zmq::send_flags::sndmore);
    rep.send(zmq::buffer(request_id), zmq::send_flags::sndmore);
    rep.send(zmq::buffer(std::string_view(code)), zmq::send_flags::sndmore);
    rep.send(zmq::buffer(text), zmq::send_flags::sndmore);
    rep.send(zmq::buffer(user), zmq::send_flags::sndmore);
    rep.send(zmq::message_t(), zmq::send_flags::none);
  };
  if (req.size() != 7 || view(req[0]) != "1.0") return reply("500", "malformed ZAP request", "");
  const auto sock = socket_of_domain(view(req[2]));
  const std::string address(view(req[3]).substr(0, 64));
  auto refuse = [&](AuthFailure why, const std::string& text) {
    if (sock) ++metrics_.auth_failures[std::size_t(*sock)][std::size_t(why)];
    rate_log_.warn(*log_, std::string("auth-") + auth_failure_name(why),
                   "connection refused socket=" + std::string(sock ? auth_socket_name(*sock) : "?") +
                       " reason=" + auth_failure_name(why) + " peer=" + address + ": " + text);
    reply("400", text, "");
  };
  if (!sock) return reply("400", "unknown ZAP domain", "");
  if (view(req[5]) != "CURVE" || req[6].size() != 32) return refuse(AuthFailure::Handshake, "CURVE required");
  std::array<char, 41> z85{};
  if (!zmq_z85_encode(z85.data(), static_cast<const std::uint8_t*>(req[6].data()), 32))
    return reply("500", "cannot encode key", "");
  const std::shared_ptr<const KeyRing> ring = this->ring();
  const KeyEntry* e = ring->find_key(z85.data());
  if (!e) return refuse(AuthFailure::UnknownKey, "key not in any allowlist");
  if (!(e->roles & roles_admitted(*sock))) return refuse(AuthFailure::Role, e->name + " may not use this socket");
  reply("200", "OK", e->name);
}

}  // namespace isostream::server
