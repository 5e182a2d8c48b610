// daemon.cpp: the event loop (see daemon.hpp).
#include "isostream/server/daemon.hpp"

#include <poll.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>

#include "isostream/proto/codec.hpp"
#include "isostream/proto/curve.hpp"
#include "isostream/server/frame_decoder.hpp"
#include "isostream/server/publish_pacer.hpp"
#include "isostream/server/sample_blocks.hpp"

namespace isostream::server {

using Clock = std::chrono::steady_clock;
using proto::Kind;

namespace {
std::int64_t steady_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch()).count();
}

// Reachable only from this machine: ipc, inproc, or tcp on a loopback address.
bool loopback_endpoint(const std::string& ep) {
  if (ep.rfind("ipc://", 0) == 0 || ep.rfind("inproc://", 0) == 0) return true;
  if (ep.rfind("tcp://", 0) != 0) return false;
  const std::string host = ep.substr(6, ep.rfind(':') == std::string::npos ? std::string::npos : ep.rfind(':') - 6);
  return host.rfind("127.", 0) == 0 || host == "localhost" || host == "[::1]";
}
}  // namespace

std::uint64_t next_epoch(std::uint64_t previous) { return std::max(proto::now_unix_ns(), previous + 1); }

Daemon::Daemon(zmq::context_t& ctx, DaemonConfig cfg, LiveSurface surface, std::shared_ptr<spdlog::logger> log,
               Metrics& metrics, Durability durability)
    : ctx_(ctx), cfg_(std::move(cfg)), surface_(std::move(surface)), sequencer_(cfg_.sequencer), log_(std::move(log)),
      metrics_(metrics), pull_(ctx_, zmq::socket_type::pull), pub_(ctx_, zmq::socket_type::pub),
      router_(ctx_, zmq::socket_type::router), durable_(std::move(durability)) {
  epoch_ = next_epoch(0);
  if (durable_.restored) {
    // The same epoch and seq: subscribers that were connected need no resync.
    epoch_ = proto::decode_grid_info(durable_.restored->info).epoch;
    seq_ = durable_.restored->seq;
    const auto now = Clock::now();
    for (const auto& [key, rec] : durable_.restored->streams) {
      sequencer_.restore(key.first, key.second, {rec.last_seq, rec.applied}, now);
      acked_[key] = rec;
    }
    info_dirty_ = announce_info_ = false;
  }
  metrics_.epoch = epoch_;
  metrics_.publish_seq = seq_;
  metrics_.gateway_streams = sequencer_.streams();
}

void Daemon::bind() {
  for (zmq::socket_t* s : {&pull_, &pub_, &router_}) {
    s->set(zmq::sockopt::linger, 0);
    s->set(zmq::sockopt::heartbeat_ivl, 1000);
    s->set(zmq::sockopt::heartbeat_timeout, 3000);
    s->set(zmq::sockopt::heartbeat_ttl, 3000);
  }
  // libzmq enforces MAXMSGSIZE per part by disconnecting the peer; our own
  // limit below it rejects and counts instead.
  pull_.set(zmq::sockopt::maxmsgsize, std::int64_t(cfg_.max_frame_bytes) * 2 + 4096);
  pull_.set(zmq::sockopt::rcvhwm, 10000);
  pub_.set(zmq::sockopt::sndhwm, cfg_.pub_hwm);
  // Snapshots stream through the ROUTER with their own generous queue: a tiny
  // PUB queue (which only makes a slow subscriber resync) must not starve them.
  router_.set(zmq::sockopt::sndhwm, cfg_.router_hwm);
  router_.set(zmq::sockopt::router_mandatory, 1);
  router_.set(zmq::sockopt::maxmsgsize, std::int64_t(1) << 20);
  if (cfg_.security.enabled()) {
    // Fail closed: keys, allowlists and the ZAP handler must all be in place
    // before the first socket is bound, or the daemon does not start.
    const proto::CurveKey server = proto::read_certificate(cfg_.security.curve_secret);
    if (server.secret_key.empty())
      throw std::runtime_error("--curve-secret " + cfg_.security.curve_secret +
                               ": a public certificate; the daemon needs its secret one (NAME.key_secret)");
    if (server.secret_exposed)
      log_->warn("--curve-secret {} is readable by group or others: chmod 600 it", cfg_.security.curve_secret);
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
    log_->info("CURVE on: {} keys ({} gateways, {} subscribers, {} operators)", ring->by_key.size(),
               std::count_if(ring->by_key.begin(), ring->by_key.end(), [](const auto& e) { return e.second.roles & kGateway; }),
               std::count_if(ring->by_key.begin(), ring->by_key.end(), [](const auto& e) { return e.second.roles & kSubscriber; }),
               std::count_if(ring->by_key.begin(), ring->by_key.end(), [](const auto& e) { return e.second.roles & kOperator; }));
  }
  auto bind = [](zmq::socket_t& s, const char* flag, const std::string& ep) {
    // libzmq takes tcp ports above 65535 (it wraps them); refuse them here.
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
  };
  bind(pull_, "--frames", cfg_.frames_endpoint);
  bind(pub_, "--publish", cfg_.publish_endpoint);
  bind(router_, "--snapshot", cfg_.snapshot_endpoint);
  log_->info("bound frames={} publish={} snapshot={}", cfg_.frames_endpoint, cfg_.publish_endpoint,
             cfg_.snapshot_endpoint);
}

void Daemon::secure(zmq::socket_t& s, AuthSocket which) {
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

void Daemon::count_handshake_failures() {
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

bool Daemon::insecure_exposure() const {
  if (cfg_.security.enabled()) return false;
  for (const auto& ep : {cfg_.frames_endpoint, cfg_.publish_endpoint, cfg_.snapshot_endpoint})
    if (!loopback_endpoint(ep)) return true;
  return false;
}

unsigned Daemon::peer_roles(const proto::Received& msg) const {
  if (!zap_) return kGateway | kSubscriber | kOperator;
  return zap_->ring()->roles_of(proto::user_id(msg));
}

std::shared_ptr<const KeyRing> Daemon::load_keys() {
  auto ring = std::make_shared<const KeyRing>(load_key_ring(cfg_.security));
  for (const auto& why : ring->skipped) log_->warn("allowlist: skipped {}", why);
  if (ring->skipped_count > ring->skipped.size())
    log_->warn("allowlist: {} more files skipped", ring->skipped_count - ring->skipped.size());
  return ring;
}

void Daemon::reload_keys() {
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

void Daemon::rebind() {
  // libzmq cannot close one peer's connection on a bound socket, but
  // unbinding an endpoint closes every connection it accepted. Peers
  // reconnect within 100 ms and go through ZAP again; frames in flight are
  // resent by their gateways' links, and subscribers resync if they lost a
  // delta.
  for (zmq::socket_t* s : {&pull_, &pub_, &router_}) {
    if (!s->handle()) continue;
    const std::string ep = s->get(zmq::sockopt::last_endpoint);
    s->unbind(ep);
    s->bind(ep);
  }
}

std::string Daemon::grid_info() const {
  proto::GridInfo gi;
  const Grid& g = surface_.grid();
  gi.dims = g.dims;
  gi.spacing = g.spacing;
  gi.origin = g.origin;
  gi.isovalue = surface_.iso();
  gi.estimator = surface_.options().method;
  gi.brick_size = surface_.brick_size();
  gi.epoch = epoch_;
  gi.missing = surface_.missing().policy;
  gi.estimate_radius = surface_.missing().estimate_radius;
  gi.hold_ms = int(surface_.missing().hold_ms);
  return proto::encode_grid_info(gi);
}

void Daemon::publish_info() {
  proto::send(pub_, proto::kInfoTopic, proto::make_header(Kind::GridInfo, epoch_, seq_), grid_info());
}

void Daemon::heartbeat() {
  const proto::Heartbeat hb{seq_, std::uint32_t(surface_.nonempty_bricks())};
  proto::send(pub_, proto::kHeartbeatTopic, proto::make_header(Kind::Heartbeat, epoch_, seq_),
              proto::encode_heartbeat(hb));
  ++metrics_.heartbeats;
}

void Daemon::new_epoch() {
  epoch_ = next_epoch(epoch_);
  seq_ = 0;
  metrics_.epoch = epoch_;
  metrics_.publish_seq = 0;
  info_dirty_ = announce_info_ = true;  // committed, then published, by the next tick
}

void Daemon::handle_frame(const proto::Received& msg) {
  ++frames_handled_;
  std::vector<std::string_view> parts;
  for (std::size_t i = 0; i < msg.parts.size(); ++i) parts.push_back(msg.part(i));
  auto result = decode_frame(parts, msg.parts_seen, surface_.grid().dims, cfg_.max_frame_bytes);
  auto reject = [&](Reject r, const std::string& detail) {
    ++metrics_.frames_rejected[std::size_t(r)];
    rate_log_.warn(*log_, std::string(reject_name(r)), "frame rejected reason=" + std::string(reject_name(r)) +
                                                          " detail=\"" + detail + "\"");
  };
  if (auto* rej = std::get_if<Rejection>(&result)) return reject(rej->reason, rej->detail);
  DecodedFrame& d = std::get<DecodedFrame>(result);
  const proto::SensorFrame& f = d.frame;
  if (zap_) {
    // A gateway writes only under its own name: the certificate it was
    // admitted with (ZAP User-Id) must be its gateway_id.
    const std::string who = proto::user_id(msg);
    if (who != f.gateway_id) {
      ++metrics_.auth_failures[std::size_t(AuthSocket::Frames)][std::size_t(AuthFailure::Identity)];
      return reject(Reject::Identity, "gateway_id \"" + f.gateway_id + "\" sent with the key of \"" + who + "\"");
    }
  }
  const auto v = sequencer_.admit(f.gateway_id, f.array_id, f.frame_seq, Clock::now(), f.in_order);
  if (v.reject && ((v.last > 0 && (*v.reject == Reject::Duplicate || *v.reject == Reject::Stale)) ||
                   *v.reject == Reject::Gap)) {
    // A resend of what was applied, or a frame past a gap: the stream's
    // next ack tells its gateway where it stands (and to resend after a gap).
    const StreamKey key{f.gateway_id, f.array_id};
    if (to_ack_.size() < cfg_.sequencer.max_streams || to_ack_.count(key)) {
      to_ack_.insert(key);
      if (*v.reject == Reject::Gap) gaps_.insert(key);
    }
  }
  if (v.reject) {
    const std::string at = "gateway " + f.gateway_id + " array " + std::to_string(f.array_id) + " frame_seq " +
                           std::to_string(f.frame_seq);
    switch (*v.reject) {
      case Reject::Seq: return reject(*v.reject, at + ": frame_seq counts from 1");
      case Reject::Gateways:
        return reject(*v.reject, "more than " + std::to_string(cfg_.sequencer.max_streams) + " active streams");
      case Reject::SeqJump:
        return reject(*v.reject, at + " jumps more than " + std::to_string(cfg_.sequencer.max_seq_jump) +
                                     " past " + std::to_string(v.last));
      case Reject::Gap:
        if (!v.last) return reject(*v.reject, at + ": no record of this stream, and an in-order stream starts at 1");
        return reject(*v.reject, at + " after " + std::to_string(v.last));
      default: return reject(*v.reject, at + " after " + std::to_string(v.last));
    }
  }
  if (v.new_stream)
    rate_log_.info(*log_, "new-gateway", "new gateway id=" + f.gateway_id + " array=" + std::to_string(f.array_id) +
                                             " first_seq=" + std::to_string(f.frame_seq));
  metrics_.lost_frames += v.lost;
  if (d.out_of_range) {
    metrics_.samples_out_of_range += d.out_of_range;
    rate_log_.warn(*log_, "range", "gateway " + f.gateway_id + ": " + std::to_string(d.out_of_range) +
                                       " samples beyond 1e30 treated as dropouts");
  }
  metrics_.gateway_streams = sequencer_.streams();
  to_ack_.insert(StreamKey{f.gateway_id, f.array_id});
  const std::size_t changed = surface_.write(f.box, f.samples, steady_ns() / 1'000'000);
  ++metrics_.frames_accepted;
  metrics_.frame_bytes += d.wire_bytes;
  metrics_.samples_received += f.samples.size();
  metrics_.samples_changed += changed;
  if (changed) pending_sent_ns_.push_back(d.sent_unix_ns);
}

void Daemon::reply(const std::string& identity, std::string_view topic, Kind kind, const std::string& payload) {
  // Never blocks: a peer that does not read its replies loses them.
  const auto r = proto::send_to(router_, identity, topic, proto::encode_header(proto::make_header(kind, epoch_, seq_)),
                                payload);
  if (r != proto::RouteResult::Sent) {
    ++metrics_.replies_dropped;
    rate_log_.warn(*log_, "reply-dropped", std::string("reply dropped: peer ") +
                                               (r == proto::RouteResult::WouldBlock ? "not reading" : "gone"));
  }
}

void Daemon::reply_error(const std::string& identity, const std::string& why, int retry_after_ms) {
  ++metrics_.requests_rejected;
  rate_log_.warn(*log_, retry_after_ms ? "request-busy" : "request", "request rejected: " + why);
  reply(identity, proto::kErrorTopic, Kind::RequestError, proto::encode_request_error({why, retry_after_ms}));
}

void Daemon::apply_control(const std::string& identity, std::string_view payload) {
  proto::ControlReply r;
  NormalOptions opt = surface_.options();
  float iso = surface_.iso();
  try {
    const proto::Control c = proto::decode_control(payload);
    if (c.isovalue && !std::isfinite(*c.isovalue)) r.error = "isovalue must be finite";
    if (c.isovalue) iso = *c.isovalue;
    if (c.estimator) opt.method = *c.estimator;
  } catch (const proto::DecodeError& e) {
    r.error = e.what();
  }
  if (r.error.empty() && !store_ok_) r.error = "state store unavailable: nothing can change until it recovers";
  r.ok = r.error.empty();
  if (r.ok) {
    surface_.reset_surface(iso, opt, cfg_.threads);
    new_epoch();
    tick();  // the new settings are committed and published before the reply
    ++metrics_.controls_applied;
    log_->info("control applied iso={} normals={} epoch={}", iso, estimator_name(opt.method), epoch_);
  } else {
    ++metrics_.requests_rejected;
  }
  r.epoch = epoch_;
  reply(identity, proto::kControlTopic, Kind::ControlReply, proto::encode_control_reply(r));
}

void Daemon::handle_request(const proto::Received& msg) {
  // ROUTER: [identity][topic][header][payload]
  if (msg.parts.empty()) return;
  const std::string identity(msg.part(0));
  if (msg.parts_seen != 4) return reply_error(identity, "expected 4 parts, got " + std::to_string(msg.parts_seen));
  proto::Header h;
  try {
    h = proto::decode_header(msg.part(2));
  } catch (const proto::DecodeError& e) {
    return reply_error(identity, e.what());
  }
  // With CURVE, what a request may do depends on its key's roles (the
  // socket admits gateways too, for their stream queries).
  const unsigned roles = peer_roles(msg);
  auto refuse = [&](const char* needs) {
    ++metrics_.auth_failures[std::size_t(AuthSocket::Snapshot)][std::size_t(AuthFailure::Role)];
    reply_error(identity, "not allowed: the key " + proto::user_id(msg) + " is not " + needs);
  };
  if (h.kind == Kind::SnapshotRequest && !(roles & (kSubscriber | kOperator))) return refuse("a subscriber's");
  if (h.kind == Kind::Control && !(roles & kOperator)) return refuse("an operator's");
  if (h.kind == Kind::SnapshotRequest) {
    proto::SnapshotRequest req;
    try {
      req = proto::decode_snapshot_request(msg.part(3));
    } catch (const proto::DecodeError& e) {
      return reply_error(identity, e.what());
    }
    const auto now = Clock::now();
    if (const auto s = stalled_.find(identity); s != stalled_.end()) {
      if (now < s->second) {
        ++metrics_.snapshots_busy;
        const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(s->second - now).count();
        return reply_error(identity, "busy: your last snapshot stalled", int(std::max<long long>(200, left)));
      }
      stalled_.erase(s);
    }
    auto mine = std::find_if(jobs_.begin(), jobs_.end(), [&](const SnapshotJob& j) { return j.identity == identity; });
    if (mine == jobs_.end() && jobs_.size() >= cfg_.max_snapshots) {
      ++metrics_.snapshots_busy;
      return reply_error(identity, "busy: " + std::to_string(jobs_.size()) + " snapshots in progress", 200);
    }
    SnapshotJob job;
    job.identity = identity;
    job.progress = now;
    job.seq = seq_;
    job.epoch = epoch_;
    job.bricks = cache_.snapshot(req.prefix);
    log_->debug("snapshot requested bricks={} seq={}", job.bricks.size(), job.seq);
    if (mine != jobs_.end()) {
      // Asked again: its own snapshot starts over, but asking is not taking,
      // so the stall clock keeps running.
      job.progress = mine->progress;
      *mine = std::move(job);
    }
    else {
      jobs_.push_back(std::move(job));
    }
  } else if (h.kind == Kind::Control) {
    apply_control(identity, msg.part(3));
  } else if (h.kind == Kind::StreamQuery) {
    answer_stream_query(identity, msg.part(3));
  } else {
    reply_error(identity, "kind " + std::to_string(std::uint32_t(h.kind)) + " is not a request");
  }
}

Daemon::Pump Daemon::pump_one(SnapshotJob& j) {
  // Up to snapshot_chunk messages, never blocking: a full queue leaves the
  // rest for a later pass (the other snapshots go on meanwhile).
  std::size_t budget = cfg_.snapshot_chunk;
  auto send = [&](std::string_view topic, std::string_view header, std::string_view payload) {
    const auto r = proto::send_to(router_, j.identity, topic, header, payload);
    if (r == proto::RouteResult::Sent) {
      j.progress = Clock::now();
      --budget;
    }
    return r;
  };
  if (!j.info_sent) {
    const auto r = send(proto::kInfoTopic, proto::encode_header(proto::make_header(Kind::GridInfo, j.epoch, j.seq)),
                        grid_info());
    if (r != proto::RouteResult::Sent) return r == proto::RouteResult::Unreachable ? Pump::Gone : Pump::Blocked;
    j.info_sent = true;
  }
  const std::string header = proto::encode_header(proto::make_header(Kind::Brick, j.epoch, 0));
  while (j.next < j.bricks.size()) {
    if (budget == 0) return Pump::Blocked;
    const auto& b = j.bricks[j.next];
    const auto r = send(b.topic, header, *b.payload);
    if (r != proto::RouteResult::Sent) return r == proto::RouteResult::Unreachable ? Pump::Gone : Pump::Blocked;
    ++j.next;
  }
  const proto::SnapshotEnd end{j.seq, j.epoch, std::uint32_t(j.bricks.size())};
  const auto r = send(proto::kSnapshotEndTopic, proto::encode_header(proto::make_header(Kind::SnapshotEnd, j.epoch, j.seq)),
                      proto::encode_snapshot_end(end));
  if (r != proto::RouteResult::Sent) return r == proto::RouteResult::Unreachable ? Pump::Gone : Pump::Blocked;
  return Pump::Done;
}

bool Daemon::pump_snapshots() {
  const auto now = Clock::now();
  bool progress = false;
  for (auto it = jobs_.begin(); it != jobs_.end();) {
    const std::size_t before = it->next;
    const bool had_info = it->info_sent;
    const Pump p = pump_one(*it);
    progress |= it->next != before || it->info_sent != had_info || p == Pump::Done;
    if (p == Pump::Blocked && now - it->progress < std::chrono::milliseconds(cfg_.snapshot_stall_ms)) {
      ++it;
      continue;
    }
    if (p == Pump::Done) {
      ++metrics_.snapshots_served;
      log_->debug("snapshot served bricks={} seq={}", it->bricks.size(), it->seq);
    } else {
      ++metrics_.snapshots_dropped;
      if (p == Pump::Blocked) remember_stalled(it->identity, now);
      rate_log_.warn(*log_, "snapshot-dropped",
                     p == Pump::Gone ? "snapshot dropped: the client went away"
                                     : "snapshot dropped: the client took nothing for " +
                                           std::to_string(cfg_.snapshot_stall_ms) + " ms");
    }
    it = jobs_.erase(it);
  }
  return progress;
}

void Daemon::remember_stalled(const std::string& identity, Clock::time_point now) {
  if (stalled_.size() >= cfg_.max_stalled_peers) {
    std::erase_if(stalled_, [&](const auto& e) { return e.second <= now; });
    if (stalled_.size() >= cfg_.max_stalled_peers)  // all still refused: forget the one due first
      stalled_.erase(std::min_element(stalled_.begin(), stalled_.end(),
                                      [](const auto& a, const auto& b) { return a.second < b.second; }));
  }
  stalled_[identity] = now + std::chrono::milliseconds(cfg_.snapshot_penalty_ms);
}

void Daemon::answer_stream_query(const std::string& identity, std::string_view payload) {
  proto::StreamQuery q;
  try {
    q = proto::decode_stream_query(payload);
  } catch (const proto::DecodeError& e) {
    return reply_error(identity, e.what());
  }
  // What is committed, not what is applied in memory: a gateway that
  // continues from here must not skip frames a crash could still lose.
  const auto it = acked_.find(StreamKey{q.gateway_id, q.array_id});
  proto::Ack a{q.gateway_id, q.array_id, 0, 0, durable_.store != nullptr, false};
  if (it != acked_.end()) {
    a.durable_frame_seq = it->second.last_seq;
    a.frames_applied = it->second.applied;
  }
  reply(identity, proto::kAckPrefix, Kind::Ack, proto::encode_ack(a));
}

bool Daemon::tick_due() const {
  return surface_.dirty_count() || surface_.has_changed_blocks() || !to_ack_.empty() || !unpublished_.empty() ||
         info_dirty_ || !forget_.empty();
}

void Daemon::store_failed(const std::string& why) {
  if (store_ok_) log_->error("state store failed, frames are no longer acknowledged: {}", why);
  else rate_log_.warn(*log_, "store", "state store still failing: " + why);
  store_ok_ = false;
  metrics_.store_ok = false;
  ++metrics_.store_failures;
  store_retry_ = Clock::now() + std::chrono::seconds(1);
}

void Daemon::tick() {
  metrics_.dirty_bricks = surface_.dirty_count();
  if (surface_.dirty_count()) {
    const std::size_t dirty = surface_.dirty_count();
    const auto t0 = Clock::now();
    auto changes = surface_.remesh(cfg_.threads);
    metrics_.remesh_seconds.observe(std::chrono::duration<double>(Clock::now() - t0).count());
    metrics_.bricks_remeshed += dirty;
    for (auto& c : changes) unpublished_.insert_or_assign(c.brick, std::move(c));  // a newer mesh replaces one not yet sent
  }
  for (const auto& key : sequencer_.take_expired()) forget_.push_back(key);
  for (int b : surface_.take_changed_blocks()) unsaved_blocks_.insert(b);
  if (durable_.store) {
    StoreCommit c;
    if (info_dirty_) c.info = grid_info();
    c.seq = seq_ + unpublished_.size();
    c.blocks.reserve(unsaved_blocks_.size());
    for (int b : unsaved_blocks_) c.blocks.emplace_back(std::uint32_t(b), encode_block(surface_, b));
    for (const auto& key : to_ack_) {
      const auto r = sequencer_.record(key.first, key.second);
      if (r.last_seq) c.streams.push_back({key, {r.last_seq, r.applied}});
    }
    c.forget_streams = forget_;
    for (const auto& [b, change] : unpublished_) c.versions.emplace_back(std::uint32_t(b), change.version);
    const auto t0 = Clock::now();
    try {
      durable_.store->commit(c);
    } catch (const StoreError& e) {
      return store_failed(e.what());
    }
    metrics_.store_commit_seconds.observe(std::chrono::duration<double>(Clock::now() - t0).count());
    ++metrics_.store_commits;
    metrics_.store_bytes = durable_.store->bytes();
    if (!store_ok_) log_->info("state store recovered: acknowledging again");
    store_ok_ = true;
    metrics_.store_ok = true;
  }
  unsaved_blocks_.clear();
  info_dirty_ = false;
  for (const auto& key : forget_) acked_.erase(key);
  forget_.clear();

  // Durable now: publish.
  if (announce_info_) {
    publish_info();
    announce_info_ = false;
  }
  for (auto& [b, change] : unpublished_) {
    const BrickCache::Entry e = cache_.apply(std::move(change));
    ++seq_;
    proto::send(pub_, e.topic, proto::make_header(Kind::Brick, epoch_, seq_), *e.payload);
    ++metrics_.bricks_published;
  }
  const std::size_t published = unpublished_.size();
  unpublished_.clear();
  for (const auto& key : to_ack_) {
    const auto r = sequencer_.record(key.first, key.second);
    if (!r.last_seq && !gaps_.count(key)) continue;
    // A gap on a stream with no record is acknowledged as "0": its sender
    // resends from its oldest unacknowledged frame (or re-opens the stream).
    if (r.last_seq) acked_[key] = {r.last_seq, r.applied};
    const proto::Ack a{key.first, key.second, r.last_seq, r.applied, durable_.store != nullptr, gaps_.count(key) > 0};
    proto::send(pub_, proto::ack_topic(key.first), proto::make_header(Kind::Ack, epoch_, seq_), proto::encode_ack(a));
    ++metrics_.acks_published;
  }
  to_ack_.clear();
  gaps_.clear();

  metrics_.publish_seq = seq_;
  surface_gauges();
  metrics_.dirty_bricks = 0;
  metrics_.gateway_streams = sequencer_.streams();
  const std::uint64_t now = proto::now_unix_ns();
  for (std::uint64_t sent : pending_sent_ns_)
    if (sent && sent <= now) metrics_.frame_to_publish_seconds.observe(double(now - sent) * 1e-9);
  pending_sent_ns_.clear();
  if (published) log_->debug("published bricks={} seq={}", published, seq_);
}

void Daemon::surface_gauges() {
  metrics_.bricks = surface_.nonempty_bricks();
  metrics_.vertices = surface_.total_vertices();
  metrics_.triangles = surface_.total_triangles();
  metrics_.held_samples = surface_.held_samples();
  metrics_.estimated_samples = surface_.estimated_samples();
}

void Daemon::restore_published() {
  // The meshes of the stored grid are the meshes that were published (the
  // commit precedes the publish, and a full extraction equals the
  // incremental one); they go into the cache under their stored versions.
  const auto& versions = durable_.restored->versions;
  for (const auto& [b, v] : versions)
    if (b < surface_.brick_total()) surface_.set_brick_version(int(b), v);
  for (auto& c : surface_.remesh(cfg_.threads)) {
    const auto it = versions.find(std::uint32_t(c.brick));
    if (it != versions.end()) c.version = it->second;
    surface_.set_brick_version(c.brick, c.version);
    cache_.apply(std::move(c));
  }
  (void)surface_.take_changed_blocks();  // they are what the store holds
  surface_gauges();
  log_->info("restored from {}: epoch={} seq={} bricks={} streams={}", durable_.store->data_file(), epoch_, seq_,
             cache_.size(), acked_.size());
  durable_.restored.reset();
}

int Daemon::run(int stop_fd, int reload_fd) {
  bind();
  const auto insecure_every = std::chrono::seconds(cfg_.insecure_warning_s);
  const bool insecure = insecure_exposure();  // the endpoints and CURVE are fixed for the run
  auto next_insecure_warning = Clock::now();
  auto warn_if_insecure = [&] {
    if (!insecure || Clock::now() < next_insecure_warning) return;
    log_->warn("CURVE is off and an endpoint is reachable from other machines: anyone who reaches it can write "
               "frames, change settings and read every mesh (see --curve-secret)");
    next_insecure_warning = Clock::now() + insecure_every;
  };
  warn_if_insecure();  // at start, then every insecure_warning_s
  int rc = 0;
  auto intake_from = Clock::now();
  if (durable_.restored) {
    restore_published();
    intake_from += std::chrono::milliseconds(cfg_.restore_grace_ms);
  } else {
    tick();  // the initial surface, committed first when there is a store
  }
  metrics_.ready = true;
  log_->info("ready epoch={} bricks={} triangles={}", epoch_, surface_.nonempty_bricks(), surface_.total_triangles());

  PublishPacer pacer(std::chrono::milliseconds(cfg_.tick_ms), 2, Clock::now());
  const auto beat = std::chrono::milliseconds(cfg_.heartbeat_ms);
  bool snapshots_moving = false;
  auto next_beat = Clock::now() + beat;
  bool intake = true;
  while (true) {
    metrics_.loop_heartbeat_ns = steady_ns();
    const auto now = Clock::now();
    auto wake = next_beat;
    const bool due = tick_due();
    if (due && store_ok_) wake = std::min(wake, now + pacer.wait(now));
    if (due && !store_ok_) wake = std::min(wake, store_retry_);
    if (durable_.store && durable_.store->options().sync == SyncMode::Periodic) wake = std::min(wake, next_sync_);
    // ROUTER is always "writable", so snapshots are pumped on a timer: at
    // once while they move, every 5 ms while every peer's queue is full.
    if (!jobs_.empty()) wake = std::min(wake, now + (snapshots_moving ? Clock::duration::zero() : std::chrono::milliseconds(5)));
    if (const std::int64_t hold = surface_.next_hold_expiry(); hold >= 0)
      wake = std::min(wake, Clock::time_point(std::chrono::milliseconds(hold)));
    if (intake && now < intake_from) wake = std::min(wake, intake_from);
    // Rounded up: a wait of 0.6 ms truncated to 0 would spin the loop on a
    // core until the token is there.
    const long timeout = std::max<long>(0, std::chrono::ceil<std::chrono::milliseconds>(wake - now).count());
    std::vector<zmq::pollitem_t> items = {
        {router_.handle(), 0, ZMQ_POLLIN, 0},
        {nullptr, stop_fd, ZMQ_POLLIN, 0},
        {nullptr, reload_fd, reload_fd >= 0 ? short(ZMQ_POLLIN) : short(0), 0},
    };
    for (auto& m : monitors_) items.push_back({m.handle(), 0, ZMQ_POLLIN, 0});
    // While the store fails, frames wait in the sockets (backpressure on
    // the gateways) rather than being applied without being durable.
    const bool taking = intake && store_ok_ && now >= intake_from;
    if (taking) items.push_back({pull_.handle(), 0, ZMQ_POLLIN, 0});
    zmq::poll(items.data(), items.size(), std::chrono::milliseconds(std::min<long>(timeout, 1000)));

    if (items[1].revents & ZMQ_POLLIN) {
      log_->info("stop requested: closing intake and publishing pending bricks");
      intake = false;
      pull_.close();
      if (tick_due() && store_ok_) tick();
      heartbeat();
      break;
    }
    if (items[2].revents & ZMQ_POLLIN) {
      char drain[128];  // one signalfd_siginfo, or an eventfd's counter
      while (::read(reload_fd, drain, sizeof drain) > 0) {
      }
      reload_keys();
    }
    if (zap_ && zap_->failed()) {
      log_->error("the ZAP handler died: stopping, since without it every peer would be admitted");
      rc = 1;
      break;
    }
    if (!monitors_.empty()) count_handshake_failures();
    warn_if_insecure();
    if (taking) {
      // Drain what is queued, bounded so requests and heartbeats stay timely.
      const auto until = Clock::now() + std::chrono::milliseconds(20);
      for (int n = 0; n < 10000 && Clock::now() < until; ++n) {
        auto msg = proto::receive(pull_, true);
        if (!msg) break;
        handle_frame(*msg);
      }
    }
    for (int n = 0; n < 1000; ++n) {
      auto msg = proto::receive(router_, true);
      if (!msg) break;
      handle_request(*msg);
    }
    snapshots_moving = pump_snapshots();
    if (const std::size_t n = surface_.expire_holds(steady_ns() / 1'000'000)) metrics_.holds_expired += n;
    if (tick_due()) {
      if (store_ok_ ? pacer.try_take(Clock::now()) : Clock::now() >= store_retry_) tick();
    }
    if (durable_.store && durable_.store->options().sync == SyncMode::Periodic && Clock::now() >= next_sync_) {
      next_sync_ = Clock::now() + std::chrono::milliseconds(durable_.sync_interval_ms);
      try {
        durable_.store->sync();
      } catch (const StoreError& e) {
        store_failed(e.what());
      }
    }
    if (Clock::now() >= next_beat) {
      heartbeat();
      next_beat = Clock::now() + beat;
    }
    if (!tick_due()) metrics_.frames_settled = frames_handled_;
  }
  pub_.close();
  router_.close();
  monitors_.clear();
  log_->info("stopped seq={} frames={}", seq_, metrics_.frames_accepted.load());
  return rc;
}

}  // namespace isostream::server
