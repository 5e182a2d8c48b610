// bus_gateway.cpp: split, number per shard, publish, replay in order what
// was lost (bus_gateway.hpp).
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

// "<gateway>.<array>.<frame_seq>.<shard>[.r<n>]" -> frame_seq; 0 when not one of ours.
std::uint64_t frame_seq_of(const std::string& id) {
  const auto a = id.find('.');
  const auto b = a == std::string::npos ? a : id.find('.', a + 1);
  const auto c = b == std::string::npos ? b : id.find('.', b + 1);
  if (c == std::string::npos) return 0;
  try {
    return std::stoull(id.substr(b + 1, c - b - 1));
  } catch (const std::exception&) {
    return 0;
  }
}
}  // namespace

BusGateway::BusGateway(bus::Connection& c, ClusterConfig config, std::string gateway_id, std::uint32_t array_id,
                       BusGatewayOptions options)
    : conn_(c), config_(std::move(config)), names_{config_.array}, ghost_(ghost_bricks(config_.map, config_.missing)),
      gateway_(checked_id(gateway_id)), array_(array_id), opt_(options),
      pub_(c, int(std::min<std::size_t>(options.max_unacked_pieces, 65536))),
      shards_(static_cast<std::size_t>(config_.shards())) {}

std::uint64_t BusGateway::open() {
  std::uint64_t last_frame = 0;
  for (int k = 0; k < config_.shards(); ++k) {
    const auto m = conn_.last_message(names_.stream(k), names_.frames_subject(k, gateway_));
    if (!m) continue;
    last_frame = std::max(last_frame, frame_seq_of(m->msg_id));
    std::array<std::string_view, 3> parts;
    if (!unpack_parts(m->data, parts)) continue;
    try {
      const proto::SensorFrame f = proto::decode_frame(parts[2]);
      if (f.array_id == array_) shards_[std::size_t(k)].next_piece = f.frame_seq + 1;
    } catch (const std::exception&) {
    }
  }
  acked_seq_ = highest_sent_ = last_frame;
  return last_frame + 1;
}

void BusGateway::publish(int shard, Piece& p) {
  in_flight_[p.id] = {shard, p.piece_seq};
  try {
    pub_.publish(names_.frames_subject(shard, gateway_), p.data, p.id);
  } catch (const bus::BusError&) {
    // Not taken (bus down, no room): pump() replays from here once it can.
    in_flight_.erase(p.id);
    p.id.clear();
  }
}

void BusGateway::send(proto::SensorFrame frame) {
  frame.gateway_id = gateway_;
  frame.array_id = array_;
  const auto parts = split_box(config_.map, ghost_, frame.box);
  if (parts.empty()) throw std::invalid_argument("frame box lies outside the grid");
  while (unacked_pieces_ >= opt_.max_unacked_pieces || unacked_bytes_ >= opt_.max_unacked_bytes) {
    ++stats_.backpressure_waits;
    pump(std::chrono::milliseconds(5));
  }
  if (frames_.empty()) progress_ = Clock::now();
  ++stats_.frames;
  frames_[frame.frame_seq] = int(parts.size());
  highest_sent_ = std::max(highest_sent_, frame.frame_seq);
  for (const auto& part : parts) {
    Shard& s = shards_[std::size_t(part.shard)];
    proto::SensorFrame piece = frame;
    piece.box = part.box;
    if (part.box.count() != frame.box.count()) piece.samples = crop_samples(frame.box, frame.samples, part.box);
    piece.frame_seq = s.next_piece;
    piece.in_order = !s.first;
    s.first = false;
    Piece p{s.next_piece++, frame.frame_seq, pack_frame(piece), piece_id(gateway_, array_, frame.frame_seq, part.shard)};
    unacked_bytes_ += p.data.size();
    ++unacked_pieces_;
    ++stats_.pieces;
    s.window.push_back(std::move(p));
    Piece& kept = s.window.back();
    // After a lost piece the rest of this shard's window goes out in the
    // replay: a piece published past a hole would only be skipped.
    if (s.window.size() == 1 || !s.window[s.window.size() - 2].id.empty()) publish(part.shard, kept);
    else kept.id.clear();
  }
  take_results();
  check_progress();
}

void BusGateway::acknowledged(int shard, Piece& p) {
  if (p.acked) return;
  p.acked = true;
  unacked_bytes_ -= p.data.size();
  --unacked_pieces_;
  const auto f = frames_.find(p.frame_seq);
  if (f != frames_.end() && --f->second == 0) {
    frames_.erase(f);
    ++stats_.frames_acked;
    progress_ = Clock::now();
  }
  Shard& s = shards_[std::size_t(shard)];
  while (!s.window.empty() && s.window.front().acked) s.window.pop_front();
}

void BusGateway::replay(int shard, std::uint64_t from_piece) {
  Shard& s = shards_[std::size_t(shard)];
  ++s.replays;
  ++stats_.replays;
  if (frames_.empty()) progress_ = Clock::now();
  const std::string tag = ".r" + std::to_string(s.replays);
  for (Piece& p : s.window) {
    if (p.piece_seq < from_piece) continue;
    if (!p.id.empty()) in_flight_.erase(p.id);  // its answer, if it comes, is for a copy we no longer count on
    if (p.acked) {
      // Stored, but past the hole: the shard skips that copy, so the frame
      // is delivered again only when this one is.
      p.acked = false;
      unacked_bytes_ += p.data.size();
      ++unacked_pieces_;
      ++frames_[p.frame_seq];
    }
    p.id = piece_id(gateway_, array_, p.frame_seq, shard) + tag;
    publish(shard, p);
    if (p.id.empty()) break;  // the bus took nothing: the next pump replays again
    ++stats_.replayed;
  }
}

void BusGateway::take_results() {
  auto r = pub_.take_results();
  stats_.duplicates += r.duplicates;
  for (const std::string& id : r.acked) {
    const auto it = in_flight_.find(id);
    if (it == in_flight_.end()) continue;  // an answer for a copy a replay replaced
    const auto [shard, seq] = it->second;
    in_flight_.erase(it);
    for (Piece& p : shards_[std::size_t(shard)].window)
      if (p.piece_seq == seq) {
        acknowledged(shard, p);
        break;
      }
  }
  // The lowest lost piece of each shard: replay from it.
  std::map<int, std::uint64_t> lost;
  for (const std::string& id : r.failed) {
    const auto it = in_flight_.find(id);
    if (it == in_flight_.end()) continue;
    const auto [shard, seq] = it->second;
    in_flight_.erase(it);
    auto [at, fresh] = lost.emplace(shard, seq);
    if (!fresh) at->second = std::min(at->second, seq);
  }
  if (!lost.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(20));  // no leader yet: do not spin
  for (const auto& [shard, seq] : lost) replay(shard, seq);
  acked_seq_ = frames_.empty() ? highest_sent_ : frames_.begin()->first - 1;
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
  take_results();
  // A shard whose window holds a piece that never went out (the bus took
  // nothing): replay from it.
  for (int k = 0; k < int(shards_.size()); ++k)
    for (const Piece& p : shards_[std::size_t(k)].window)
      if (!p.acked && p.id.empty()) {
        replay(k, p.piece_seq);
        break;
      }
  check_progress();
}

bool BusGateway::flush(std::chrono::milliseconds timeout) {
  const auto until = Clock::now() + timeout;
  while (!frames_.empty() && Clock::now() < until) pump(std::chrono::milliseconds(50));
  return frames_.empty();
}

}  // namespace isostream::cluster
