// daemon.cpp: the event loop (see daemon.hpp).
#include "isostream/server/daemon.hpp"

#include <poll.h>
#include <unistd.h>

#include <chrono>
#include <random>

#include "isostream/server/frame_decoder.hpp"
#include "isostream/wire.hpp"

namespace iso::server {

namespace v1 = wire::v1;
using Clock = std::chrono::steady_clock;

namespace {
std::int64_t steady_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch()).count();
}
std::uint64_t random_epoch() {
  std::random_device rd;
  std::uint64_t e = 0;
  while (e == 0) e = (std::uint64_t(rd()) << 32) ^ rd() ^ wire::now_unix_ns();
  return e;
}
}  // namespace

Daemon::Daemon(zmq::context_t& ctx, DaemonConfig cfg, LiveSurface surface, std::shared_ptr<spdlog::logger> log,
               Metrics& metrics)
    : ctx_(ctx), cfg_(std::move(cfg)), surface_(std::move(surface)), log_(std::move(log)), metrics_(metrics),
      pull_(ctx_, zmq::socket_type::pull), pub_(ctx_, zmq::socket_type::pub), router_(ctx_, zmq::socket_type::router) {
  epoch_ = random_epoch();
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
  router_.set(zmq::sockopt::sndhwm, 100000);
  router_.set(zmq::sockopt::router_mandatory, 1);
  router_.set(zmq::sockopt::maxmsgsize, std::int64_t(1) << 20);
  pull_.bind(cfg_.frames_endpoint);
  pub_.bind(cfg_.publish_endpoint);
  router_.bind(cfg_.snapshot_endpoint);
  log_->info("bound frames={} publish={} snapshot={}", cfg_.frames_endpoint, cfg_.publish_endpoint,
             cfg_.snapshot_endpoint);
}

std::string Daemon::grid_info() const {
  v1::GridInfo gi;
  const Grid& g = surface_.grid();
  for (int a = 0; a < 3; ++a) {
    gi.add_dims(std::uint32_t(g.dims[a]));
    gi.add_spacing(g.spacing[a]);
    gi.add_origin(g.origin[a]);
  }
  gi.set_isovalue(surface_.iso());
  gi.set_estimator(wire::to_wire(surface_.options().method));
  gi.set_brick_size(std::uint32_t(surface_.brick_size()));
  gi.set_epoch(epoch_);
  return gi.SerializeAsString();
}

void Daemon::publish_info() {
  wire::send3(pub_, wire::kInfoTopic, wire::make_header(v1::KIND_GRID_INFO, epoch_, seq_), grid_info());
}

void Daemon::heartbeat() {
  v1::Heartbeat hb;
  hb.set_seq(seq_);
  hb.set_bricks(std::uint32_t(surface_.nonempty_bricks()));
  wire::send3(pub_, wire::kHeartbeatTopic, wire::make_header(v1::KIND_HEARTBEAT, epoch_, seq_),
              hb.SerializeAsString());
  ++metrics_.heartbeats;
}

void Daemon::new_epoch() {
  epoch_ = random_epoch();
  seq_ = 0;
  metrics_.epoch = epoch_;
  metrics_.publish_seq = 0;
  publish_info();
}

void Daemon::handle_frame(const std::vector<zmq::message_t>& parts) {
  auto result = decode_frame(parts, surface_.grid().dims, cfg_.max_frame_bytes);
  auto reject = [&](Reject r, const std::string& detail) {
    ++metrics_.frames_rejected[std::size_t(r)];
    rate_log_.warn(*log_, std::string(reject_name(r)), "frame rejected reason=" + std::string(reject_name(r)) +
                                                          " detail=\"" + detail + "\"");
  };
  if (auto* rej = std::get_if<Rejection>(&result)) return reject(rej->reason, rej->detail);
  DecodedFrame& f = std::get<DecodedFrame>(result);
  const auto key = std::make_pair(f.gateway_id, f.array_id);
  auto it = last_frame_seq_.find(key);
  if (it == last_frame_seq_.end()) {
    if (last_frame_seq_.size() >= cfg_.max_gateways)
      return reject(Reject::Gateways, "more than " + std::to_string(cfg_.max_gateways) + " gateway arrays");
    it = last_frame_seq_.emplace(key, 0).first;
    log_->info("new gateway id={} array={} first_seq={}", f.gateway_id, f.array_id, f.frame_seq);
  } else if (f.frame_seq == it->second) {
    return reject(Reject::Duplicate, "gateway " + f.gateway_id + " frame_seq " + std::to_string(f.frame_seq) + " again");
  } else if (f.frame_seq < it->second) {
    return reject(Reject::Stale, "gateway " + f.gateway_id + " frame_seq " + std::to_string(f.frame_seq) +
                                     " after " + std::to_string(it->second));
  } else if (f.frame_seq > it->second + 1) {
    metrics_.lost_frames += f.frame_seq - it->second - 1;
  }
  it->second = f.frame_seq;
  const std::size_t changed = surface_.write(f.box, f.samples);
  ++metrics_.frames_accepted;
  metrics_.frame_bytes += f.wire_bytes;
  metrics_.samples_received += f.samples.size();
  metrics_.samples_changed += changed;
  if (changed) pending_sent_ns_.push_back(f.sent_unix_ns);
}

void Daemon::apply_control(const std::string& identity, const std::string& payload) {
  v1::Control c;
  v1::ControlReply reply;
  NormalOptions opt = surface_.options();
  float iso = surface_.iso();
  bool ok = c.ParseFromString(payload);
  std::string error = ok ? "" : "Control does not parse";
  if (ok && c.has_isovalue()) {
    if (!std::isfinite(c.isovalue())) { ok = false; error = "isovalue must be finite"; }
    else iso = c.isovalue();
  }
  if (ok && c.estimator() != v1::ESTIMATOR_UNSPECIFIED) {
    auto e = wire::from_wire(c.estimator());
    if (!e) { ok = false; error = "unknown estimator"; }
    else opt.method = *e;
  }
  if (ok) {
    surface_.reset_surface(iso, opt);
    new_epoch();
    ++metrics_.controls_applied;
    log_->info("control applied iso={} normals={} epoch={}", iso, estimator_name(opt.method), epoch_);
  } else {
    ++metrics_.requests_rejected;
  }
  reply.set_ok(ok);
  reply.set_error(error);
  reply.set_epoch(epoch_);
  try {
    router_.send(zmq::buffer(identity), zmq::send_flags::sndmore);
    wire::send3(router_, wire::kControlTopic, wire::make_header(v1::KIND_CONTROL_REPLY, epoch_, seq_),
                reply.SerializeAsString());
  } catch (const zmq::error_t& e) {
    if (e.num() != EHOSTUNREACH) throw;
  }
}

void Daemon::handle_request(std::vector<zmq::message_t>& parts) {
  // ROUTER: [identity][topic][header][payload]
  auto bad = [&](const std::string& why) {
    ++metrics_.requests_rejected;
    rate_log_.warn(*log_, "request", "request rejected: " + why);
  };
  if (parts.size() != 4) return bad("expected 4 parts, got " + std::to_string(parts.size()));
  v1::Header h;
  if (!h.ParseFromArray(parts[2].data(), int(parts[2].size()))) return bad("header does not parse");
  if (h.schema() != wire::kSchema) return bad("unsupported schema");
  const std::string identity = parts[0].to_string();
  if (h.kind() == v1::KIND_SNAPSHOT_REQUEST) {
    v1::SnapshotRequest req;
    if (!req.ParseFromArray(parts[3].data(), int(parts[3].size()))) return bad("SnapshotRequest does not parse");
    SnapshotJob job;
    job.identity = identity;
    job.seq = seq_;
    job.epoch = epoch_;
    for (auto& b : surface_.snapshot())
      if (wire::brick_topic(b.coords[0], b.coords[1], b.coords[2]).starts_with(req.prefix()))
        job.bricks.push_back(std::move(b));
    log_->debug("snapshot requested bricks={} seq={}", job.bricks.size(), job.seq);
    jobs_.push_back(std::move(job));
  } else if (h.kind() == v1::KIND_CONTROL) {
    apply_control(identity, parts[3].to_string());
  } else {
    bad("kind " + std::to_string(int(h.kind())) + " is not a request");
  }
}

bool Daemon::pump_snapshots() {
  while (!jobs_.empty()) {
    SnapshotJob& j = jobs_.front();
    try {
      auto send_part = [&](std::string_view topic, const v1::Header& h, const std::string& payload) {
        if (!router_.send(zmq::buffer(j.identity), zmq::send_flags::sndmore | zmq::send_flags::dontwait))
          return false;
        wire::send3(router_, topic, h, payload);
        return true;
      };
      if (!j.info_sent) {
        if (!send_part(wire::kInfoTopic, wire::make_header(v1::KIND_GRID_INFO, j.epoch, j.seq), grid_info()))
          return false;
        j.info_sent = true;
      }
      const std::string header = wire::make_header(v1::KIND_BRICK, j.epoch, 0).SerializeAsString();
      for (; j.next < j.bricks.size(); ++j.next) {
        const auto& b = j.bricks[j.next];
        if (!router_.send(zmq::buffer(j.identity), zmq::send_flags::sndmore | zmq::send_flags::dontwait))
          return false;
        wire::send3(router_, wire::brick_topic(b.coords[0], b.coords[1], b.coords[2]), header, *b.payload);
      }
      v1::SnapshotEnd end;
      end.set_seq(j.seq);
      end.set_epoch(j.epoch);
      end.set_bricks(std::uint32_t(j.bricks.size()));
      if (!send_part(wire::kSnapshotEndTopic, wire::make_header(v1::KIND_SNAPSHOT_END, j.epoch, j.seq),
                     end.SerializeAsString()))
        return false;
      ++metrics_.snapshots_served;
      log_->info("snapshot served bricks={} seq={}", j.bricks.size(), j.seq);
    } catch (const zmq::error_t& e) {
      if (e.num() != EHOSTUNREACH) throw;
      log_->warn("snapshot client went away");
    }
    jobs_.pop_front();
  }
  return true;
}

void Daemon::publish_dirty() {
  metrics_.dirty_bricks = surface_.dirty_count();
  if (surface_.dirty_count() == 0) return;
  const std::size_t dirty = surface_.dirty_count();
  const auto t0 = Clock::now();
  auto updates = surface_.remesh(cfg_.threads);
  metrics_.remesh_seconds.observe(std::chrono::duration<double>(Clock::now() - t0).count());
  metrics_.bricks_remeshed += dirty;
  for (const auto& u : updates) {
    ++seq_;
    wire::send3(pub_, wire::brick_topic(u.coords[0], u.coords[1], u.coords[2]),
                wire::make_header(v1::KIND_BRICK, epoch_, seq_), *u.payload);
  }
  metrics_.bricks_published += updates.size();
  metrics_.publish_seq = seq_;
  metrics_.bricks = surface_.nonempty_bricks();
  metrics_.vertices = surface_.total_vertices();
  metrics_.triangles = surface_.total_triangles();
  metrics_.dirty_bricks = 0;
  const std::uint64_t now = wire::now_unix_ns();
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

  // Publish pacing: a token bucket holding up to 2 publishes, refilled by one
  // per tick. An isolated frame (or a steady stream at up to one frame per
  // tick) is published as soon as it is applied; a flood is coalesced to one
  // publish per tick. A fixed "publish once per tick" rule would lock onto
  // the phase of a periodic stream and add up to a tick of latency to every
  // frame.
  const double tick_s = cfg_.tick_ms / 1000.0;
  double tokens = 2;
  auto refilled = Clock::now();
  auto refill = [&] {
    const auto now = Clock::now();
    if (tick_s <= 0) tokens = 2;
    else tokens = std::min(2.0, tokens + std::chrono::duration<double>(now - refilled).count() / tick_s);
    refilled = now;
  };
  const auto beat = std::chrono::milliseconds(cfg_.heartbeat_ms);
  auto next_beat = Clock::now() + beat;
  bool intake = true;
  while (true) {
    metrics_.loop_heartbeat_ns = steady_ns();
    const auto now = Clock::now();
    auto wake = next_beat;
    if (surface_.dirty_count()) {
      refill();
      const double wait_s = tokens >= 1 ? 0 : (1 - tokens) * tick_s;
      wake = std::min(wake, now + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(wait_s)));
    }
    const long timeout = std::max<long>(0, std::chrono::duration_cast<std::chrono::milliseconds>(wake - now).count());
    std::vector<zmq::pollitem_t> items = {
        {router_.handle(), 0, short(ZMQ_POLLIN | (jobs_.empty() ? 0 : ZMQ_POLLOUT)), 0},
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
        auto parts = wire::recv_all(pull_, true);
        if (!parts) break;
        handle_frame(*parts);
      }
    }
    for (int n = 0; n < 1000; ++n) {
      auto parts = wire::recv_all(router_, true);
      if (!parts) break;
      handle_request(*parts);
    }
    pump_snapshots();
    if (surface_.dirty_count()) {
      refill();
      if (tokens >= 1) {
        tokens -= 1;
        publish_dirty();
      }
    }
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
