// bus_gateway.cpp: split, publish, keep until acknowledged (bus_gateway.hpp).
#include "isostream/cluster/bus_gateway.hpp"

#include <thread>

#include "isostream/cluster/piece_wire.hpp"
#include "isostream/proto/codec.hpp"

namespace isostream::cluster {

using Clock = std::chrono::steady_clock;

namespace {
const std::string& checked_id(const std::string& id) {
  if (const std::string why = check_token("gateway id", id); !why.empty()) throw std::invalid_argument(why);
  return id;
}
}  // namespace

BusGateway::BusGateway(bus::Connection& c, ClusterConfig config, std::string gateway_id, std::uint32_t array_id,
                       BusGatewayOptions options)
    : conn_(c), config_(std::move(config)), names_{config_.array}, ghost_(ghost_bricks(config_.map, config_.missing)),
      gateway_(checked_id(gateway_id)), array_(array_id), opt_(options),
      pub_(c, int(std::min<std::size_t>(options.max_unacked_pieces, 65536))) {}

std::uint64_t BusGateway::open() {
  std::uint64_t last = 0;
  for (int k = 0; k < config_.shards(); ++k) {
    const auto data = conn_.last_message(names_.stream(k), names_.frames_subject(k, gateway_));
    if (!data) continue;
    std::array<std::string_view, 3> parts;
    if (!unpack_parts(*data, parts)) continue;
    try {
      const proto::SensorFrame f = proto::decode_frame(parts[2]);
      if (f.array_id == array_) last = std::max(last, f.frame_seq);
    } catch (const std::exception&) {
    }
  }
  acked_seq_ = highest_sent_ = last;
  return last + 1;
}

void BusGateway::send(proto::SensorFrame frame) {
  frame.gateway_id = gateway_;
  frame.array_id = array_;
  frame.in_order = false;  // the stream orders and de-duplicates; a shard sees only its frames' seqs
  const auto parts = split_box(config_.map, ghost_, frame.box);
  if (parts.empty()) throw std::invalid_argument("frame box lies outside the grid");
  while (pieces_.size() >= opt_.max_unacked_pieces || unacked_bytes_ >= opt_.max_unacked_bytes) {
    ++stats_.backpressure_waits;
    pump(std::chrono::milliseconds(5));
  }
  if (frames_.empty()) progress_ = Clock::now();
  ++stats_.frames;
  frames_[frame.frame_seq] = int(parts.size());
  highest_sent_ = std::max(highest_sent_, frame.frame_seq);
  for (const auto& part : parts) {
    proto::SensorFrame piece = frame;
    piece.box = part.box;
    if (part.box.count() != frame.box.count()) piece.samples = crop_samples(frame.box, frame.samples, part.box);
    const std::string id = piece_id(gateway_, array_, frame.frame_seq, part.shard);
    Piece p{names_.frames_subject(part.shard, gateway_), pack_frame(piece), frame.frame_seq};
    unacked_bytes_ += p.data.size();
    const Piece& kept = pieces_.emplace(id, std::move(p)).first->second;
    ++stats_.pieces;
    try {
      pub_.publish(kept.subject, kept.data, id);
    } catch (const bus::BusError&) {
      // Kept: pump() publishes it again once nothing is in flight.
    }
  }
  take_results();
  check_progress();
}

void BusGateway::take_results() {
  auto r = pub_.take_results();
  stats_.duplicates += r.duplicates;
  for (const std::string& id : r.acked) {
    const auto it = pieces_.find(id);
    if (it == pieces_.end()) continue;  // an ack for a resend we had already counted
    const std::uint64_t seq = it->second.frame_seq;
    unacked_bytes_ -= it->second.data.size();
    pieces_.erase(it);
    const auto f = frames_.find(seq);
    if (f != frames_.end() && --f->second == 0) {
      frames_.erase(f);
      ++stats_.frames_acked;
      progress_ = Clock::now();
    }
  }
  acked_seq_ = frames_.empty() ? highest_sent_ : frames_.begin()->first - 1;
  for (const std::string& id : r.failed) {
    const auto it = pieces_.find(id);
    if (it == pieces_.end()) continue;
    try {
      pub_.publish(it->second.subject, it->second.data, id);
      ++stats_.resent;
    } catch (const bus::BusError&) {
      // Still kept; the next failure report or flush() tries again.
    }
  }
  if (!r.failed.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(20));  // no leader yet: do not spin
}

void BusGateway::check_progress() {
  if (!frames_.empty() && Clock::now() - progress_ > opt_.ack_timeout)
    throw BusLinkError(std::to_string(frames_.size()) + " frames not acknowledged by the cluster for " +
                       std::to_string(opt_.ack_timeout.count()) + " ms (last acknowledged frame_seq " +
                       std::to_string(acked_seq_) + ")");
}

void BusGateway::pump(std::chrono::milliseconds wait) {
  if (pub_.pending() > 0) pub_.drain(wait);
  else if (wait.count() > 0) std::this_thread::sleep_for(std::min(wait, std::chrono::milliseconds(5)));
  // Read "nothing in flight" before taking the results: a piece still
  // unacknowledged after both was refused at publish time (bus down), not
  // merely answered after the take, and is published again.
  const bool idle = pub_.pending() == 0;
  take_results();
  if (idle && !pieces_.empty()) {
    for (auto& [id, p] : pieces_) {
      try {
        pub_.publish(p.subject, p.data, id);
        ++stats_.resent;
      } catch (const bus::BusError&) {
        break;
      }
    }
  }
  check_progress();
}

bool BusGateway::flush(std::chrono::milliseconds timeout) {
  const auto until = Clock::now() + timeout;
  while (!frames_.empty() && Clock::now() < until) {
    pump(std::chrono::milliseconds(50));
  }
  return frames_.empty();
}

}  // namespace isostream::cluster
