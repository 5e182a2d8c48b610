// cluster_client.cpp: the cluster's records, from the outside (cluster_client.hpp).
#include "isostream/cluster/cluster_client.hpp"

#include <nlohmann/json.hpp>

#include <chrono>
#include <cmath>

#include "isostream/bus/kv.hpp"

namespace isostream::cluster {

void init_cluster(bus::Connection& c, const ClusterConfig& config, bool replace) {
  const Names names{config.array};
  if (const std::string why = check_token("--array", config.array); !why.empty()) throw std::runtime_error(why);
  if (const std::string why = check_shard_map(config.map); !why.empty()) throw std::runtime_error("shard map: " + why);
  auto cfg = bus::Bucket::open_or_create(c, {names.config_bucket(), config.replicas, 1});
  if (auto old = cfg.get("config")) {
    if (!replace)
      throw std::runtime_error("the cluster \"" + config.array + "\" is initialised already (bucket " +
                               names.config_bucket() + "); --replace deletes it and its frames and starts anew");
    const ClusterConfig before = decode_config(old->value);
    for (int k = 0; k < before.shards(); ++k) {
      try {
        c.delete_consumer(names.stream(k), names.durable(k));
      } catch (const bus::BusError&) {
      }
    }
  }
  for (int k = 0; k < config.shards(); ++k)
    c.ensure_stream({names.stream(k), {names.frames_filter(k)}, config.replicas, config.stream_max_bytes,
                     std::chrono::seconds(120)});
  (void)bus::Bucket::open_or_create(c, {names.lease_bucket(), config.replicas, 1,
                                        std::chrono::milliseconds(config.lease_ms)});
  (void)bus::Bucket::open_or_create(c, {names.shard_bucket(), config.replicas, 1});
  cfg.put("config", encode_config(config));
}

ClusterConfig read_config(bus::Connection& c, const std::string& array) {
  const Names names{array};
  auto b = bus::Bucket::open(c, names.config_bucket());
  std::optional<bus::Entry> e;
  if (b) e = b->get("config");
  if (!e)
    throw std::runtime_error("no cluster \"" + array + "\" on the bus (no config in bucket " + names.config_bucket() +
                             "): run `isostream cluster init` first");
  return decode_config(e->value);
}

ClusterConfig send_cluster_control(bus::Connection& c, const std::string& array, std::optional<float> iso,
                                   std::optional<Estimator> estimator) {
  if (iso && !std::isfinite(*iso)) throw std::runtime_error("--iso must be finite");
  const Names names{array};
  auto b = bus::Bucket::open(c, names.config_bucket());
  for (int attempt = 0; attempt < 10; ++attempt) {
    std::optional<bus::Entry> e;
    if (b) e = b->get("config");
    if (!e) throw std::runtime_error("no cluster \"" + array + "\" on the bus: run `isostream cluster init` first");
    ClusterConfig cfg = decode_config(e->value);
    if (iso) cfg.iso = *iso;
    if (estimator) cfg.estimator = *estimator;
    const auto now = std::uint64_t(std::chrono::duration_cast<std::chrono::nanoseconds>(
                                       std::chrono::system_clock::now().time_since_epoch()).count());
    cfg.control_epoch = std::max(now, cfg.control_epoch + 1);
    if (b->update("config", encode_config(cfg), e->revision)) return cfg;
  }
  throw std::runtime_error("the cluster config kept changing under this Control; try again");
}

std::string encode_ad(const ShardAd& ad) {
  return nlohmann::json{{"shard", ad.shard},
                        {"owner", ad.owner},
                        {"publish", ad.publish},
                        {"snapshot", ad.snapshot},
                        {"epoch", ad.epoch},
                        {"since_unix_ms", ad.since_unix_ms}}
      .dump();
}

std::optional<ShardAd> decode_ad(const std::string& text) {
  try {
    const auto j = nlohmann::json::parse(text);
    ShardAd ad;
    ad.shard = j.at("shard").get<int>();
    ad.owner = j.at("owner").get<std::string>();
    ad.publish = j.at("publish").get<std::string>();
    ad.snapshot = j.at("snapshot").get<std::string>();
    ad.epoch = j.value("epoch", std::uint64_t(0));
    ad.since_unix_ms = j.value("since_unix_ms", std::int64_t(0));
    return ad;
  } catch (const std::exception&) {
    return std::nullopt;
  }
}

std::vector<std::optional<ShardAd>> read_ads(bus::Connection& c, const Names& names, int shards) {
  std::vector<std::optional<ShardAd>> out(static_cast<std::size_t>(shards));
  auto b = bus::Bucket::open(c, names.shard_bucket());
  if (!b) return out;
  for (int k = 0; k < shards; ++k)
    if (auto e = b->get(names.lease_key(k)))
      if (auto ad = decode_ad(e->value)) {
        ad->revision = e->revision;
        if (ad->shard == k) out[std::size_t(k)] = std::move(ad);
      }
  return out;
}

std::vector<ShardStatus> read_status(bus::Connection& c, const ClusterConfig& config) {
  const Names names{config.array};
  std::vector<ShardStatus> out;
  auto leases = bus::Bucket::open(c, names.lease_bucket());
  const auto ads = read_ads(c, names, config.shards());
  for (int k = 0; k < config.shards(); ++k) {
    ShardStatus s;
    s.shard = k;
    if (leases)
      if (auto e = leases->get(names.lease_key(k))) s.lease_owner = e->value;
    s.ad = ads[std::size_t(k)];
    // A stream or consumer whose leader is being elected (a node lost)
    // does not answer for a moment: its figures are unknown, not an error.
    try {
      const auto st = c.stream_state(names.stream(k));
      s.stream_messages = st.messages;
      s.stream_bytes = st.bytes;
      s.stream_last_seq = st.last_seq;
      s.stream_known = true;
      s.consumer = c.consumer_state(names.stream(k), names.durable(k));
    } catch (const bus::BusError& e) {
      s.unknown_why = e.what();
    }
    out.push_back(std::move(s));
  }
  return out;
}

}  // namespace isostream::cluster
