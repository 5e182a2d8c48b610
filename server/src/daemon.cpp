// daemon.cpp: the event loop (see daemon.hpp).
#include "isostream/server/daemon.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "isostream/proto/codec.hpp"
#include "isostream/proto/transport.hpp"
#include "isostream/server/publish_pacer.hpp"
#include "isostream/server/sample_blocks.hpp"
#include "isostream/server/zmq_transport.hpp"

namespace isostream::server {

using Clock = std::chrono::steady_clock;
using proto::Kind;

namespace {
std::int64_t steady_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch()).count();
}

SnapshotLimits snapshot_limits(const DaemonConfig& cfg) {
  return {cfg.max_snapshots, cfg.snapshot_chunk, cfg.snapshot_stall_ms, cfg.snapshot_penalty_ms, cfg.max_stalled_peers};
}
}  // namespace

std::uint64_t next_epoch(std::uint64_t previous) { return std::max(proto::now_unix_ns(), previous + 1); }

Daemon::Daemon(zmq::context_t& ctx, DaemonConfig cfg, LiveSurface surface, std::shared_ptr<spdlog::logger> log,
               Metrics& metrics, Durability durability)
    : Daemon(std::make_unique<ZeroMqTransport>(ctx, cfg, log, metrics), cfg, std::move(surface), log, metrics, std::move(durability)) {}

Daemon::Daemon(std::unique_ptr<DaemonTransport> transport, DaemonConfig cfg, LiveSurface surface,
               std::shared_ptr<spdlog::logger> log, Metrics& metrics, Durability durability)
    : transport_(std::move(transport)), cfg_(std::move(cfg)), surface_(std::move(surface)), log_(std::move(log)),
      metrics_(metrics), admission_(cfg_.sequencer, cfg_.max_frame_bytes, metrics_, log_),
      acks_(cfg_.sequencer.max_streams), snapshots_(snapshot_limits(cfg_), metrics_, log_),
      store_(std::move(durability), metrics_, log_) {
  epoch_ = next_epoch(0);
  if (auto& restored = store_.restored()) {
    // The same epoch and seq: subscribers that were connected need no resync.
    epoch_ = proto::decode_grid_info(restored->info).epoch;
    seq_ = restored->seq;
    bus_seq_ = bus_committed_ = restored->bus_seq;
    const auto now = Clock::now();
    for (const auto& [key, rec] : restored->streams) {
      admission_.sequencer().restore(key.first, key.second, {rec.last_seq, rec.applied}, now);
      acks_.restore(key, rec);
    }
    info_dirty_ = announce_info_ = false;
  }
  metrics_.epoch = epoch_;
  metrics_.publish_seq = seq_;
  metrics_.gateway_streams = admission_.sequencer().streams();
}

std::string Daemon::grid_info() const {
  proto::GridInfo gi;
  const Grid& g = surface_.grid();
  gi.dims = cfg_.window ? cfg_.window->whole_dims : g.dims;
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

void Daemon::heartbeat() {
  const proto::Heartbeat hb{seq_, std::uint32_t(surface_.nonempty_bricks())};
  transport_->publish(proto::kHeartbeatTopic, proto::make_header(Kind::Heartbeat, epoch_, seq_),
                      proto::encode_heartbeat(hb));
  ++metrics_.heartbeats;
}

void Daemon::new_epoch(std::optional<std::uint64_t> exact) {
  epoch_ = exact ? *exact : next_epoch(epoch_);
  seq_ = 0;
  metrics_.epoch = epoch_;
  metrics_.publish_seq = 0;
  info_dirty_ = announce_info_ = true;  // committed, then published, by the next tick
}

void Daemon::handle_frame(const InboundMessage& msg) {
  ++frames_handled_;
  if (msg.bus_seq) bus_seq_ = std::max(bus_seq_, msg.bus_seq);
  const Index3& dims = cfg_.window ? cfg_.window->whole_dims : surface_.grid().dims;
  auto admitted = admission_.admit(msg, dims, acks_, Clock::now());
  if (!admitted) return;
  const proto::SensorFrame& f = admitted->frame;
  const std::int64_t now_ms = steady_ns() / 1'000'000;
  const std::size_t changed = cfg_.window ? write_window(surface_, *cfg_.window, f.box, f.samples, now_ms)
                                          : surface_.write(f.box, f.samples, now_ms);
  ++metrics_.frames_accepted;
  metrics_.frame_bytes += admitted->wire_bytes;
  metrics_.samples_received += f.samples.size();
  metrics_.samples_changed += changed;
  if (changed) pending_sent_ns_.push_back(admitted->sent_unix_ns);
}

void Daemon::reply(const std::string& peer, std::string_view topic, Kind kind, const std::string& payload) {
  // Never blocks: a peer that does not read its replies loses them.
  const ReplyResult r =
      transport_->reply(peer, topic, proto::encode_header(proto::make_header(kind, epoch_, seq_)), payload);
  if (r != ReplyResult::Sent) {
    ++metrics_.replies_dropped;
    rate_log_.warn(*log_, "reply-dropped", std::string("reply dropped: peer ") +
                                               (r == ReplyResult::WouldBlock ? "not reading" : "gone"));
  }
}

void Daemon::reply_error(const std::string& peer, const std::string& why, int retry_after_ms) {
  ++metrics_.requests_rejected;
  rate_log_.warn(*log_, retry_after_ms ? "request-busy" : "request", "request rejected: " + why);
  reply(peer, proto::kErrorTopic, Kind::RequestError, proto::encode_request_error({why, retry_after_ms}));
}

void Daemon::apply_control(const std::string& peer, std::string_view payload) {
  proto::ControlReply r;
  NormalOptions opt = surface_.options();
  float isovalue = surface_.iso();
  std::optional<std::uint64_t> epoch;
  try {
    const proto::Control c = proto::decode_control(payload);
    if (c.isovalue && !std::isfinite(*c.isovalue)) r.error = "isovalue must be finite";
    if (c.isovalue) isovalue = *c.isovalue;
    if (c.estimator) opt.method = *c.estimator;
    if (c.epoch && *c.epoch <= epoch_)
      r.error = "epoch " + std::to_string(*c.epoch) + " is not newer than the daemon's " + std::to_string(epoch_);
    epoch = c.epoch;
  } catch (const proto::DecodeError& e) {
    r.error = e.what();
  }
  if (r.error.empty() && !store_.ok()) r.error = "state store unavailable: nothing can change until it recovers";
  r.ok = r.error.empty();
  if (r.ok) {
    surface_.reset_surface(isovalue, opt, cfg_.threads);
    new_epoch(epoch);
    tick();  // the new settings are committed and published before the reply
    ++metrics_.controls_applied;
    log_->info("control applied iso={} normals={} epoch={}", isovalue, estimator_name(opt.method), epoch_);
  } else {
    ++metrics_.requests_rejected;
  }
  r.epoch = epoch_;
  reply(peer, proto::kControlTopic, Kind::ControlReply, proto::encode_control_reply(r));
}

void Daemon::answer_stream_query(const std::string& peer, std::string_view payload) {
  proto::StreamQuery q;
  try {
    q = proto::decode_stream_query(payload);
  } catch (const proto::DecodeError& e) {
    return reply_error(peer, e.what());
  }
  reply(peer, proto::kAckPrefix, Kind::Ack, proto::encode_ack(acks_.query(q.gateway_id, q.array_id, store_.enabled())));
}

void Daemon::handle_request(const InboundMessage& msg) {
  // [topic][header][payload], from msg.peer
  const std::string& peer = msg.peer;
  if (msg.parts_seen != 3) return reply_error(peer, "expected 4 parts, got " + std::to_string(msg.parts_seen + 1));
  proto::Header h;
  try {
    h = proto::decode_header(msg.parts[1]);
  } catch (const proto::DecodeError& e) {
    return reply_error(peer, e.what());
  }
  // What a request may do depends on its sender's roles (the snapshot
  // socket admits gateways too, for their stream queries).
  auto refuse = [&](const char* needs) {
    ++metrics_.auth_failures[std::size_t(AuthSocket::Snapshot)][std::size_t(AuthFailure::Role)];
    reply_error(peer, "not allowed: the key " + msg.user + " is not " + needs);
  };
  if (h.kind == Kind::SnapshotRequest && !(msg.roles & (kSubscriber | kOperator))) return refuse("a subscriber's");
  if (h.kind == Kind::Control && !(msg.roles & kOperator)) return refuse("an operator's");
  if (h.kind == Kind::SnapshotRequest) {
    proto::SnapshotRequest req;
    try {
      req = proto::decode_snapshot_request(msg.parts[2]);
    } catch (const proto::DecodeError& e) {
      return reply_error(peer, e.what());
    }
    if (auto no = snapshots_.open(peer, req.prefix, cache_, epoch_, seq_, Clock::now()))
      return reply_error(peer, no->why, no->retry_after_ms);
  } else if (h.kind == Kind::Control) {
    apply_control(peer, msg.parts[2]);
  } else if (h.kind == Kind::StreamQuery) {
    answer_stream_query(peer, msg.parts[2]);
  } else {
    reply_error(peer, "kind " + std::to_string(std::uint32_t(h.kind)) + " is not a request");
  }
}

bool Daemon::tick_due() const {
  return surface_.dirty_count() || surface_.has_changed_blocks() || acks_.due() || !unpublished_.empty() ||
         info_dirty_ || bus_seq_ != bus_committed_;
}

// 1. The dirty bricks, re-extracted; a newer mesh replaces one not yet sent.
void Daemon::remesh_dirty() {
  metrics_.dirty_bricks = surface_.dirty_count();
  if (!surface_.dirty_count()) return;
  const std::size_t dirty = surface_.dirty_count();
  const auto t0 = Clock::now();
  auto changes = surface_.remesh(cfg_.threads);
  metrics_.remesh_seconds.observe(std::chrono::duration<double>(Clock::now() - t0).count());
  metrics_.bricks_remeshed += dirty;
  for (auto& c : changes) unpublished_.insert_or_assign(c.brick, std::move(c));
}

// 2. Everything the tick will publish or acknowledge, in one transaction:
// settings (new epoch), changed sample blocks, stream records, forgotten
// streams, brick versions. False when the store failed (nothing is lost:
// the next try commits it all).
bool Daemon::commit() {
  for (const auto& key : admission_.sequencer().take_expired()) acks_.forget(key);
  for (int b : surface_.take_changed_blocks()) unsaved_blocks_.insert(b);
  if (store_.enabled()) {
    StoreCommit c;
    if (info_dirty_) c.info = grid_info();
    c.seq = seq_ + unpublished_.size();
    c.bus_seq = bus_seq_;
    c.blocks.reserve(unsaved_blocks_.size());
    for (int b : unsaved_blocks_) c.blocks.emplace_back(std::uint32_t(b), encode_block(surface_, b));
    c.streams = acks_.records(admission_.sequencer());
    c.forget_streams = acks_.forgotten();
    for (const auto& [b, change] : unpublished_) c.versions.emplace_back(std::uint32_t(b), change.version);
    if (!store_.commit(c)) return false;
  }
  unsaved_blocks_.clear();
  info_dirty_ = false;
  return true;
}

// 3. Durable now: GridInfo of a new epoch, then each changed brick with the next seq.
void Daemon::publish_changes() {
  if (announce_info_) {
    transport_->publish(proto::kInfoTopic, proto::make_header(Kind::GridInfo, epoch_, seq_), grid_info());
    announce_info_ = false;
  }
  for (auto& [b, change] : unpublished_) {
    if (cfg_.window) to_whole(*cfg_.window, surface_, change);
    const BrickCache::Entry e = cache_.apply(std::move(change));
    ++seq_;
    transport_->publish(e.topic, proto::make_header(Kind::Brick, epoch_, seq_), *e.payload);
    ++metrics_.bricks_published;
  }
  if (!unpublished_.empty()) log_->debug("published bricks={} seq={}", unpublished_.size(), seq_);
  unpublished_.clear();
  metrics_.publish_seq = seq_;
}

// 4. Each marked stream learns what is committed of it.
void Daemon::acknowledge_streams() {
  for (const proto::Ack& a : acks_.settle(admission_.sequencer(), store_.enabled())) {
    transport_->acknowledge(a, proto::make_header(Kind::Ack, epoch_, seq_));
    ++metrics_.acks_published;
  }
}

// Frame to publish latency of the frames this tick published. A send time
// far from our clock (a sender's clock that is wrong, or a forged stamp)
// would poison the histogram's sum: counted, not observed. A stamp a little
// ahead (clocks a few ms apart) is a latency of 0. 0 = not stamped.
void Daemon::observe_latency() {
  constexpr std::uint64_t kPast = 600'000'000'000ull, kFuture = 5'000'000'000ull;
  const std::uint64_t now = proto::now_unix_ns();
  for (std::uint64_t sent : pending_sent_ns_) {
    if (sent == 0) continue;
    if (sent > now + kFuture) ++metrics_.stamps_in_future;
    else if (sent + kPast < now) ++metrics_.stamps_in_past;
    else metrics_.frame_to_publish_seconds.observe(sent >= now ? 0.0 : double(now - sent) * 1e-9);
  }
  pending_sent_ns_.clear();
}

void Daemon::tick() {
  remesh_dirty();
  if (!commit()) return;
  transport_->committed(bus_seq_);
  bus_committed_ = bus_seq_;
  publish_changes();
  acknowledge_streams();
  surface_gauges();
  metrics_.dirty_bricks = 0;
  metrics_.gateway_streams = admission_.sequencer().streams();
  observe_latency();
}

void Daemon::surface_gauges() {
  metrics_.bricks = surface_.nonempty_bricks();
  metrics_.vertices = surface_.total_vertices();
  metrics_.triangles = surface_.total_triangles();
  metrics_.held_samples = surface_.held_samples();
  metrics_.estimated_samples = surface_.estimated_samples();
  metrics_.history_samples = surface_.history_samples();
}

void Daemon::restore_published() {
  // The meshes of the stored grid are the meshes that were published (the
  // commit precedes the publish, and a full extraction equals the
  // incremental one); they go into the cache under their stored versions.
  const auto& versions = store_.restored()->versions;
  for (const auto& [b, v] : versions)
    if (b < surface_.brick_total()) surface_.set_brick_version(int(b), v);
  for (auto& c : surface_.remesh(cfg_.threads)) {
    const auto it = versions.find(std::uint32_t(c.brick));
    if (it != versions.end()) c.version = it->second;
    surface_.set_brick_version(c.brick, c.version);
    if (cfg_.window) to_whole(*cfg_.window, surface_, c);
    cache_.apply(std::move(c));
  }
  (void)surface_.take_changed_blocks();  // they are what the store holds
  surface_gauges();
  log_->info("restored from {}: epoch={} seq={} bricks={} streams={}", store_.store().data_file(), epoch_, seq_,
             cache_.size(), acks_.committed_streams());
  store_.restored().reset();
}

int Daemon::run(int stop_fd, int reload_fd) {
  transport_->open();
  int rc = 0;
  auto intake_from = Clock::now();
  if (store_.restored()) {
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
  while (true) {
    metrics_.loop_heartbeat_ns = steady_ns();
    const auto now = Clock::now();
    auto wake = next_beat;
    const bool due = tick_due();
    if (due && store_.ok()) wake = std::min(wake, now + pacer.wait(now));
    if (due && !store_.ok()) wake = std::min(wake, store_.retry_at());
    wake = std::min(wake, store_.next_sync());
    // Replies never block, so snapshots are pumped on a timer: at once while
    // they move, every 5 ms while every peer's queue is full.
    if (snapshots_.busy())
      wake = std::min(wake, now + (snapshots_moving ? Clock::duration::zero() : std::chrono::milliseconds(5)));
    if (const std::int64_t hold = surface_.next_hold_expiry(); hold >= 0)
      wake = std::min(wake, Clock::time_point(std::chrono::milliseconds(hold)));
    if (now < intake_from) wake = std::min(wake, intake_from);
    // Rounded up: a wait of 0.6 ms truncated to 0 would spin the loop on a
    // core until the token is there.
    const long timeout = std::max<long>(0, std::chrono::ceil<std::chrono::milliseconds>(wake - now).count());
    // While the store fails, frames wait in the transport (backpressure on
    // the gateways) rather than being applied without being durable.
    const bool taking = store_.ok() && now >= intake_from;
    const WaitResult w =
        transport_->wait(std::chrono::milliseconds(std::min<long>(timeout, 1000)), taking, stop_fd, reload_fd);

    if (w.stop) {
      log_->info("stop requested: closing intake and publishing pending bricks");
      transport_->close_frames();
      if (tick_due() && store_.ok()) tick();
      heartbeat();
      break;
    }
    if (w.reload) transport_->reload_access();
    if (const std::string why = transport_->failure(); !why.empty()) {
      log_->error("{}: stopping", why);
      rc = 1;
      break;
    }
    // Drain what is queued, bounded so requests and heartbeats stay timely.
    if (taking)
      transport_->take_frames(10000, Clock::now() + std::chrono::milliseconds(20),
                              [this](const InboundMessage& m) { handle_frame(m); });
    transport_->take_requests(1000, [this](const InboundMessage& m) { handle_request(m); });
    snapshots_moving = snapshots_.pump(*transport_, [this] { return grid_info(); });
    if (const std::size_t n = surface_.expire_holds(steady_ns() / 1'000'000)) metrics_.holds_expired += n;
    if (tick_due()) {
      if (store_.ok() ? pacer.try_take(Clock::now()) : Clock::now() >= store_.retry_at()) tick();
    }
    store_.sync_if_due();
    if (Clock::now() >= next_beat) {
      heartbeat();
      next_beat = Clock::now() + beat;
    }
    if (!tick_due()) metrics_.frames_settled = frames_handled_;
  }
  transport_->close();
  log_->info("stopped seq={} frames={}", seq_, metrics_.frames_accepted.load());
  return rc;
}

}  // namespace isostream::server
