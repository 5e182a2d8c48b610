// bus_gateway.hpp: a gateway's link to a cluster. Each frame is split into
// one piece per shard whose window it meets (split_box), each piece is
// published to that shard's stream with the de-duplication id
// "<gateway>.<array>.<frame_seq>.<shard>", and the frame counts as
// delivered when JetStream has acknowledged every piece (stored on a quorum
// of the stream's replicas). Every piece not yet acknowledged is kept and
// published again, under the same id, when JetStream reports it failed or
// lost (no leader, a node gone, a timeout); a duplicate is acknowledged
// without being stored twice, so each piece is applied once.
#pragma once
#include <chrono>
#include <cstdint>
#include <map>
#include <stdexcept>
#include <string>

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
  std::uint64_t frames = 0, pieces = 0;
  std::uint64_t resent = 0;            // pieces published again after a failure
  std::uint64_t duplicates = 0;        // acks JetStream gave for a piece it had already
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

  // The first frame_seq to use: 1 + the highest this gateway's stream has
  // in any shard's stream (a restarted gateway goes on after it).
  std::uint64_t open();
  // Splits and publishes one frame. Throws BusLinkError after ack_timeout
  // without progress, std::invalid_argument for a box outside the grid.
  void send(proto::SensorFrame frame);
  // Takes acks and resends what failed, waiting up to `wait`.
  void pump(std::chrono::milliseconds wait);
  // Until every frame is acknowledged; false after `timeout`.
  bool flush(std::chrono::milliseconds timeout);

  std::size_t unacked_frames() const { return frames_.size(); }
  std::uint64_t acked_seq() const { return acked_seq_; }  // every frame up to it is delivered
  const BusGatewayStats& stats() const { return stats_; }

 private:
  struct Piece {
    std::string subject, data;
    std::uint64_t frame_seq = 0;
  };
  void take_results();
  void check_progress();

  bus::Connection& conn_;
  ClusterConfig config_;
  Names names_;
  int ghost_;
  std::string gateway_;
  std::uint32_t array_;
  BusGatewayOptions opt_;
  bus::AsyncPublisher pub_;
  std::map<std::string, Piece> pieces_;          // by id: published, not yet acknowledged
  std::map<std::uint64_t, int> frames_;          // frame_seq -> pieces not yet acknowledged
  std::size_t unacked_bytes_ = 0;
  std::uint64_t acked_seq_ = 0, highest_sent_ = 0;
  std::chrono::steady_clock::time_point progress_{};
  BusGatewayStats stats_;
};

}  // namespace isostream::cluster
