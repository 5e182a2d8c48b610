// lease.hpp: shard ownership as a lease in the "<array>-leases" bucket,
// whose entries expire lease_ms after they were last written. The owner
// renews well inside that (every lease_ms / 3) with a compare-and-set on
// the revision it wrote last, so a renewal after someone else took the
// lease fails instead of stealing it back; a standby takes a lapsed lease
// with create(), which only an absent (expired) key allows.
#pragma once
#include <chrono>
#include <cstdint>
#include <optional>
#include <string>

#include "isostream/bus/kv.hpp"

namespace isostream::cluster {

class Lease {
 public:
  // Tries once to take `key` for `owner`. nullopt when someone holds it.
  // Throws bus::BusError.
  static std::optional<Lease> try_take(bus::Bucket& bucket, const std::string& key, const std::string& owner);
  // Renews; false when the lease was lost (it lapsed and another took it).
  // Throws bus::BusError when the bus does not answer.
  bool renew(bus::Bucket& bucket);
  // Gives it up (a clean stop), so a standby need not wait for it to lapse.
  void release(bus::Bucket& bucket);

  const std::string& key() const { return key_; }
  const std::string& owner() const { return owner_; }
  std::uint64_t revision() const { return revision_; }

 private:
  std::string key_, owner_;
  std::uint64_t revision_ = 0;
};

// A name for this process as a lease owner: host, pid and start time.
std::string owner_name();

}  // namespace isostream::cluster
