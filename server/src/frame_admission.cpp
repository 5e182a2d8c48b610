// frame_admission.cpp: see frame_admission.hpp.
#include "isostream/server/frame_admission.hpp"

#include <cstdio>

#include "isostream/server/key_ring.hpp"

namespace isostream::server {

FrameAdmission::FrameAdmission(SequencerLimits limits, std::size_t max_frame_bytes, Metrics& metrics,
                               std::shared_ptr<spdlog::logger> log)
    : sequencer_(limits), max_frame_bytes_(max_frame_bytes), metrics_(metrics), log_(std::move(log)) {}

void FrameAdmission::refuse(Reject r, const std::string& detail) {
  ++metrics_.frames_rejected[std::size_t(r)];
  rate_log_.warn(*log_, std::string(reject_name(r)),
                 "frame rejected reason=" + std::string(reject_name(r)) + " detail=\"" + detail + "\"");
}

std::optional<DecodedFrame> FrameAdmission::admit(const InboundMessage& msg, const Index3& dims, AckLedger& acks,
                                                  Clock::time_point now) {
  auto result = decode_frame(msg.parts, msg.parts_seen, dims, max_frame_bytes_);
  if (auto* rej = std::get_if<Rejection>(&result)) {
    refuse(rej->reason, rej->detail);
    return std::nullopt;
  }
  DecodedFrame& d = std::get<DecodedFrame>(result);
  const proto::SensorFrame& f = d.frame;
  if (msg.authenticated && msg.user != f.gateway_id) {
    ++metrics_.auth_failures[std::size_t(AuthSocket::Frames)][std::size_t(AuthFailure::Identity)];
    refuse(Reject::Identity, "gateway_id \"" + f.gateway_id + "\" sent with the key of \"" + msg.user + "\"");
    return std::nullopt;
  }
  const SequencerLimits& lim = sequencer_.limits();
  const auto v = sequencer_.admit(f.gateway_id, f.array_id, f.frame_seq, now, f.in_order, f.sender);
  const StreamKey key{f.gateway_id, f.array_id};
  if (v.reject) {
    // A resend of what was applied, or a frame past a gap: the stream's
    // next ack tells its gateway where it stands (and to resend after a gap).
    const Reject r = *v.reject;
    if ((v.last > 0 && (r == Reject::Duplicate || r == Reject::Stale)) || r == Reject::Gap)
      acks.mark_resend(key, r == Reject::Gap);
    if (r == Reject::Shared) acks.mark_shared(key);
    const std::string at = "gateway " + f.gateway_id + " array " + std::to_string(f.array_id) + " frame_seq " +
                           std::to_string(f.frame_seq);
    switch (r) {
      case Reject::Seq: refuse(r, at + ": frame_seq counts from 1"); break;
      case Reject::Gateways: refuse(r, "more than " + std::to_string(lim.max_streams) + " active streams"); break;
      case Reject::SeqJump:
        refuse(r, at + " jumps more than " + std::to_string(lim.max_seq_jump) + " past " + std::to_string(v.last));
        break;
      case Reject::Shared: {
        char ids[64];
        std::snprintf(ids, sizeof ids, "%016llx, the stream's is %016llx", (unsigned long long)f.sender,
                      (unsigned long long)v.owner);
        refuse(r, at + ": a second live sender of this stream (sender " + ids +
                      "): give every gateway its own id");
        break;
      }
      case Reject::Gap:
        if (!v.last) refuse(r, at + ": no record of this stream, and an in-order stream starts at 1");
        else refuse(r, at + " after " + std::to_string(v.last));
        break;
      default: refuse(r, at + " after " + std::to_string(v.last));
    }
    return std::nullopt;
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
  acks.mark(key);
  return std::move(d);
}

}  // namespace isostream::server
