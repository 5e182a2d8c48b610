// clone_client.cpp: snapshot + ordered deltas + resync (see header).
#include "isostream/client/clone_client.hpp"

#include "isostream/wire.hpp"

namespace iso::client {

namespace v1 = ::isostream::v1;
using Clock = std::chrono::steady_clock;

CloneClient::CloneClient(zmq::context_t& ctx, CloneOptions options)
    : ctx_(ctx), opt_(std::move(options)), sub_(ctx_, zmq::socket_type::sub) {
  sub_.set(zmq::sockopt::linger, 0);
  sub_.set(zmq::sockopt::rcvhwm, opt_.rcvhwm);
  sub_.set(zmq::sockopt::heartbeat_ivl, 1000);
  sub_.set(zmq::sockopt::heartbeat_timeout, 3000);
  for (auto topic : {wire::kBrickPrefix, wire::kHeartbeatTopic, wire::kInfoTopic})
    sub_.set(zmq::sockopt::subscribe, topic);
  sub_.connect(opt_.publish_endpoint);
}

namespace {
// One request on a fresh DEALER, so a late answer to an earlier timed-out
// request can never be mistaken for this one.
template <class OnMessage>
void request(zmq::context_t& ctx, const std::string& endpoint, std::string_view topic, const v1::Header& h,
             const std::string& payload, std::chrono::milliseconds timeout, OnMessage&& on_message) {
  zmq::socket_t dealer(ctx, zmq::socket_type::dealer);
  dealer.set(zmq::sockopt::linger, 0);
  dealer.set(zmq::sockopt::rcvhwm, 0);
  dealer.connect(endpoint);
  wire::send3(dealer, topic, h, payload);
  const auto deadline = Clock::now() + timeout;
  while (true) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
    if (left.count() <= 0) throw SnapshotTimeout("no answer from " + endpoint + " within " +
                                                 std::to_string(timeout.count()) + " ms");
    zmq::pollitem_t item{dealer.handle(), 0, ZMQ_POLLIN, 0};
    zmq::poll(&item, 1, left);
    if (!(item.revents & ZMQ_POLLIN)) continue;
    auto parts = wire::recv_all(dealer, true);
    if (!parts || parts->size() != 3) continue;
    v1::Header rh;
    if (!rh.ParseFromArray((*parts)[1].data(), int((*parts)[1].size()))) continue;
    if (on_message(rh, (*parts)[2])) return;
  }
}
}  // namespace

void CloneClient::sync() {
  MeshStore fresh;
  v1::GridInfo info;
  std::uint64_t seq = 0, epoch = 0;
  v1::SnapshotRequest req;
  request(ctx_, opt_.snapshot_endpoint, wire::kSnapshotRequestTopic,
          wire::make_header(v1::KIND_SNAPSHOT_REQUEST, 0, 0), req.SerializeAsString(), opt_.snapshot_timeout,
          [&](const v1::Header& h, const zmq::message_t& payload) {
            if (h.kind() == v1::KIND_GRID_INFO) {
              info.ParseFromArray(payload.data(), int(payload.size()));
            } else if (h.kind() == v1::KIND_BRICK) {
              v1::BrickMesh b;
              if (b.ParseFromArray(payload.data(), int(payload.size()))) fresh.apply(b);
            } else if (h.kind() == v1::KIND_SNAPSHOT_END) {
              v1::SnapshotEnd end;
              end.ParseFromArray(payload.data(), int(payload.size()));
              seq = end.seq();
              epoch = end.epoch();
              return true;
            }
            return false;
          });
  if (epoch_ != 0 && epoch != epoch_) {
    ++stats_.epoch_changes;
    old_epochs_.push_back(epoch_);
    if (old_epochs_.size() > 16) old_epochs_.pop_front();
  }
  store_ = std::move(fresh);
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

bool CloneClient::handle(std::vector<zmq::message_t>& parts) {
  if (parts.size() != 3) return true;
  v1::Header h;
  if (!h.ParseFromArray(parts[1].data(), int(parts[1].size()))) return true;
  if (h.epoch() != epoch_) {
    for (std::uint64_t e : old_epochs_)
      if (e == h.epoch()) return true;  // left behind, still draining from the queue
    return false;
  }
  switch (h.kind()) {
    case v1::KIND_BRICK: {
      if (h.seq() <= seq_) { ++stats_.deltas_skipped; return true; }
      if (h.seq() != seq_ + 1) { ++stats_.gaps; return false; }
      v1::BrickMesh b;
      if (!b.ParseFromArray(parts[2].data(), int(parts[2].size()))) return false;
      store_.apply(b);
      seq_ = h.seq();
      ++stats_.deltas_applied;
      stats_.daemon_seq = std::max(stats_.daemon_seq, seq_);
      stats_.last_delta_age_s = double(wire::now_unix_ns() - std::min(wire::now_unix_ns(), h.sent_unix_ns())) * 1e-9;
      return true;
    }
    case v1::KIND_HEARTBEAT: {
      ++stats_.heartbeats;
      stats_.daemon_seq = h.seq();
      if (h.seq() > seq_) { ++stats_.gaps; return false; }
      return true;
    }
    default:
      return true;
  }
}

std::size_t CloneClient::poll(std::chrono::milliseconds timeout) {
  if (epoch_ == 0) sync();
  std::size_t applied = 0;
  const auto deadline = Clock::now() + timeout;
  do {
    const auto left = std::max<long>(0, std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count());
    zmq::pollitem_t item{sub_.handle(), 0, ZMQ_POLLIN, 0};
    zmq::poll(&item, 1, std::chrono::milliseconds(left));
    if (!(item.revents & ZMQ_POLLIN)) continue;
    while (auto parts = wire::recv_all(sub_, true)) {
      const std::uint64_t before = stats_.deltas_applied;
      if (!handle(*parts)) sync();
      applied += stats_.deltas_applied - before;
    }
  } while (applied == 0 && Clock::now() < deadline);
  return applied;
}

v1::ControlReply send_control(zmq::context_t& ctx, const std::string& endpoint, const v1::Control& control,
                              std::chrono::milliseconds timeout) {
  v1::ControlReply reply;
  request(ctx, endpoint, wire::kControlTopic, wire::make_header(v1::KIND_CONTROL, 0, 0), control.SerializeAsString(),
          timeout, [&](const v1::Header& h, const zmq::message_t& payload) {
            if (h.kind() != v1::KIND_CONTROL_REPLY) return false;
            reply.ParseFromArray(payload.data(), int(payload.size()));
            return true;
          });
  return reply;
}

}  // namespace iso::client
