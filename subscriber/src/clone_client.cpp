// clone_client.cpp: snapshot + ordered deltas + resync (see header).
#include "isostream/subscriber/clone_client.hpp"

#include <thread>

#include "isostream/proto/codec.hpp"
#include "isostream/proto/transport.hpp"
#include "isostream/proto/request.hpp"

namespace isostream::subscriber {

using Clock = std::chrono::steady_clock;
using proto::Kind;

CloneClient::CloneClient(zmq::context_t& ctx, CloneOptions options)
    : ctx_(ctx), opt_(std::move(options)), sub_(ctx_, zmq::socket_type::sub) {
  sub_.set(zmq::sockopt::linger, 0);
  sub_.set(zmq::sockopt::rcvhwm, opt_.rcvhwm);
  sub_.set(zmq::sockopt::heartbeat_ivl, 1000);
  sub_.set(zmq::sockopt::heartbeat_timeout, 3000);
  for (auto topic : {proto::kBrickPrefix, proto::kHeartbeatTopic, proto::kInfoTopic})
    sub_.set(zmq::sockopt::subscribe, topic);
  proto::apply_curve(sub_, opt_.curve);
  sub_.connect(opt_.publish_endpoint);
}


void CloneClient::sync() {
  MeshStore fresh;
  proto::GridInfo info;
  std::uint64_t seq = 0, epoch = 0;
  proto::detail::request(ctx_, opt_.snapshot_endpoint, opt_.curve, proto::kSnapshotRequestTopic, Kind::SnapshotRequest,
          proto::encode_snapshot_request({}), opt_.snapshot_timeout,
          [&](const proto::Header& h, std::string_view payload) {
            if (h.kind == Kind::GridInfo) {
              info = proto::decode_grid_info(payload);
            } else if (h.kind == Kind::Brick) {
              fresh.apply(proto::decode_brick(payload));
            } else if (h.kind == Kind::SnapshotEnd) {
              const proto::SnapshotEnd end = proto::decode_snapshot_end(payload);
              seq = end.seq;
              epoch = end.epoch;
              return true;
            }
            return false;
          },
          std::chrono::milliseconds(1000));  // asked a daemon that died: ask its successor
  if (epoch_ != 0 && epoch != epoch_) {
    ++stats_.epoch_changes;
    old_epochs_.push_back(epoch_);
    if (old_epochs_.size() > 16) old_epochs_.pop_front();
  }
  store_ = std::move(fresh);
  if (opt_.track_changes) {
    reset_ = true;
    changed_.clear();
  }
  info_ = info;
  seq_ = seq;
  epoch_ = epoch;
  ++stats_.snapshots;
  if (stats_.snapshots > 1) {
    ++stats_.resyncs;
    resync_times_.push_back(Clock::now());
    while (resync_times_.size() > 1000) resync_times_.pop_front();
  }
}

bool CloneClient::handle(const proto::Received& msg) {
  if (msg.parts_seen != 3) return true;
  proto::Header h;
  try {
    h = proto::decode_header(msg.part(1));
  } catch (const proto::DecodeError&) {
    return true;
  }
  if (h.epoch != epoch_) {
    // Epochs only increase: an older one is left behind, still draining from
    // the queue; a newer one means the surface was redefined.
    if (h.epoch < epoch_) return true;
    for (std::uint64_t e : old_epochs_)
      if (e == h.epoch) return true;
    return false;
  }
  switch (h.kind) {
    case Kind::Brick: {
      if (h.seq <= seq_) { ++stats_.deltas_skipped; return true; }
      if (h.seq != seq_ + 1) { ++stats_.gaps; return false; }
      try {
        proto::BrickMessage b = proto::decode_brick(msg.part(2));
        const BrickKey key{b.coords[0], b.coords[1], b.coords[2]};
        if (store_.apply(std::move(b)) && opt_.track_changes) changed_[key] = h.sent_unix_ns;
      } catch (const proto::DecodeError&) {
        return false;  // a brick we cannot read: the snapshot is the way back
      }
      seq_ = h.seq;
      ++stats_.deltas_applied;
      stats_.daemon_seq = std::max(stats_.daemon_seq, seq_);
      const std::uint64_t now = proto::now_unix_ns();
      stats_.last_delta_age_s = double(now - std::min(now, h.sent_unix_ns)) * 1e-9;
      return true;
    }
    case Kind::Heartbeat: {
      ++stats_.heartbeats;
      stats_.daemon_seq = h.seq;
      if (h.seq > seq_) { ++stats_.gaps; return false; }
      return true;
    }
    default:
      return true;
  }
}

CloneChanges CloneClient::take_changes() {
  CloneChanges c;
  c.reset = reset_;
  reset_ = false;
  c.bricks.assign(changed_.begin(), changed_.end());
  changed_.clear();
  return c;
}

std::size_t CloneClient::poll(std::chrono::milliseconds timeout) {
  if (epoch_ == 0 || need_sync_) {
    need_sync_ = false;
    sync();
  }
  std::size_t applied = 0;
  int resyncs = 0;
  const auto deadline = Clock::now() + timeout;
  do {
    const auto left = std::max<long>(0, std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count());
    zmq::pollitem_t item{sub_.handle(), 0, ZMQ_POLLIN, 0};
    zmq::poll(&item, 1, std::chrono::milliseconds(left));
    if (!(item.revents & ZMQ_POLLIN)) continue;
    // Drain what is queued, but not past the deadline, and resync at most
    // max_resyncs_per_poll times: a flood of new epochs must not keep one
    // poll busy for ever (the next poll resyncs first).
    while (auto msg = proto::receive(sub_, true)) {
      const std::uint64_t before = stats_.deltas_applied;
      if (!handle(*msg)) {
        if (resyncs >= opt_.max_resyncs_per_poll) {
          need_sync_ = true;
          return applied;
        }
        ++resyncs;
        sync();
      }
      applied += stats_.deltas_applied - before;
      if (Clock::now() >= deadline) break;
    }
  } while (applied == 0 && Clock::now() < deadline);
  return applied;
}

proto::ControlReply send_control(zmq::context_t& ctx, const std::string& endpoint, const proto::Control& control,
                                 std::chrono::milliseconds timeout, const proto::CurveClient& curve) {
  proto::ControlReply reply;
  proto::detail::request(ctx, endpoint, curve, proto::kControlTopic, Kind::Control, proto::encode_control(control), timeout,
          [&](const proto::Header& h, std::string_view payload) {
            if (h.kind != Kind::ControlReply) return false;
            reply = proto::decode_control_reply(payload);
            return true;
          });
  return reply;
}

}  // namespace isostream::subscriber
