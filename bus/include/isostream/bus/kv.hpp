// kv.hpp: a JetStream key-value bucket (bus.hpp). The cluster keeps its
// config, shard leases, checkpoints and brick meshes in buckets; every
// write returns the key's new revision, and create/update are the
// compare-and-set that leases rest on.
#pragma once
#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "isostream/bus/bus.hpp"

namespace isostream::bus {

struct BucketConfig {
  std::string name;
  int replicas = 1;
  int history = 1;
  // Entries older than this disappear (a lease not renewed expires); zero = never.
  std::chrono::milliseconds ttl{0};
  std::int64_t max_bytes = -1;
  std::int32_t max_value_bytes = -1;
};

struct Entry {
  std::string value;
  std::uint64_t revision = 0;
};

class Bucket {
 public:
  // Opens `config.name`, creating it with `config` when it does not
  // exist. Throws BusError.
  static Bucket open_or_create(Connection& c, const BucketConfig& config);
  // Opens an existing bucket; nullopt when there is none. Throws BusError
  // on anything else.
  static std::optional<Bucket> open(Connection& c, const std::string& name);
  Bucket(Bucket&&) noexcept;
  Bucket& operator=(Bucket&&) noexcept;
  ~Bucket();

  // The current value, or nullopt when the key is absent or deleted.
  std::optional<Entry> get(const std::string& key);
  // Writes unconditionally; returns the revision.
  std::uint64_t put(const std::string& key, const std::string& value);
  // Writes only if the key is absent (or deleted or expired); nullopt when
  // it exists.
  std::optional<std::uint64_t> create(const std::string& key, const std::string& value);
  // Writes only if the key's revision is still `last`; nullopt when another
  // writer got there first.
  std::optional<std::uint64_t> update(const std::string& key, const std::string& value, std::uint64_t last);
  void erase(const std::string& key);
  // Every live key (no deleted ones).
  std::vector<std::string> keys();

 private:
  Bucket() = default;
  __kvStore* kv_ = nullptr;
  std::string name_;
};

}  // namespace isostream::bus
