// cluster_client.hpp: what every program but the shard daemon does with
// the cluster's records: create them (`cluster init`), read the config, and
// read the shards' advertisements and standing (`cluster status`, watchers,
// the dashboard).
#pragma once
#include <optional>
#include <string>
#include <vector>

#include "isostream/bus/bus.hpp"
#include "isostream/cluster/cluster_config.hpp"

namespace isostream::cluster {

// Creates the streams (one per shard) and buckets for `config` and stores
// it. Throws std::runtime_error when a config is stored already (unless
// `replace`: then the old streams and buckets are deleted first) and
// bus::BusError when the bus refuses.
void init_cluster(bus::Connection& c, const ClusterConfig& config, bool replace = false);

// The stored config. Throws std::runtime_error naming the bucket when
// there is none ("run `isostream cluster init`"), bus::BusError otherwise.
ClusterConfig read_config(bus::Connection& c, const std::string& array);

// What a shard's owner advertises: where its Clone sockets are, since when,
// and the epoch it publishes.
struct ShardAd {
  int shard = 0;
  std::string owner, publish, snapshot;
  std::uint64_t epoch = 0;
  std::int64_t since_unix_ms = 0;
  std::uint64_t revision = 0;  // of the bucket entry: a new owner or epoch is a new revision
};
std::string encode_ad(const ShardAd& ad);
std::optional<ShardAd> decode_ad(const std::string& json);  // nullopt when malformed
// One per shard, nullopt where none is advertised.
std::vector<std::optional<ShardAd>> read_ads(bus::Connection& c, const Names& names, int shards);

// A Control for the whole cluster: writes the new settings and a new
// cluster-wide epoch (after the clock and the last one) into the config,
// compare-and-set so two operators cannot interleave; every shard's owner
// picks it up within a second. Returns the new config. Throws
// std::runtime_error (no cluster, a bad value) and bus::BusError.
ClusterConfig send_cluster_control(bus::Connection& c, const std::string& array, std::optional<float> iso,
                                   std::optional<Estimator> estimator);

// One shard's standing, for `cluster status` and the dashboard.
struct ShardStatus {
  int shard = 0;
  std::optional<std::string> lease_owner;  // nullopt = lapsed
  std::optional<ShardAd> ad;
  std::uint64_t stream_messages = 0, stream_bytes = 0, stream_last_seq = 0;
  bool stream_known = false;
  std::optional<bus::Connection::ConsumerState> consumer;
  std::string unknown_why;  // why the stream's or consumer's figures are missing, if they are
};
std::vector<ShardStatus> read_status(bus::Connection& c, const ClusterConfig& config);

}  // namespace isostream::cluster
