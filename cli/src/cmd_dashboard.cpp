// isostream dashboard: a live browser view of the surface. A Clone
// subscriber (the client library) follows the daemon on this thread; a
// dashboard::WebServer serves the page and streams what changed to every
// browser over WebSocket (dashboard/, protocol in
// docs/PROTOCOL.md "Browser dashboard"). A daemon that is down or restarts
// is waited for and resynced; the page shows the connection state.
#include <signal.h>

#include <nlohmann/json.hpp>

#include <chrono>
#include <cmath>
#include <iostream>
#include <memory>
#include <thread>

#include "bus_options.hpp"
#include "commands.hpp"
#include "isostream/cluster/shard_follower.hpp"
#include "isostream/dashboard/brick_wire.hpp"
#include "isostream/dashboard/web_server.hpp"
#include "isostream/cli/env.hpp"
#include "isostream/subscriber/clone_client.hpp"
#include "isostream/missing.hpp"
#include "isostream/normals.hpp"
#include "isostream/proto/codec.hpp"

namespace isostream::cli {

namespace {
using Clock = std::chrono::steady_clock;

struct DashboardArgs {
  subscriber::CloneOptions clone;
  CurveArgs curve;
  dashboard::WebOptions web;
  double duration = 0;
  bool quiet = false;
  std::size_t max_queue_mib = 64;
  double silence_s = 3;
  BusArgs bus;  // --bus: every shard of a cluster as one surface
};

// A delta carries the daemon's send time and the subscriber's seq after it
// was applied; a brick of a full state carries zeros there.
dashboard::BrickPayload brick_payload(const subscriber::CloneClient& c, const subscriber::BrickKey& key,
                                      std::uint64_t sent_unix_ns, bool delta) {
  const subscriber::StoredBrick* b = c.store().find(key);
  dashboard::BrickStamp s{key.x, key.y, key.z, b ? b->version : 0, double(sent_unix_ns) * 1e-6, c.epoch(),
                          delta ? c.seq() : 0};
  return {key, std::make_shared<const std::string>(dashboard::encode_brick(s, b ? &b->mesh : nullptr)), b == nullptr};
}

std::string state_json(const subscriber::CloneClient& c, bool control, bool connected) {
  const proto::GridInfo& g = c.grid_info();
  nlohmann::json j;
  j["type"] = "state";
  j["connected"] = connected;
  j["epoch"] = std::to_string(c.epoch());  // 64-bit: a string, exact in JavaScript
  j["seq"] = c.seq();
  j["bricks"] = c.store().bricks();
  j["control"] = control;
  j["estimators"] = estimator_names();
  j["grid"] = {{"dims", {g.dims[0], g.dims[1], g.dims[2]}},
               {"spacing", {g.spacing[0], g.spacing[1], g.spacing[2]}},
               {"origin", {g.origin[0], g.origin[1], g.origin[2]}},
               {"isovalue", g.isovalue},
               {"estimator", std::string(estimator_name(g.estimator))},
               {"missing", std::string(missing_policy_name(g.missing))},
               {"brick_size", g.brick_size}};
  return j.dump();
}

void send_state(dashboard::WebServer& web, const subscriber::CloneClient& c, bool control, bool connected) {
  std::vector<dashboard::BrickPayload> all;
  all.reserve(c.store().bricks());
  for (const auto& [key, b] : c.store().all()) all.push_back(brick_payload(c, key, 0, false));
  web.full_state(state_json(c, control, connected), std::move(all));
}

void answer_control(dashboard::WebServer& web, zmq::context_t& ctx, const DashboardArgs& a, const dashboard::ControlAsk& ask) {
  nlohmann::json r{{"type", "control_result"}, {"ok", false}};
  proto::Control c;
  c.isovalue = ask.isovalue;
  if (ask.estimator) {
    c.estimator = parse_estimator(*ask.estimator);
    if (!c.estimator) {
      r["message"] = "unknown estimator " + *ask.estimator;
      return web.reply(ask.session, r.dump());
    }
  }
  try {
    const auto reply = subscriber::send_control(ctx, a.clone.snapshot_endpoint, c, std::chrono::seconds(3), a.clone.curve);
    r["ok"] = reply.ok;
    r["message"] = reply.ok ? "new epoch " + std::to_string(reply.epoch) : "daemon refused: " + reply.error;
  } catch (const std::exception& e) {
    r["message"] = std::string("daemon did not answer: ") + e.what();
  }
  web.reply(ask.session, r.dump());
}

// --bus: the shards' union. A shard's snapshot (its first, a resync, a new
// owner) sends every page the whole union again; deltas go as they come.
// The status names each shard's owner, epoch and seq.
int run_cluster(DashboardArgs a, const sigset_t& mask) {
  auto conn = connect_bus(a.bus, "isostream-dashboard");
  cluster::ClusterConfig config;
  try {
    config = cluster::read_config(conn, a.bus.cluster);
  } catch (const std::runtime_error& e) {
    throw CommandError(e.what());
  }
  dashboard::WebServer web(a.web);
  std::cerr << "dashboard: open http://" << a.web.address.substr(0, a.web.address.rfind(':')) << ":" << web.port()
            << "/ in a browser (cluster \"" << config.array << "\", " << config.shards() << " shards"
            << (a.web.control ? ", Control enabled)" : ", read-only)") << std::endl;
  zmq::context_t ctx(1);
  cluster::ShardFollower f(ctx, conn, config, a.clone);
  const auto t0 = Clock::now();
  auto last_status = t0;
  std::vector<const subscriber::CloneClient*> seen(f.shards().size(), nullptr);
  auto full_state = [&] {
    const subscriber::CloneClient* any = nullptr;
    std::vector<dashboard::BrickPayload> all;
    for (const auto& s : f.shards()) {
      if (!s.client) continue;
      any = any ? any : s.client.get();
      for (const auto& [key, b] : s.client->store().all()) all.push_back(brick_payload(*s.client, key, 0, false));
    }
    if (any) web.full_state(state_json(*any, a.web.control, true), std::move(all));
  };
  while (true) {
    timespec zero{0, 0};
    if (sigtimedwait(&mask, nullptr, &zero) > 0) break;
    if (a.duration > 0 && Clock::now() - t0 >= std::chrono::duration<double>(a.duration)) break;
    f.poll(std::chrono::milliseconds(50));
    bool reset = false;
    std::vector<dashboard::BrickPayload> out;
    for (std::size_t k = 0; k < f.shards().size(); ++k) {
      const auto& s = f.shards()[k];
      if (!s.client) continue;
      auto* c = const_cast<subscriber::CloneClient*>(s.client.get());
      const subscriber::CloneChanges ch = c->take_changes();
      if (ch.reset || seen[k] != c) reset = true;
      seen[k] = c;
      for (const auto& [key, sent] : ch.bricks) out.push_back(brick_payload(*c, key, sent, true));
    }
    if (reset) full_state();
    else if (!out.empty()) web.deltas(std::move(out));
    if (auto ask = web.take_control()) {
      nlohmann::json r{{"type", "control_result"}, {"ok", false}};
      try {
        std::optional<Estimator> e;
        if (ask->estimator) e = parse_estimator(*ask->estimator);
        const auto cfg = cluster::send_cluster_control(conn, config.array, ask->isovalue, e);
        r["ok"] = true;
        r["message"] = "new cluster epoch " + std::to_string(cfg.control_epoch);
      } catch (const std::exception& e) {
        r["message"] = std::string("refused: ") + e.what();
      }
      web.reply(ask->session, r.dump());
    }
    if (Clock::now() - last_status >= std::chrono::seconds(1)) {
      nlohmann::json shards = nlohmann::json::array();
      std::uint64_t seq = 0, epoch = 0;
      for (std::size_t k = 0; k < f.shards().size(); ++k) {
        const auto& s = f.shards()[k];
        shards.push_back({{"shard", k},
                          {"connected", s.client != nullptr},
                          {"owner", s.ad ? s.ad->owner : ""},
                          {"epoch", std::to_string(s.client ? s.client->epoch() : 0)},
                          {"seq", s.client ? s.client->seq() : 0},
                          {"takeovers", s.takeovers}});
        if (s.client) {
          seq += s.client->seq();
          epoch = std::max(epoch, s.client->epoch());
        }
      }
      const auto st = f.stats();
      nlohmann::json j{{"type", "status"},          {"connected", f.bricks() > 0},
                       {"epoch", std::to_string(epoch)}, {"seq", seq},
                       {"bricks", f.bricks()},      {"triangles", f.triangles()},
                       {"resyncs", st.resyncs},     {"gaps", st.gaps},
                       {"lag_ms", st.last_delta_age_s * 1e3},
                       {"shards", shards},          {"settled", f.settled()},
                       {"browsers", web.stats().browsers.load()},
                       {"refused", web.stats().browsers_refused.load() + web.stats().refused_origin.load() +
                                       web.stats().refused_host.load()},
                       {"bad_requests", web.stats().bad_requests.load()}};
      web.status(j.dump());
      last_status = Clock::now();
      if (!a.quiet)
        std::cerr << "dashboard: cluster, bricks " << f.bricks() << ", triangles " << f.triangles() << ", browsers "
                  << web.stats().browsers.load() << "\n";
    }
  }
  std::cerr << "dashboard: stopped" << std::endl;
  return 0;
}

int run(DashboardArgs a) {
  sigset_t mask;
  sigemptyset(&mask);
  sigaddset(&mask, SIGINT);
  sigaddset(&mask, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &mask, nullptr);  // before the web thread starts: it inherits the mask

  a.clone.track_changes = true;
  a.clone.curve = load_curve(a.curve);
  if (!a.bus.urls.empty()) return run_cluster(a, mask);
  dashboard::WebServer web(a.web);
  std::cerr << "dashboard: open http://" << a.web.address.substr(0, a.web.address.rfind(':')) << ":" << web.port()
            << "/ in a browser" << (a.web.control ? " (Control enabled)" : " (read-only)") << std::endl;
  zmq::context_t ctx(1);
  subscriber::CloneClient c(ctx, a.clone);
  bool connected = false;
  const auto t0 = Clock::now();
  auto last_status = t0, retry_at = t0, last_heard = t0;
  std::uint64_t heard = 0;  // messages from the daemon so far (heartbeats, deltas, snapshots)
  std::uint64_t deltas_at_status = 0;
  while (true) {
    timespec zero{0, 0};
    if (sigtimedwait(&mask, nullptr, &zero) > 0) break;
    const auto now = Clock::now();
    if (a.duration > 0 && now - t0 >= std::chrono::duration<double>(a.duration)) break;
    if (!connected && now < retry_at) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    } else {
      try {
        if (!connected) c.sync();
        c.poll(std::chrono::milliseconds(50));
        if (!connected) std::cerr << "dashboard: following the daemon, epoch " << c.epoch() << std::endl;
        connected = true;
      } catch (const std::exception& e) {
        // Down or restarting: say so on the pages and try again shortly.
        if (connected || now == t0) std::cerr << "dashboard: daemon not answering (" << e.what() << "); retrying" << std::endl;
        if (connected) send_state(web, c, a.web.control, false);
        connected = false;
        retry_at = Clock::now() + std::chrono::milliseconds(500);
      }
    }
    // The daemon heartbeats every second: silence means it is gone (the
    // SUB socket alone cannot tell). Say so, then resync until it answers.
    const auto& st = c.stats();
    if (st.heartbeats + st.deltas_applied + st.snapshots != heard) {
      heard = st.heartbeats + st.deltas_applied + st.snapshots;
      last_heard = Clock::now();
    }
    if (connected && Clock::now() - last_heard > std::chrono::duration<double>(a.silence_s)) {
      std::cerr << "dashboard: nothing from the daemon for " << a.silence_s << " s; resyncing" << std::endl;
      connected = false;
      send_state(web, c, a.web.control, false);
    }
    const subscriber::CloneChanges ch = c.take_changes();
    if (ch.reset) {
      send_state(web, c, a.web.control, connected);
    } else if (!ch.bricks.empty()) {
      std::vector<dashboard::BrickPayload> out;
      out.reserve(ch.bricks.size());
      for (const auto& [key, sent] : ch.bricks) out.push_back(brick_payload(c, key, sent, true));
      web.deltas(std::move(out));
    }
    if (auto ask = web.take_control()) answer_control(web, ctx, a, *ask);
    if (Clock::now() - last_status >= std::chrono::seconds(1)) {
      const auto& s = c.stats();
      const double dt = std::chrono::duration<double>(Clock::now() - last_status).count();
      nlohmann::json j{{"type", "status"},
                       {"connected", connected},
                       {"epoch", std::to_string(c.epoch())},
                       {"seq", c.seq()},
                       {"daemon_seq", s.daemon_seq},
                       {"bricks", c.store().bricks()},
                       {"triangles", c.store().triangles()},
                       {"vertices", c.store().vertices()},
                       {"deltas_per_s", double(s.deltas_applied - deltas_at_status) / dt},
                       {"lag_ms", s.last_delta_age_s * 1e3},
                       {"resyncs", s.resyncs},
                       {"gaps", s.gaps},
                       {"browsers", web.stats().browsers.load()},
                       {"full_states", web.stats().full_states.load()},
                       {"overflows", web.stats().overflows.load()},
                       {"refused", web.stats().browsers_refused.load() + web.stats().refused_origin.load() +
                                       web.stats().refused_host.load()},
                       {"bad_requests", web.stats().bad_requests.load()}};
      web.status(j.dump());
      deltas_at_status = s.deltas_applied;
      last_status = Clock::now();
      if (!a.quiet)
        std::cerr << "dashboard: " << (connected ? "connected" : "waiting for the daemon") << ", seq " << c.seq()
                  << ", bricks " << c.store().bricks() << ", triangles " << c.store().triangles() << ", browsers "
                  << web.stats().browsers.load() << "\n";
    }
  }
  std::cerr << "dashboard: stopped" << std::endl;
  return 0;
}
}  // namespace

void add_dashboard(CLI::App& app) {
  auto a = std::make_shared<DashboardArgs>();
  a->clone.snapshot_timeout = std::chrono::milliseconds(2000);
  CLI::App* cmd = app.add_subcommand("dashboard", "serve a live 3D view of the surface to web browsers");
  cmd->footer(
      "Example:\n"
      "  isostream dashboard --publish tcp://127.0.0.1:5557 --snapshot tcp://127.0.0.1:5556 \\\n"
      "      --http 127.0.0.1:8080 --daemon-metrics http://127.0.0.1:9100/metrics\n"
      "  isostream dashboard --bus nats://h1:4222,nats://h2:4222 --http 127.0.0.1:8080 --control\n"
      "then open http://127.0.0.1:8080/ in a browser.");
  cmd->add_option("--publish", a->clone.publish_endpoint, "daemon PUB endpoint")->capture_default_str();
  cmd->add_option("--snapshot", a->clone.snapshot_endpoint, "daemon snapshot/control endpoint")->capture_default_str();
  cmd->add_option("--http", a->web.address, "HOST:PORT the page is served on (port 0 = any free one)")->capture_default_str();
  cmd->add_option("--daemon-metrics", a->web.daemon_metrics_url,
                  "the daemon's /metrics URL, read once a second for the page's status panel (empty = not shown)");
  cmd->add_flag("--control", a->web.control,
                "let pages change the isovalue and estimator (Control); without it the page is read-only");
  cmd->add_option("--allow-origin", a->web.allow_origins,
                  "another origin (http(s)://HOST[:PORT]) whose pages may open the WebSocket, repeatable; '*' = any. "
                  "Default: only this dashboard's own page")
      ->take_all();
  cmd->add_option("--allow-host", a->web.allow_hosts,
                  "a name the dashboard may be reached by besides IP addresses, localhost and the --http host "
                  "(requests naming another host are refused: DNS rebinding), repeatable")
      ->take_all();
  cmd->add_option("--three-dir", a->web.three_dir, "folder of Debian's libjs-three")->capture_default_str();
  cmd->add_option("--max-browsers", a->web.max_browsers, "WebSocket sessions at once")->capture_default_str()->check(CLI::Range(1, 10000));
  cmd->add_option("--max-queue-mib", a->max_queue_mib, "MiB of deltas queued per browser before it gets a fresh full state instead")
      ->capture_default_str()
      ->check(CLI::Range(1, 4096));
  cmd->add_option("--snapshot-timeout-ms", a->clone.snapshot_timeout, "wait this long for a snapshot");
  add_curve_options(cmd, a->curve);  // with --control, the key must be an operator's
  cmd->add_option("--silence-s", a->silence_s, "no heartbeat from the daemon this long = not answering (resync)")
      ->capture_default_str()
      ->check(CLI::Range(0.5, 3600.0));
  cmd->add_option("--duration", a->duration, "exit after this many seconds (0 = run until SIGINT/SIGTERM)");
  cmd->add_flag("--quiet", a->quiet, "no status line each second");
  add_bus_options(cmd, a->bus, false);
  env_from_option_names(*cmd, "ISOSTREAM_DASHBOARD_");
  cmd->callback([a] {
    a->web.max_queue_bytes = a->max_queue_mib << 20;
    const int rc = run(*a);
    if (rc != 0) std::exit(rc);
  });
}

}  // namespace isostream::cli
