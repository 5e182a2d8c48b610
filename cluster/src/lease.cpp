// lease.cpp: take, renew and release a shard lease (lease.hpp).
#include "isostream/cluster/lease.hpp"

#include <unistd.h>

#include <chrono>

namespace isostream::cluster {

std::optional<Lease> Lease::try_take(bus::Bucket& bucket, const std::string& key, const std::string& owner) {
  const auto rev = bucket.create(key, owner);
  if (!rev) return std::nullopt;
  Lease l;
  l.key_ = key;
  l.owner_ = owner;
  l.revision_ = *rev;
  return l;
}

bool Lease::renew(bus::Bucket& bucket) {
  const auto rev = bucket.update(key_, owner_, revision_);
  if (!rev) return false;
  revision_ = *rev;
  return true;
}

void Lease::release(bus::Bucket& bucket) {
  // Only if it is still ours: an update on our revision first proves it.
  if (renew(bucket)) bucket.erase(key_);
}

std::string owner_name() {
  char host[256] = {0};
  gethostname(host, sizeof host - 1);
  const auto t = std::chrono::duration_cast<std::chrono::milliseconds>(
                     std::chrono::system_clock::now().time_since_epoch()).count();
  return std::string(host) + ":" + std::to_string(getpid()) + ":" + std::to_string(t);
}

}  // namespace isostream::cluster
