// bus_gateway.hpp: a gateway's link to a cluster. Each frame is split into
// one piece per shard whose window it meets (split_box) and published to
// that shard's stream; the frame counts as delivered when JetStream has
// acknowledged every piece (stored on a quorum of the stream's replicas).
//
// Order and once. The pieces a gateway sends one shard are numbered 1, 2, 3
// ... (SensorFrame::frame_seq of the piece) and flagged in_order, so the
// shard applies piece n only right after piece n - 1 (FrameSequencer) and
// never twice. JetStream may lose a piece while later ones are stored (a
// node dies under it); then the gateway publishes that piece and every
// later one it sent that shard again, in order, under new ids, and the
// shard skips the copies it has (stale) and the ones after the hole (gap)
// until the replay arrives. De-duplication ids are
// "<gateway>.<array>.<frame_seq>.<shard>" (".r<n>" for the n-th replay), so
// a publish JetStream did store but did not acknowledge is stored once.
// The first piece of a gateway run is not in_order: it may jump past what
// a previous run left (counted as lost frames by the shard).
#pragma once
#include <chrono>
#include <cstdint>
#include <deque>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "isostream/bus/bus.hpp"
#include "isostream/bus/publisher.hpp"
#include "isostream/cluster/cluster_config.hpp"
#include "isostream/proto/messages.hpp"

namespace isostream::cluster {

struct BusGatewayOptions {
  std::size_t max_unacked_pieces = 20000;            // then send() waits (backpressure)
  std::size_t max_unacked_bytes = std::size_t(256) << 20;
  std::chrono::milliseconds ack_timeout{30000};      // no ack progress this long while pieces wait: give up
};

struct BusGatewayStats {
  std::uint64_t frames = 0, pieces = 0;  // pieces: distinct ones, replays not counted
  std::uint64_t replayed = 0;            // pieces published again, in order, after a lost one
  std::uint64_t replays = 0;             // times that happened
  std::uint64_t duplicates = 0;          // acks JetStream gave for an id it had already
  std::uint64_t frames_acked = 0;
  std::uint64_t backpressure_waits = 0;
};

struct BusLinkError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

class BusGateway {
 public:
  // Throws std::invalid_argument when gateway_id is not a subject token.
  BusGateway(bus::Connection& c, ClusterConfig config, std::string gateway_id, std::uint32_t array_id,
             BusGatewayOptions options = {});

  // Reads where this gateway's pieces stand in every shard's stream and
  // returns the first frame_seq to use (1 + the highest sent before).
  // Throws bus::BusError.
  std::uint64_t open();
  // Splits and publishes one frame. Throws BusLinkError after ack_timeout
  // without progress, std::invalid_argument for a box outside the grid.
  void send(proto::SensorFrame frame);
  // Takes acks and replays what was lost, waiting up to `wait`.
  void pump(std::chrono::milliseconds wait);
  // Until every frame is acknowledged; false after `timeout`.
  bool flush(std::chrono::milliseconds timeout);

  std::size_t unacked_frames() const { return frames_.size(); }
  std::uint64_t acked_seq() const { return acked_seq_; }  // every frame up to it is delivered
  const BusGatewayStats& stats() const { return stats_; }

 private:
  struct Piece {
    std::uint64_t piece_seq = 0, frame_seq = 0;
    std::string data, id;  // id of its latest publish
    bool acked = false;
  };
  struct Shard {
    std::uint64_t next_piece = 1;
    bool first = true;           // the next piece is this run's first: not in_order
    std::deque<Piece> window;    // from the oldest not acknowledged, in piece order
    std::uint64_t replays = 0;
  };
  void publish(int shard, Piece& p);
  void take_results();
  void replay(int shard, std::uint64_t from_piece);
  void acknowledged(int shard, Piece& p);
  void check_progress();

  bus::Connection& conn_;
  ClusterConfig config_;
  Names names_;
  int ghost_;
  std::string gateway_;
  std::uint32_t array_;
  BusGatewayOptions opt_;
  bus::AsyncPublisher pub_;
  std::vector<Shard> shards_;
  std::map<std::string, std::pair<int, std::uint64_t>> in_flight_;  // id -> (shard, piece_seq)
  std::map<std::uint64_t, int> frames_;  // frame_seq -> pieces not yet acknowledged
  std::size_t unacked_bytes_ = 0, unacked_pieces_ = 0;
  std::uint64_t acked_seq_ = 0, highest_sent_ = 0;
  std::chrono::steady_clock::time_point progress_{};
  BusGatewayStats stats_;
};

}  // namespace isostream::cluster
