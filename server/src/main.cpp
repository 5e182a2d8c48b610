// isostreamd: the long-running mesh daemon, plus `isostreamd probe URL` for
// container healthchecks. Settings: flags > ISOSTREAM_* environment > --config
// file (TOML or INI, CLI11's format) > defaults.
#include <pthread.h>
#include <signal.h>
#include <sys/signalfd.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <cmath>
#include <iostream>
#include <limits>

#include "isostream/cli/env.hpp"
#include "isostream/cli/estimator_options.hpp"
#include "isostream/cli/missing_options.hpp"
#include "isostream/cli/source_options.hpp"
#include "isostream/cluster/shard_daemon.hpp"
#include "isostream/server/daemon.hpp"
#include "isostream/server/http.hpp"
#include "isostream/server/logging.hpp"
#include "isostream/server/sample_blocks.hpp"

namespace {

struct ServeArgs {
  isostream::cli::SourceOptions source;
  std::string init;
  std::vector<double> origin;
  float iso = 0;
  std::string normals = "auto";
  isostream::cli::MissingArgs missing;
  long long hold_ms = 5000;
  int history_frames = isostream::server::kDefaultHistoryFrames;
  isostream::NormalOptions opt;
  isostream::server::DaemonConfig cfg;
  std::string metrics = "127.0.0.1:9100";
  isostream::server::HttpLimits http;
  int brick = 16;
  std::string log_level = "info";
  long long gateway_idle_s = 600;
  long long sender_window_ms = 3000;
  std::size_t ingest_queue_mib = 0;
  isostream::server::StoreOptions store;
  std::string sync = "full";
  int sync_interval_ms = 1000;
  // Cluster mode (cluster/shard_daemon.hpp): the grid and its settings come
  // from the cluster; these say which shard and how to reach the bus.
  std::string bus, bus_user, bus_password, bus_ca, array = "iso", advertise = "127.0.0.1";
  int shard = -1;
  bool standby = false;
};

// The grid the flags describe. geometry_only: a stored state will supply
// the samples, so a --field need not be sampled.
isostream::Grid initial_grid(const ServeArgs& a, bool geometry_only) {
  if (!a.source.field.empty() || !a.init.empty()) {
    isostream::cli::SourceOptions s = a.source;
    s.path = a.init;
    isostream::Grid g = isostream::cli::load_source(s, geometry_only);
    if (a.origin.size() == 3) g.origin = {a.origin[0], a.origin[1], a.origin[2]};
    return g;
  }
  if (a.source.dims.size() != 3)
    throw std::runtime_error("give --field NAME, --init VOLUME, or --dims X Y Z for an empty grid");
  std::array<double, 3> h{1, 1, 1}, o{0, 0, 0};
  if (a.source.spacing.size() == 3) h = {a.source.spacing[0], a.source.spacing[1], a.source.spacing[2]};
  if (a.origin.size() == 3) o = {a.origin[0], a.origin[1], a.origin[2]};
  isostream::Grid g = isostream::make_grid({a.source.dims[0], a.source.dims[1], a.source.dims[2]}, h, o);
  g.valid.assign(g.size(), false);
  std::fill(g.values.begin(), g.values.end(), std::numeric_limits<float>::quiet_NaN());
  return g;
}

// A cluster shard: the bus, not the flags, says what the grid is.
int serve_shard(const ServeArgs& a, int sfd, int hup_fd) {
  if (a.shard < 0 && !a.standby) throw std::runtime_error("--bus needs --shard K or --standby");
  if (a.shard >= 0 && a.standby) throw std::runtime_error("give --shard K or --standby, not both");
  auto log = isostream::server::make_json_logger("isostreamd", a.log_level);
  isostream::cluster::ShardDaemonOptions o;
  o.bus.urls = isostream::bus::parse_bus_urls(a.bus);
  o.bus.name = a.standby ? "isostreamd-standby" : "isostreamd-shard-" + std::to_string(a.shard);
  o.bus.user = a.bus_user;
  o.bus.password = a.bus_password;
  o.bus.tls_ca = a.bus_ca;
  o.array = a.array;
  o.shard = a.standby ? -1 : a.shard;
  o.advertise_host = a.advertise;
  o.daemon = a.cfg;
  o.daemon.sequencer.idle_expiry = std::chrono::seconds(a.gateway_idle_s);
  o.daemon.sequencer.sender_window = std::chrono::milliseconds(a.sender_window_ms);
  o.daemon.ingest_queue_bytes = a.ingest_queue_mib << 20;
  o.store = a.store;
  o.store.sync = a.sync == "periodic" ? isostream::server::SyncMode::Periodic : isostream::server::SyncMode::Full;
  o.sync_interval_ms = a.sync_interval_ms;
  isostream::server::Metrics metrics;
  metrics.bus.shard = std::max(a.shard, 0);
  std::unique_ptr<isostream::server::HttpEndpoint> http;
  if (!a.metrics.empty()) {
    http = std::make_unique<isostream::server::HttpEndpoint>(metrics, a.metrics, a.http);
    log->info("metrics on http://{}/metrics", a.metrics);
  }
  return isostream::cluster::serve_shard(o, sfd, hup_fd, log, metrics);
}

int serve(const ServeArgs& a) {
  // Block the signals before any thread exists (libzmq's I/O threads and the
  // HTTP thread inherit the mask); the event loop reads them from a signalfd.
  sigset_t mask;
  sigemptyset(&mask);
  sigaddset(&mask, SIGINT);
  sigaddset(&mask, SIGTERM);
  sigset_t hup;
  sigemptyset(&hup);
  sigaddset(&hup, SIGHUP);  // reload the allowlists (without CURVE: logged, nothing else)
  sigset_t all = mask;
  sigaddset(&all, SIGHUP);
  pthread_sigmask(SIG_BLOCK, &all, nullptr);
  const int sfd = signalfd(-1, &mask, SFD_CLOEXEC);
  const int hup_fd = signalfd(-1, &hup, SFD_CLOEXEC | SFD_NONBLOCK);
  if (sfd < 0 || hup_fd < 0) throw std::runtime_error("signalfd failed");
  if (!a.bus.empty()) {
    const int rc = serve_shard(a, sfd, hup_fd);
    close(sfd);
    close(hup_fd);
    return rc;
  }

  auto log = isostream::server::make_json_logger("isostreamd", a.log_level);
  isostream::NormalOptions opt = a.opt;
  isostream::cli::finish_estimator_options(opt, a.normals);
  float iso = a.iso;
  if (!std::isfinite(iso)) throw std::runtime_error("--iso must be finite");
  isostream::server::Durability durable;
  isostream::server::RestoredSamples restored;
  if (!a.store.dir.empty()) {
    isostream::server::StoreOptions so = a.store;
    so.sync = a.sync == "periodic" ? isostream::server::SyncMode::Periodic : isostream::server::SyncMode::Full;
    durable.store = std::make_unique<isostream::server::StateStore>(so);
    durable.sync_interval_ms = a.sync_interval_ms;
    durable.restored = durable.store->load();
  }
  isostream::Grid grid = initial_grid(a, durable.restored.has_value());
  if (durable.store) {
    if (durable.restored) {
      // The store's samples, isovalue and estimator (Control may have changed
      // them) replace the flags'; dims, spacing, origin and brick must agree.
      isostream::server::restore_grid(*durable.restored, durable.store->data_file(), a.brick, grid, iso, opt.method, restored);
      log->info("state restored from {} iso={} normals={}", durable.store->data_file(), iso,
                isostream::estimator_name(opt.method));
    } else {
      log->info("state store {} is new", durable.store->data_file());
    }
  }
  log->info("grid dims={}x{}x{} iso={} normals={} missing={} brick={}", grid.dims[0], grid.dims[1], grid.dims[2],
            iso, isostream::estimator_name(opt.method), a.missing.policy, a.brick);
  isostream::server::MissingOptions missing;
  missing.policy = a.missing.parsed();
  missing.estimate_radius = a.missing.radius;
  missing.hold_ms = a.hold_ms;
  missing.history_frames = a.history_frames;
  isostream::server::LiveSurface surface(std::move(grid), iso, opt, a.brick, missing, a.cfg.threads);
  surface.restore_history(restored.histories);
  surface.restore_held(restored.held, std::chrono::duration_cast<std::chrono::milliseconds>(
                                 std::chrono::steady_clock::now().time_since_epoch()).count());
  isostream::server::Metrics metrics;
  std::unique_ptr<isostream::server::HttpEndpoint> http;
  if (!a.metrics.empty()) {
    http = std::make_unique<isostream::server::HttpEndpoint>(metrics, a.metrics, a.http);
    log->info("metrics on http://{}/metrics", a.metrics);
  }
  int rc;
  {
    zmq::context_t ctx(1);
    isostream::server::DaemonConfig cfg = a.cfg;
    cfg.sequencer.idle_expiry = std::chrono::seconds(a.gateway_idle_s);
    cfg.sequencer.sender_window = std::chrono::milliseconds(a.sender_window_ms);
    cfg.ingest_queue_bytes = a.ingest_queue_mib << 20;
    isostream::server::Daemon daemon(ctx, cfg, std::move(surface), log, metrics, std::move(durable));
    rc = daemon.run(sfd, hup_fd);
  }
  close(sfd);
  close(hup_fd);
  return rc;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"isostreamd: keeps a sparse sensor grid and publishes its isosurface as brick mesh deltas"};
  app.set_config("--config", "", "read settings from a TOML/INI file");
  app.footer(
      "Example:\n"
      "  isostreamd --field marschner-lobb --n 128 --iso 0 --frames tcp://*:5558 --publish tcp://*:5557 \\\n"
      "             --snapshot tcp://*:5556 --metrics 0.0.0.0:9100\n"
      "  isostreamd probe http://127.0.0.1:9100/healthz\n"
      "  isostreamd --bus nats://h1:4222,nats://h2:4222,nats://h3:4222 --shard 0 --state-dir /var/lib/isostream\n"
      "Every option can also be set as ISOSTREAM_<NAME> (upper case, '-' as '_'), e.g. ISOSTREAM_ISO=0.5.");
  ServeArgs a;
  app.add_option("--field", a.source.field, "start from a built-in field: " + isostream::cli::field_names());
  app.add_option("--n", a.source.n, "samples along the longest axis of --field")->capture_default_str();
  app.add_option("--init", a.init, "start from a volume file");
  app.add_option("--dims", a.source.dims, "grid dims for an empty start (all samples missing), or of a raw --init")->expected(3);
  app.add_option("--dtype", a.source.dtype, "dtype of a raw --init volume");
  app.add_option("--spacing", a.source.spacing, "grid spacing hx hy hz")->expected(3);
  app.add_option("--origin", a.origin, "grid origin x y z")->expected(3);
  app.add_option("--iso", a.iso, "isovalue")->capture_default_str();
  isostream::cli::add_estimator_options(app, a.opt, a.normals);
  isostream::cli::add_missing_options(app, a.missing, true);
  app.add_option("--hold-ms", a.hold_ms, "--missing hold: how long a dropped-out sample keeps its last value")
      ->capture_default_str()->check(CLI::Range(0LL, 86400000LL));
  app.add_option("--history-frames", a.history_frames,
                 "--missing estimate: for how many frames a dropped-out sample's own history (its last value, "
                 "moved as its neighbours move) enters its estimate; 0 = from its neighbours only")
      ->capture_default_str()->check(CLI::Range(0, int(isostream::kMaxHistoryAge) - 1));
  app.add_option("--frames", a.cfg.frames_endpoint, "PULL endpoint for gateways' frames")->capture_default_str();
  app.add_option("--publish", a.cfg.publish_endpoint, "PUB endpoint for brick deltas")->capture_default_str();
  app.add_option("--snapshot", a.cfg.snapshot_endpoint, "ROUTER endpoint for snapshots and control")->capture_default_str();
  app.add_option("--metrics", a.metrics, "HOST:PORT for /metrics, /healthz, /readyz (empty = off; 0.0.0.0:9100 to serve other machines)")->capture_default_str();
  app.add_option("--curve-secret", a.cfg.security.curve_secret, "the daemon's secret certificate (isostream keygen): CURVE on all three sockets, peers admitted by the --allow-* folders (empty = off)");
  app.add_option("--allow-gateways", a.cfg.security.allow_gateways, "folder of public certificates (NAME.key) that may push frames, each as gateway_id NAME; SIGHUP rereads");
  app.add_option("--allow-subscribers", a.cfg.security.allow_subscribers, "folder of public certificates that may subscribe and take snapshots; SIGHUP rereads");
  app.add_option("--allow-operators", a.cfg.security.allow_operators, "folder of public certificates that may also send Control; SIGHUP rereads");
  app.add_option("--http-max-connections", a.http.max_connections, "open HTTP connections at once; when full the oldest idle one is closed")->capture_default_str()->check(CLI::Range(1, 65536));
  app.add_option("--http-timeout-ms", a.http.request_ms, "an HTTP request must arrive whole (and an idle keep-alive connection is closed) within this")->capture_default_str()->check(CLI::Range(10, 600000));
  app.add_option("--brick", a.brick, "cells per brick edge")->capture_default_str()->check(CLI::Range(1, 1024));
  app.add_option("--tick-ms", a.cfg.tick_ms, "publish pacing: floods are coalesced to at most 1.25 publishes per tick (bursts of 2)")->capture_default_str()->check(CLI::Range(0, 60000));
  app.add_option("--threads", a.cfg.threads, "remesh worker threads")->capture_default_str()->check(CLI::Range(1, 256));
  app.add_option("--pub-hwm", a.cfg.pub_hwm, "PUB send queue per subscriber, messages (a full queue drops: the subscriber resyncs)")->capture_default_str()->check(CLI::Range(1, 100000000));
  app.add_option("--ingest-queue-mib", a.ingest_queue_mib, "frames read and not yet applied, at most this many MiB (then senders wait: backpressure); 0 = 1/16 of this machine's memory, 64-1024 MiB")->capture_default_str()->check(CLI::Range(0, 1 << 20));
  app.add_option("--max-frame-bytes", a.cfg.max_frame_bytes, "largest accepted message part")->capture_default_str()
      ->check(CLI::Range(std::size_t(1024), std::size_t(1) << 30));
  app.add_option("--max-snapshots", a.cfg.max_snapshots, "snapshots streamed at once; more are answered busy")->capture_default_str()->check(CLI::Range(1, 4096));
  app.add_option("--snapshot-chunk", a.cfg.snapshot_chunk, "snapshot messages sent per client per loop pass")->capture_default_str()->check(CLI::Range(1, 100000));
  app.add_option("--snapshot-stall-ms", a.cfg.snapshot_stall_ms, "drop a snapshot whose client takes nothing for this long")->capture_default_str()->check(CLI::Range(100, 600000));
  app.add_option("--snapshot-penalty-ms", a.cfg.snapshot_penalty_ms, "a client whose snapshot stalled is answered busy for this long")->capture_default_str()->check(CLI::Range(0, 3600000));
  app.add_option("--router-hwm", a.cfg.router_hwm, "ROUTER send queue per client, messages")->capture_default_str()->check(CLI::Range(16, 1000000));
  app.add_option("--max-gateways", a.cfg.sequencer.max_streams, "most (gateway, array) streams tracked at once")->capture_default_str()->check(CLI::Range(1, 1000000));
  app.add_option("--max-seq-jump", a.cfg.sequencer.max_seq_jump, "largest accepted frame_seq step (a larger one is rejected, reason seq_jump)")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--sender-window-ms", a.sender_window_ms, "while a stream's sender has sent within this long, frames of another sender (a second gateway with the same id) are refused, reason shared; after it, the next sender takes the stream over (a restarted gateway)")->capture_default_str()->check(CLI::Range(0, 3600000));
  app.add_option("--gateway-idle-s", a.gateway_idle_s, "forget a stream idle this long (its next frame starts it anew)")->capture_default_str();
  app.add_option("--state-dir", a.store.dir, "keep the grid, gateways' frame_seq and settings here (LMDB); restart continues the same epoch and seq (empty = in memory only)");
  app.add_option("--sync", a.sync, "full: fsync every commit (loses nothing); periodic: every --sync-interval-ms (a power loss or OS crash loses up to that much; a process crash nothing)")
      ->capture_default_str()->check(CLI::IsMember({"full", "periodic"}));
  app.add_option("--sync-interval-ms", a.sync_interval_ms, "--sync periodic: how often")->capture_default_str()->check(CLI::Range(10, 60000));
  app.add_option("--restore-grace-ms", a.cfg.restore_grace_ms, "after a restart from --state-dir, wait this long before taking frames (subscribers reconnect meanwhile and need no resync)")->capture_default_str()->check(CLI::Range(0, 60000));
  app.add_flag("--state-reset", a.store.reset, "discard what --state-dir holds and start fresh");
  app.add_option("--state-max-bytes", a.store.max_bytes, "the largest the store may grow (its map size); beyond it commits fail like a full disk")
      ->capture_default_str()->check(CLI::Range(std::uint64_t(1) << 20, std::uint64_t(1) << 44));
  app.add_option("--bus", a.bus, "cluster mode: NATS URLs, comma-separated (nats://h1:4222,nats://h2:4222); the grid and its settings come from `isostream cluster init`");
  app.add_option("--shard", a.shard, "cluster mode: serve shard K (0..N-1)")->check(CLI::Range(0, 65535));
  app.add_flag("--standby", a.standby, "cluster mode: wait, and serve the first shard whose owner is lost");
  app.add_option("--cluster", a.array, "cluster mode: the cluster's name (prefix of its streams and buckets)")->capture_default_str();
  app.add_option("--advertise", a.advertise, "cluster mode: the host subscribers reach this daemon's --publish and --snapshot at")->capture_default_str();
  app.add_option("--bus-user", a.bus_user, "cluster mode: NATS user");
  app.add_option("--bus-password", a.bus_password, "cluster mode: NATS password");
  app.add_option("--bus-ca", a.bus_ca, "cluster mode: CA certificate for tls:// bus URLs");
  app.add_option("--log-level", a.log_level, "trace, debug, info, warn, error")->capture_default_str()
          ->check(CLI::IsMember({"trace", "debug", "info", "warn", "error", "critical", "off"}));

  isostream::cli::env_from_option_names(app, "ISOSTREAM_");

  std::string probe_url = "http://127.0.0.1:9100/healthz";
  int probe_timeout = 2000;
  CLI::App* probe = app.add_subcommand("probe", "exit 0 when GET URL answers 200 (for container healthchecks)");
  probe->add_option("url", probe_url, "URL to check")->capture_default_str();
  probe->footer("Example:\n  isostreamd probe http://127.0.0.1:9100/readyz --timeout-ms 500");
  probe->add_option("--timeout-ms", probe_timeout, "connect and read timeout")->capture_default_str();

  try {
    // Environment before config file; flags still win (see env.hpp).
    std::vector<std::string> args = isostream::cli::args_with_env_first(app, "ISOSTREAM_", argc, argv);
    std::vector<char*> cargs;
    for (auto& s : args) cargs.push_back(s.data());
    app.parse(int(cargs.size()), cargs.data());
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    if (*probe) {
      const int status = isostream::server::http_get_status(probe_url, probe_timeout);
      std::cout << probe_url << " -> " << (status ? std::to_string(status) : "unreachable") << "\n";
      return status == 200 ? 0 : 1;
    }
    return serve(a);
  } catch (const std::exception& e) {
    std::cerr << "isostreamd: error: " << e.what() << "\n";
    return 1;
  }
}
