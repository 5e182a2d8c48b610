// shard_follower.hpp: a subscriber of a whole cluster. One Clone client per
// shard, at the endpoints the shard's owner advertises in the cluster; the
// shards' bricks are disjoint, so their union is the surface. A shard whose
// advertisement changes (a standby took over, with a new epoch) gets a new
// client and a fresh snapshot of that shard only; a client that falls
// behind resyncs its own shard only (the Clone client's rules).
#pragma once
#include <zmq.hpp>

#include <chrono>
#include <memory>
#include <optional>
#include <vector>

#include "isostream/bus/bus.hpp"
#include "isostream/cluster/cluster_client.hpp"
#include "isostream/subscriber/clone_client.hpp"

namespace isostream::cluster {

struct FollowerShard {
  std::optional<ShardAd> ad;                         // as last read
  std::unique_ptr<subscriber::CloneClient> client;   // null until advertised and synced
  std::uint64_t takeovers = 0;                       // new owners seen since the first
};

class ShardFollower {
 public:
  // `base` gives the Clone settings (timeouts, CURVE); the endpoints come
  // from the cluster.
  ShardFollower(zmq::context_t& ctx, bus::Connection& c, ClusterConfig config, subscriber::CloneOptions base);

  // Until every shard is advertised and its snapshot loaded; throws
  // std::runtime_error naming the shards still missing after `timeout`.
  void sync(std::chrono::milliseconds timeout);
  // Polls every shard's client for up to `timeout` in all; re-reads the
  // advertisements once a second. Returns brick updates applied.
  std::size_t poll(std::chrono::milliseconds timeout);

  Mesh merged() const;
  std::size_t bricks() const;
  std::size_t triangles() const;
  const std::vector<FollowerShard>& shards() const { return shards_; }
  const ClusterConfig& config() const { return config_; }
  // True when every shard has switched to the config's control epoch (or
  // no Control was ever sent).
  bool settled() const;
  // Summed over the shards' clients.
  subscriber::CloneStats stats() const;

 private:
  void refresh_ads();
  void connect(int shard);

  zmq::context_t& ctx_;
  bus::Connection& conn_;
  ClusterConfig config_;
  Names names_;
  subscriber::CloneOptions base_;
  std::vector<FollowerShard> shards_;
  std::chrono::steady_clock::time_point next_refresh_{};
};

}  // namespace isostream::cluster
