// daemon.cpp: the event loop (see daemon.hpp).
#include "isostream/server/daemon.hpp"

#include <poll.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>

#include "isostream/proto/codec.hpp"
#include "isostream/server/frame_decoder.hpp"
#include "isostream/server/publish_pacer.hpp"

namespace iso::server {

using Clock = std::chrono::steady_clock;
using proto::Kind;

namespace {
std::int64_t steady_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch()).count();
}
}  // namespace

std::uint64_t next_epoch(std::uint64_t previous) { return std::max(proto::now_unix_ns(), previous + 1); }

Daemon::Daemon(zmq::context_t& ctx, DaemonConfig cfg, LiveSurface surface, std::shared_ptr<spdlog::logger> log,
               Metrics& metrics)
    : ctx_(ctx), cfg_(std::move(cfg)), surface_(std::move(surface)), sequencer_(cfg_.sequencer), log_(std::move(log)),
      metrics_(metrics), pull_(ctx_, zmq::socket_type::pull), pub_(ctx_, zmq::socket_type::pub),
      router_(ctx_, zmq::socket_type::router) {
  epoch_ = next_epoch(0);
  metrics_.epoch = epoch_;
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
  publish_info();
}

void Daemon::handle_frame(const proto::Received& msg) {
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
  const auto v = sequencer_.admit(f.gateway_id, f.array_id, f.frame_seq, Clock::now());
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
  r.ok = r.error.empty();
  if (r.ok) {
    surface_.reset_surface(iso, opt);
    new_epoch();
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
  if (h.kind == Kind::SnapshotRequest) {
    proto::SnapshotRequest req;
    try {
      req = proto::decode_snapshot_request(msg.part(3));
    } catch (const proto::DecodeError& e) {
      return reply_error(identity, e.what());
    }
    if (jobs_.size() >= cfg_.max_snapshots) {
      ++metrics_.snapshots_busy;
      return reply_error(identity, "busy: " + std::to_string(jobs_.size()) + " snapshots in progress", 200);
    }
    SnapshotJob job;
    job.identity = identity;
    job.progress = Clock::now();
    job.seq = seq_;
    job.epoch = epoch_;
    job.bricks = cache_.snapshot(req.prefix);
    log_->debug("snapshot requested bricks={} seq={}", job.bricks.size(), job.seq);
    jobs_.push_back(std::move(job));
  } else if (h.kind == Kind::Control) {
    apply_control(identity, msg.part(3));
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
      rate_log_.warn(*log_, "snapshot-dropped",
                     p == Pump::Gone ? "snapshot dropped: the client went away"
                                     : "snapshot dropped: the client took nothing for " +
                                           std::to_string(cfg_.snapshot_stall_ms) + " ms");
    }
    it = jobs_.erase(it);
  }
  return progress;
}

void Daemon::publish_dirty() {
  metrics_.dirty_bricks = surface_.dirty_count();
  if (surface_.dirty_count() == 0) return;
  const std::size_t dirty = surface_.dirty_count();
  const auto t0 = Clock::now();
  auto updates = surface_.remesh(cfg_.threads);
  metrics_.remesh_seconds.observe(std::chrono::duration<double>(Clock::now() - t0).count());
  metrics_.bricks_remeshed += dirty;
  for (auto& u : updates) {
    const BrickCache::Entry e = cache_.apply(std::move(u));
    ++seq_;
    proto::send(pub_, e.topic, proto::make_header(Kind::Brick, epoch_, seq_), *e.payload);
  }
  metrics_.bricks_published += updates.size();
  metrics_.publish_seq = seq_;
  metrics_.bricks = surface_.nonempty_bricks();
  metrics_.vertices = surface_.total_vertices();
  metrics_.triangles = surface_.total_triangles();
  metrics_.held_samples = surface_.held_samples();
  metrics_.estimated_samples = surface_.estimated_samples();
  metrics_.dirty_bricks = 0;
  const std::uint64_t now = proto::now_unix_ns();
  for (std::uint64_t sent : pending_sent_ns_)
    if (sent && sent <= now) metrics_.frame_to_publish_seconds.observe(double(now - sent) * 1e-9);
  pending_sent_ns_.clear();
  if (!updates.empty()) log_->debug("published bricks={} seq={}", updates.size(), seq_);
}

int Daemon::run(int stop_fd) {
  bind();
  publish_info();
  publish_dirty();  // the initial surface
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
    if (surface_.dirty_count()) wake = std::min(wake, now + pacer.wait(now));
    // ROUTER is always "writable", so snapshots are pumped on a timer: at
    // once while they move, every 5 ms while every peer's queue is full.
    if (!jobs_.empty()) wake = std::min(wake, now + (snapshots_moving ? Clock::duration::zero() : std::chrono::milliseconds(5)));
    if (const std::int64_t hold = surface_.next_hold_expiry(); hold >= 0)
      wake = std::min(wake, Clock::time_point(std::chrono::milliseconds(hold)));
    const long timeout = std::max<long>(0, std::chrono::duration_cast<std::chrono::milliseconds>(wake - now).count());
    std::vector<zmq::pollitem_t> items = {
        {router_.handle(), 0, ZMQ_POLLIN, 0},
        {nullptr, stop_fd, ZMQ_POLLIN, 0},
    };
    if (intake) items.push_back({pull_.handle(), 0, ZMQ_POLLIN, 0});
    zmq::poll(items.data(), items.size(), std::chrono::milliseconds(std::min<long>(timeout, 1000)));

    if (items[1].revents & ZMQ_POLLIN) {
      log_->info("stop requested: closing intake and publishing pending bricks");
      intake = false;
      pull_.close();
      publish_dirty();
      heartbeat();
      break;
    }
    if (intake) {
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
    if (surface_.dirty_count() && pacer.try_take(Clock::now())) publish_dirty();
    if (Clock::now() >= next_beat) {
      heartbeat();
      next_beat = Clock::now() + beat;
    }
  }
  pub_.close();
  router_.close();
  log_->info("stopped seq={} frames={}", seq_, metrics_.frames_accepted.load());
  return 0;
}

}  // namespace iso::server
