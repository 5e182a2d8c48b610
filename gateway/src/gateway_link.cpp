// gateway_link.cpp: see gateway_link.hpp.
#include "isostream/gateway/gateway_link.hpp"

#include <algorithm>
#include <random>

#include "isostream/proto/codec.hpp"
#include "isostream/proto/transport.hpp"
#include "isostream/proto/request.hpp"

namespace isostream::gateway {

using Clock = std::chrono::steady_clock;
using proto::Kind;

GatewayLink::GatewayLink(zmq::context_t& ctx, LinkOptions options, std::string gateway_id, std::uint32_t array_id)
    : ctx_(ctx), opt_(std::move(options)), gateway_(std::move(gateway_id)), topic_(proto::ack_topic(gateway_)),
      array_(array_id), push_(ctx_, zmq::socket_type::push), sub_(ctx_, zmq::socket_type::sub) {
  std::random_device rd;
  while (sender_ == 0) sender_ = (std::uint64_t(rd()) << 32) ^ rd();
  // immediate: queue only on completed connections, so frames wait in our
  // buffer (where a resend can reach them) rather than in libzmq's.
  push_.set(zmq::sockopt::immediate, 1);
  push_.set(zmq::sockopt::linger, opt_.acks ? 0 : 2000);
  push_.set(zmq::sockopt::sndhwm, 1000);
  if (!opt_.acks) push_.set(zmq::sockopt::sndtimeo, int(opt_.connect_timeout.count()));
  proto::apply_curve(push_, opt_.curve);
  push_.connect(opt_.frames_endpoint);
  if (opt_.acks) {
    sub_.set(zmq::sockopt::linger, 0);
    sub_.set(zmq::sockopt::subscribe, topic_);
    proto::apply_curve(sub_, opt_.curve);
    sub_.connect(opt_.publish_endpoint);
  }
}

std::uint64_t GatewayLink::open() {
  if (!opt_.acks) return 1;
  proto::Ack answer;
  try {
    proto::detail::request(ctx_, opt_.snapshot_endpoint, opt_.curve, proto::kStreamQueryTopic, Kind::StreamQuery,
                    proto::encode_stream_query({gateway_, array_}), opt_.connect_timeout,
                    [&](const proto::Header& h, std::string_view payload) {
                      if (h.kind != Kind::Ack) return false;
                      answer = proto::decode_ack(payload);
                      return true;
                    },
                    std::chrono::milliseconds(1000));  // asked a daemon that died: ask its successor
  } catch (const std::exception& e) {
    throw LinkError(std::string("daemon unreachable: ") + e.what());
  }
  acked_ = answer.durable_frame_seq;
  stats_.daemon_applied = answer.frames_applied;
  progress_ = Clock::now();
  return acked_ + 1;
}

void GatewayLink::send(proto::SensorFrame frame) {
  frame.gateway_id = gateway_;
  frame.array_id = array_;
  frame.in_order = opt_.acks;
  frame.sender = sender_;
  std::string payload = proto::encode_frame(frame);
  if (!opt_.acks) {
    const auto r = proto::send(push_, proto::frame_topic(gateway_), proto::make_header(Kind::Frame, 0, 0), payload);
    if (r == proto::SendResult::WouldBlock)
      throw LinkError("daemon unreachable at " + opt_.frames_endpoint + " for " +
                      std::to_string(opt_.connect_timeout.count()) + " ms");
    ++stats_.sent;
    if (r == proto::SendResult::Dropped) ++stats_.dropped;  // its connection died under it: fire and forget loses it
    return;
  }
  if (pending_.size() >= opt_.max_unacked) {
    ++stats_.backpressure_waits;
    while (pending_.size() >= opt_.max_unacked) pump(std::chrono::milliseconds(10));
  }
  if (pending_.empty()) progress_ = Clock::now();  // the ack clock starts with the first frame waiting
  pending_.push_back({frame.frame_seq, std::move(payload)});
  ++stats_.sent;
  send_due();
  take_acks(std::chrono::milliseconds(0));
  check_progress();
}

void GatewayLink::send_due() {
  const std::string topic = proto::frame_topic(gateway_);
  const std::string header = proto::encode_header(proto::make_header(Kind::Frame, 0, 0));
  while (next_send_ < pending_.size()) {
    // Not connected, full, or the connection died under this frame: it
    // stays due and goes out on the next pump.
    if (proto::send(push_, topic, header, pending_[next_send_].payload, true) != proto::SendResult::Sent) return;
    ++next_send_;
  }
}

void GatewayLink::take_acks(std::chrono::milliseconds wait) {
  // zmq_poll takes a negative timeout as "for ever": a wait computed from a
  // deadline that passed a moment ago would then block the link until an
  // ack came, which for a link whose frames were all lost is never (and
  // ack_timeout, checked after the poll, never fires).
  wait = std::max(wait, std::chrono::milliseconds(0));
  zmq::pollitem_t item{sub_.handle(), 0, ZMQ_POLLIN, 0};
  if (zmq::poll(&item, 1, wait) <= 0) return;
  while (auto msg = proto::receive(sub_, true)) {
    if (msg->parts_seen != 3 || msg->part(0) != topic_) continue;
    try {
      if (proto::decode_header(msg->part(1)).kind != Kind::Ack) continue;
      const proto::Ack a = proto::decode_ack(msg->part(2));
      if (a.gateway_id != gateway_ || a.array_id != array_) continue;
      if (a.sender != 0 && a.sender != sender_) {
        // Another sender's progress, not ours. When it comes with our frames
        // refused, the clock towards "another live gateway has our id" runs.
        ++stats_.foreign_acks;
        foreign_applied_ = a.frames_applied;
        if (a.shared && !pending_.empty() && shared_since_ == Clock::time_point{}) shared_since_ = Clock::now();
        continue;
      }
      ++stats_.acks;
      stats_.daemon_applied = std::max(stats_.daemon_applied, a.frames_applied);
      if (a.gap) gap_reported_ = true;
      // Acknowledged below what it once acknowledged: the daemon has no
      // record of the stream any more (it expired, or the store was reset),
      // so in-order frames past 1 are refused. The oldest frame waiting
      // re-opens the stream at its own seq (in_order = false: accepted as a
      // stream's first frame at any seq); the frames after it follow in
      // order. Nothing acknowledged before is resent: it was applied.
      if (a.gap && a.durable_frame_seq < acked_ && !pending_.empty()) reopen();
      // Ours again after another sender's acks: the stream applied only
      // a.frames_applied - foreign_applied_ frames since, so seqs it
      // acknowledges beyond those were the other sender's frames, not ours.
      if (foreign_applied_ && a.durable_frame_seq > acked_ && a.frames_applied >= foreign_applied_ &&
          a.frames_applied - foreign_applied_ < a.durable_frame_seq - acked_)
        throw LinkError("gateway id " + gateway_ + " array " + std::to_string(array_) +
                        " was sent by another gateway meanwhile: frames " + std::to_string(acked_ + 1) + ".." +
                        std::to_string(a.durable_frame_seq) + " are acknowledged, but " +
                        std::to_string(a.durable_frame_seq - acked_ - (a.frames_applied - foreign_applied_)) +
                        " of them were the other gateway's; give every gateway its own --id");
      if (a.durable_frame_seq > acked_) {
        foreign_applied_ = 0;
        acked_ = a.durable_frame_seq;
        progress_ = Clock::now();
        shared_since_ = {};
        resent_since_progress_ = false;
        while (!pending_.empty() && pending_.front().seq <= acked_) {
          pending_.pop_front();
          if (next_send_ > 0) --next_send_;
        }
      }
    } catch (const proto::DecodeError&) {
      continue;
    }
  }
}

void GatewayLink::reopen() {
  proto::SensorFrame first = proto::decode_frame(pending_.front().payload);
  if (!first.in_order) return;  // already re-opening with it
  first.in_order = false;
  pending_.front().payload = proto::encode_frame(first);
  ++stats_.reopens;
  resent_since_progress_ = false;  // resend now, from the re-opening frame
}

void GatewayLink::check_progress() {
  if (pending_.empty()) {
    gap_reported_ = false;
    return;
  }
  const auto now = Clock::now();
  if (shared_since_ != Clock::time_point{} && now - shared_since_ > opt_.shared_timeout)
    throw LinkError("gateway id " + gateway_ + " array " + std::to_string(array_) +
                    " is in use by another live gateway: the daemon has refused this one's frames (reason shared) for " +
                    std::to_string(opt_.shared_timeout.count()) + " ms; give every gateway its own --id (" +
                    std::to_string(pending_.size()) + " frames not applied)");
  if (now - progress_ > opt_.ack_timeout)
    throw LinkError("daemon has acknowledged nothing for " + std::to_string(opt_.ack_timeout.count()) + " ms (" +
                    std::to_string(pending_.size()) + " frames waiting, last acked frame_seq " +
                    std::to_string(acked_) + ")");
  // A reported gap means frames after the last acked one were lost: resend
  // at once, but once per ack progress. Gaps reported after our own resend
  // are the frames sent before it, still draining ahead of the resent ones
  // (one connection is FIFO); resending again for each of them would send
  // the whole window over and over faster than a slow daemon applies it.
  const bool stalled = now - progress_ > opt_.resend_after && now - last_resend_ > opt_.resend_after;
  const bool gap = gap_reported_ && !resent_since_progress_;
  gap_reported_ = false;
  if (!stalled && !gap) return;
  last_resend_ = now;
  resent_since_progress_ = true;
  ++stats_.resend_rounds;
  stats_.resent += next_send_;
  next_send_ = 0;
  send_due();
}

void GatewayLink::pump(std::chrono::milliseconds wait) {
  if (!opt_.acks) return;
  send_due();
  take_acks(wait);
  check_progress();
}

bool GatewayLink::flush(std::chrono::milliseconds timeout) {
  if (!opt_.acks) return true;
  const auto end = Clock::now() + timeout;
  while (!pending_.empty()) {
    if (Clock::now() >= end) return false;
    pump(std::chrono::milliseconds(20));
  }
  return true;
}

}  // namespace isostream::gateway
