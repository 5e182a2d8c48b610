// cluster_config.hpp: what `isostream cluster init` stores in the cluster
// and every other program reads from there: the array's settings, the
// shard map, and the names of every stream, subject and bucket. Stored as
// JSON in the "<array>-config" bucket under key "config", so that an
// operator can read it with any NATS tool (docs/PROTOCOL.md, "Cluster").
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <string_view>

#include "isostream/cluster/shard_map.hpp"
#include "isostream/normals.hpp"
#include "isostream/server/live_surface.hpp"

namespace isostream::cluster {

struct ClusterConfig {
  std::string array = "iso";  // prefix of every name below: one cluster per array
  Index3 dims{0, 0, 0};
  std::array<double, 3> spacing{1, 1, 1};
  std::array<double, 3> origin{0, 0, 0};
  // Starting samples: a built-in field sampled by each shard over its
  // window (field + n), or none (every sample missing until frames come;
  // `cluster init --init VOLUME` then sends the volume as frames).
  std::string field;
  int n = 0;
  float iso = 0;
  Estimator estimator = Estimator::Auto;
  server::MissingOptions missing;
  ShardMap map;
  int replicas = 1;             // of every stream and bucket
  std::int64_t stream_max_bytes = std::int64_t(1) << 30;  // per shard stream
  int lease_ms = 3000;          // a shard's lease lapses this long after its owner's last renewal
  std::uint64_t control_epoch = 0;  // the cluster-wide epoch of the last Control

  int shards() const { return int(map.shards.size()); }
};

// JSON text. decode_config throws std::runtime_error naming the field that
// is missing or wrong, and the map's problem (check_shard_map) if any.
std::string encode_config(const ClusterConfig& c);
ClusterConfig decode_config(std::string_view json);

// Names. Streams and buckets are per array; a shard has its own stream
// (so stream leaders spread over the servers) and subject space.
struct Names {
  std::string array;
  std::string config_bucket() const { return array + "-config"; }
  std::string lease_bucket() const { return array + "-leases"; }
  std::string shard_bucket() const { return array + "-shards"; }  // owners' advertisements
  std::string stream(int shard) const { return upper() + "_FRAMES_" + std::to_string(shard); }
  std::string frames_subject(int shard, std::string_view gateway) const {
    return array + ".frames." + std::to_string(shard) + "." + std::string(gateway);
  }
  std::string frames_filter(int shard) const { return array + ".frames." + std::to_string(shard) + ".>"; }
  std::string durable(int shard) const { return "shard-" + std::to_string(shard); }
  std::string lease_key(int shard) const { return "shard." + std::to_string(shard); }
  std::string control_subject() const { return array + ".control"; }

 private:
  std::string upper() const;
};

// Gateway ids and array names become subject tokens: letters, digits, '-'
// and '_' only. Empty when `token` is fine, else why not.
std::string check_token(std::string_view what, std::string_view token);

}  // namespace isostream::cluster
