// kv.cpp: JetStream key-value buckets through libnats (kv.hpp).
#include "isostream/bus/kv.hpp"

#include <nats/nats.h>

#include "status.hpp"

#include <cstring>
#include <utility>

namespace isostream::bus {

namespace {
using detail::fail;

// A compare-and-set that lost: JetStream answers "wrong last sequence".
bool lost_race(natsStatus s) {
  if (s != NATS_ERR) return false;
  const char* last = nats_GetLastError(nullptr);
  return last && std::strstr(last, "wrong last sequence");
}
}  // namespace

Bucket Bucket::open_or_create(Connection& c, const BucketConfig& config) {
  if (auto b = open(c, config.name)) return std::move(*b);
  kvConfig kc;
  kvConfig_Init(&kc);
  kc.Bucket = config.name.c_str();
  kc.History = std::uint8_t(config.history);
  kc.TTL = std::chrono::duration_cast<std::chrono::nanoseconds>(config.ttl).count();
  kc.MaxBytes = config.max_bytes;
  kc.MaxValueSize = config.max_value_bytes;
  kc.Replicas = config.replicas;
  kc.StorageType = js_FileStorage;
  Bucket b;
  b.name_ = config.name;
  if (const natsStatus s = js_CreateKeyValue(&b.kv_, c.jetstream(), &kc); s != NATS_OK) {
    // Another process may have created it meanwhile.
    if (auto again = open(c, config.name)) return std::move(*again);
    fail("bucket " + config.name, s);
  }
  return b;
}

std::optional<Bucket> Bucket::open(Connection& c, const std::string& name) {
  Bucket b;
  b.name_ = name;
  const natsStatus s = js_KeyValue(&b.kv_, c.jetstream(), name.c_str());
  if (s == NATS_NOT_FOUND) return std::nullopt;
  if (s != NATS_OK) fail("bucket " + name, s);
  return b;
}

Bucket::Bucket(Bucket&& o) noexcept : kv_(std::exchange(o.kv_, nullptr)), name_(std::move(o.name_)) {}
Bucket& Bucket::operator=(Bucket&& o) noexcept {
  std::swap(kv_, o.kv_);
  std::swap(name_, o.name_);
  return *this;
}
Bucket::~Bucket() {
  if (kv_) kvStore_Destroy(kv_);
}

std::optional<Entry> Bucket::get(const std::string& key) {
  kvEntry* e = nullptr;
  const natsStatus s = kvStore_Get(&e, kv_, key.c_str());
  if (s == NATS_NOT_FOUND) return std::nullopt;
  if (s != NATS_OK) fail(name_ + "/" + key, s);
  Entry out{std::string(static_cast<const char*>(kvEntry_Value(e)), std::size_t(kvEntry_ValueLen(e))),
            kvEntry_Revision(e)};
  kvEntry_Destroy(e);
  return out;
}

std::uint64_t Bucket::put(const std::string& key, const std::string& value) {
  std::uint64_t rev = 0;
  if (const natsStatus s = kvStore_Put(&rev, kv_, key.c_str(), value.data(), int(value.size())); s != NATS_OK)
    fail("put " + name_ + "/" + key, s);
  return rev;
}

std::optional<std::uint64_t> Bucket::create(const std::string& key, const std::string& value) {
  std::uint64_t rev = 0;
  const natsStatus s = kvStore_Create(&rev, kv_, key.c_str(), value.data(), int(value.size()));
  if (s == NATS_OK) return rev;
  if (lost_race(s)) return std::nullopt;
  fail("create " + name_ + "/" + key, s);
}

std::optional<std::uint64_t> Bucket::update(const std::string& key, const std::string& value, std::uint64_t last) {
  std::uint64_t rev = 0;
  const natsStatus s = kvStore_Update(&rev, kv_, key.c_str(), value.data(), int(value.size()), last);
  if (s == NATS_OK) return rev;
  if (lost_race(s)) return std::nullopt;
  fail("update " + name_ + "/" + key, s);
}

void Bucket::erase(const std::string& key) {
  if (const natsStatus s = kvStore_Delete(kv_, key.c_str()); s != NATS_OK) fail("delete " + name_ + "/" + key, s);
}

std::vector<std::string> Bucket::keys() {
  kvKeysList list{nullptr, 0};
  const natsStatus s = kvStore_Keys(&list, kv_, nullptr);
  std::vector<std::string> out;
  if (s == NATS_NOT_FOUND) return out;
  if (s != NATS_OK) fail("keys of " + name_, s);
  for (int i = 0; i < list.Count; ++i) out.emplace_back(list.Keys[i]);
  kvKeysList_Destroy(&list);
  return out;
}

}  // namespace isostream::bus
