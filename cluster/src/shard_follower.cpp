// shard_follower.cpp: one Clone client per advertised shard (shard_follower.hpp).
#include "isostream/cluster/shard_follower.hpp"
#include <thread>

namespace isostream::cluster {

using Clock = std::chrono::steady_clock;

ShardFollower::ShardFollower(zmq::context_t& ctx, bus::Connection& c, ClusterConfig config,
                             subscriber::CloneOptions base)
    : ctx_(ctx), conn_(c), config_(std::move(config)), names_{config_.array}, base_(std::move(base)),
      shards_(std::size_t(config_.shards())) {}

void ShardFollower::connect(int k) {
  FollowerShard& s = shards_[std::size_t(k)];
  subscriber::CloneOptions o = base_;
  o.publish_endpoint = s.ad->publish;
  o.snapshot_endpoint = s.ad->snapshot;
  auto client = std::make_unique<subscriber::CloneClient>(ctx_, o);
  client->sync();  // throws SnapshotTimeout: the caller retries at the next refresh
  s.client = std::move(client);
}

void ShardFollower::refresh_ads() {
  next_refresh_ = Clock::now() + std::chrono::seconds(1);
  std::vector<std::optional<ShardAd>> ads;
  try {
    ads = read_ads(conn_, names_, config_.shards());
  } catch (const bus::BusError&) {
    return;  // the bus is away: keep following what we have
  }
  for (int k = 0; k < config_.shards(); ++k) {
    FollowerShard& s = shards_[std::size_t(k)];
    const auto& ad = ads[std::size_t(k)];
    if (!ad) continue;
    const bool moved = !s.ad || s.ad->owner != ad->owner || s.ad->publish != ad->publish;
    if (moved && s.ad) ++s.takeovers;
    if (moved || !s.client) {
      s.ad = ad;
      s.client.reset();
      try {
        connect(k);
      } catch (const std::exception&) {
        // Not answering yet (a standby still rebuilding): next refresh.
      }
    } else {
      s.ad = ad;  // same owner, maybe a new epoch: the client follows it itself
    }
  }
}

void ShardFollower::sync(std::chrono::milliseconds timeout) {
  const auto until = Clock::now() + timeout;
  while (true) {
    refresh_ads();
    std::string missing;
    for (int k = 0; k < config_.shards(); ++k)
      if (!shards_[std::size_t(k)].client) missing += (missing.empty() ? "" : ", ") + std::to_string(k);
    if (missing.empty()) return;
    if (Clock::now() >= until)
      throw std::runtime_error("cluster \"" + config_.array + "\": shard(s) " + missing +
                               " not advertised or not answering a snapshot within " +
                               std::to_string(timeout.count()) + " ms");
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
}

std::size_t ShardFollower::poll(std::chrono::milliseconds timeout) {
  if (Clock::now() >= next_refresh_) refresh_ads();
  int live = 0;
  for (const auto& s : shards_) live += s.client != nullptr;
  if (live == 0) {
    std::this_thread::sleep_for(timeout);
    return 0;
  }
  const auto each = std::max(std::chrono::milliseconds(1), timeout / live);
  std::size_t n = 0;
  for (auto& s : shards_)
    if (s.client) {
      try {
        n += s.client->poll(each);
      } catch (const std::exception&) {
        s.client.reset();  // its daemon is gone: the next refresh reconnects
      }
    }
  return n;
}

Mesh ShardFollower::merged() const {
  std::vector<const subscriber::MeshStore*> stores;
  for (const auto& s : shards_)
    if (s.client) stores.push_back(&s.client->store());
  return subscriber::MeshStore::merged(stores);
}

std::size_t ShardFollower::bricks() const {
  std::size_t n = 0;
  for (const auto& s : shards_)
    if (s.client) n += s.client->store().bricks();
  return n;
}

std::size_t ShardFollower::triangles() const {
  std::size_t n = 0;
  for (const auto& s : shards_)
    if (s.client) n += s.client->store().triangles();
  return n;
}

bool ShardFollower::settled() const {
  for (const auto& s : shards_)
    if (!s.ad || s.ad->epoch < config_.control_epoch) return false;
  return true;
}

subscriber::CloneStats ShardFollower::stats() const {
  subscriber::CloneStats t;
  for (const auto& s : shards_) {
    if (!s.client) continue;
    const auto& c = s.client->stats();
    t.deltas_applied += c.deltas_applied;
    t.deltas_skipped += c.deltas_skipped;
    t.snapshots += c.snapshots;
    t.resyncs += c.resyncs;
    t.gaps += c.gaps;
    t.epoch_changes += c.epoch_changes;
    t.heartbeats += c.heartbeats;
    t.last_delta_age_s = std::max(t.last_delta_age_s, c.last_delta_age_s);
  }
  return t;
}

}  // namespace isostream::cluster
