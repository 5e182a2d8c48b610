// shard_daemon.cpp: from bus URLs to a running shard (shard_daemon.hpp).
#include "isostream/cluster/shard_daemon.hpp"

#include <poll.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <limits>
#include <thread>

#include "isostream/cluster/cluster_config.hpp"
#include "isostream/cluster/lease.hpp"
#include "isostream/cluster/shard_surface.hpp"
#include "isostream/cluster/shard_transport.hpp"
#include "isostream/fields.hpp"
#include "isostream/server/daemon.hpp"
#include "isostream/server/sample_blocks.hpp"

namespace isostream::cluster {

namespace {
using Clock = std::chrono::steady_clock;

// Sleeps `d` unless stop_fd becomes readable; true when it did.
bool stopped_during(int stop_fd, std::chrono::milliseconds d) {
  pollfd p{stop_fd, POLLIN, 0};
  return ::poll(&p, 1, int(d.count())) > 0;
}

// Something to do until it succeeds, with backoff from 100 ms to 5 s and a
// log line per failure; nullopt when stop_fd fired first.
template <class F>
auto with_retry(int stop_fd, const std::shared_ptr<spdlog::logger>& log, const char* what, F&& f)
    -> std::optional<decltype(f())> {
  auto backoff = std::chrono::milliseconds(100);
  while (true) {
    try {
      return f();
    } catch (const bus::BusError& e) {
      log->warn("{}: {}; retrying in {} ms", what, e.what(), backoff.count());
    }
    if (stopped_during(stop_fd, backoff)) return std::nullopt;
    backoff = std::min(backoff * 2, std::chrono::milliseconds(5000));
  }
}

// The shard's starting samples over its window: the config's field, sampled
// at whole-grid positions (the bits a whole-grid sample_field gives), or
// every sample missing.
Grid starting_window(const ClusterConfig& c, const PointBox& box) {
  Grid g;
  g.dims = box.size;
  g.spacing = c.spacing;
  g.origin = c.origin;
  g.first = box.lo;
  g.values.assign(g.size(), std::numeric_limits<float>::quiet_NaN());
  g.valid.assign(g.size(), false);
  if (c.field.empty()) return g;
  const auto f = parse_field(c.field);
  if (!f) throw std::runtime_error("cluster config names an unknown field '" + c.field + "'");
  for (int k = 0; k < g.dims[2]; ++k)
    for (int j = 0; j < g.dims[1]; ++j)
      for (int i = 0; i < g.dims[0]; ++i) {
        const std::size_t p = g.index(i, j, k);
        g.values[p] = float(field_value(*f, g.position(i, j, k)));
        g.valid.set(p, true);
      }
  return g;
}
}  // namespace

int serve_shard(const ShardDaemonOptions& o, int stop_fd, int reload_fd, std::shared_ptr<spdlog::logger> log,
                server::Metrics& metrics) {
  const Names names{o.array};
  metrics.bus.shard = std::max(o.shard, 0);
  log->info("bus {}: connecting", o.bus.urls.empty() ? "" : o.bus.urls.front());
  auto conn = with_retry(stop_fd, log, "bus", [&] { return bus::Connection::open(o.bus); });
  if (!conn) return 0;
  metrics.bus.connected = true;
  log->info("bus connected to {}", conn->server());

  // The config, once `isostream cluster init` has written it.
  std::optional<ClusterConfig> config;
  for (bool said = false; !config;) {
    auto text = with_retry(stop_fd, log, "config", [&]() -> std::optional<std::string> {
      auto b = bus::Bucket::open(*conn, names.config_bucket());
      if (!b) return std::nullopt;
      auto e = b->get("config");
      return e ? std::optional<std::string>(e->value) : std::nullopt;
    });
    if (!text) return 0;
    if (*text) {
      config = decode_config(**text);
      break;
    }
    if (!said) log->info("no cluster config in bucket {} yet: waiting for `isostream cluster init`", names.config_bucket());
    said = true;
    if (stopped_during(stop_fd, std::chrono::milliseconds(500))) return 0;
  }
  if (o.shard >= config->shards())
    throw std::runtime_error("--shard " + std::to_string(o.shard) + ": the cluster has " +
                             std::to_string(config->shards()) + " shards (0.." + std::to_string(config->shards() - 1) + ")");

  // The lease: shard K's, or (standby) the first that lapses.
  auto leases = with_retry(stop_fd, log, "lease bucket", [&] {
    return bus::Bucket::open_or_create(*conn, {names.lease_bucket(), config->replicas, 1,
                                               std::chrono::milliseconds(config->lease_ms)});
  });
  if (!leases) return 0;
  const std::string owner = owner_name();
  if (o.shard < 0) {
    // A standby started with the shards' own daemons would otherwise race
    // them for leases nobody has held yet: it waits two lease times first.
    log->info("standby: letting the shards' own daemons take their leases first ({} ms)", 2 * config->lease_ms);
    if (stopped_during(stop_fd, std::chrono::milliseconds(2 * config->lease_ms))) return 0;
  }
  std::optional<Lease> lease;
  int shard = o.shard;
  for (bool said = false; !lease;) {
    auto got = with_retry(stop_fd, log, "lease", [&]() -> std::optional<std::pair<int, Lease>> {
      for (int k = 0; k < config->shards(); ++k) {
        if (o.shard >= 0 && k != o.shard) continue;
        if (auto l = Lease::try_take(*leases, names.lease_key(k), owner)) return std::make_pair(k, *l);
      }
      return std::nullopt;
    });
    if (!got) return 0;
    if (*got) {
      shard = (*got)->first;
      lease = (*got)->second;
      break;
    }
    if (!said)
      log->info(o.shard >= 0 ? "shard " + std::to_string(o.shard) + " is held by another daemon: waiting for its lease to lapse"
                             : std::string("standby: every shard is served; waiting for a lease to lapse"));
    said = true;
    if (stopped_during(stop_fd, std::chrono::milliseconds(std::max(100, config->lease_ms / 6)))) return 0;
  }
  ++metrics.bus.lease_takeovers;
  metrics.bus.shard = shard;
  log->info("lease {} taken by {}", names.lease_key(shard), owner);

  // The window and its samples: the state directory's, else the start.
  const ShardMap& map = config->map;
  const int ghost = ghost_bricks(map, config->missing);
  const PointBox box = shard_window(map, shard, ghost);
  server::Durability durable;
  server::RestoredSamples restored;
  float iso = config->iso;
  NormalOptions opt;
  opt.method = config->estimator;
  Grid grid = starting_window(*config, box);
  if (!o.store.dir.empty()) {
    server::StoreOptions so = o.store;
    so.dir = (std::filesystem::path(o.store.dir) / ("shard-" + std::to_string(shard))).string();
    durable.store = std::make_unique<server::StateStore>(so);
    durable.sync_interval_ms = o.sync_interval_ms;
    durable.restored = durable.store->load();
    if (durable.restored) {
      server::restore_grid(*durable.restored, durable.store->data_file(), map.brick, grid, iso, opt.method, restored,
                           &config->dims);
      log->info("shard {} restored from {} at stream sequence {}", shard, durable.store->data_file(),
                durable.restored->bus_seq);
    }
  }
  const std::uint64_t applied = durable.restored ? durable.restored->bus_seq : 0;
  log->info("shard {} of {}: bricks {}..{} of {}x{}x{}, window {}x{}x{} at ({}, {}, {}), ghost {} brick(s)", shard,
            config->shards(), map.shards[std::size_t(shard)].lo[0], map.shards[std::size_t(shard)].hi[0], map.dims[0],
            map.dims[1], map.dims[2], box.size[0], box.size[1], box.size[2], box.lo[0], box.lo[1], box.lo[2], ghost);
  const bool missed_control = durable.restored && (iso != config->iso || opt.method != config->estimator);
  server::LiveSurface surface(std::move(grid), iso, opt, map.brick, config->missing, o.daemon.threads);
  const BrickRange owned = owned_in_window(map, shard, ghost);
  surface.extract_only(owned.lo, owned.hi);
  surface.restore_history(restored.histories);
  surface.restore_held(restored.held, std::chrono::duration_cast<std::chrono::milliseconds>(
                                 Clock::now().time_since_epoch()).count());

  server::DaemonConfig cfg = o.daemon;
  cfg.window = cluster::grid_window(map, shard, ghost);
  cfg.frames_endpoint = "inproc://isostream-shard-frames";  // frames come from the bus
  ShardTransportOptions to;
  to.bus = o.bus;
  to.names = names;
  to.shard = shard;
  to.applied_seq = applied;
  // A shard restored from its state directory with other settings than the
  // config's missed a Control while it was down: the fetcher hands it the
  // config's at once.
  to.control_epoch = missed_control ? 0 : config->control_epoch;
  to.lease_ms = config->lease_ms;
  to.advertise_host = o.advertise_host;
  zmq::context_t ctx(1);
  int rc;
  {
    server::Daemon daemon(std::make_unique<ShardTransport>(ctx, cfg, log, metrics, to, *lease), cfg, std::move(surface),
                          log, metrics, std::move(durable));
    rc = daemon.run(stop_fd, reload_fd);
  }
  return rc;
}

}  // namespace isostream::cluster
