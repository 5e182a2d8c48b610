// isostream watch: a monitoring dashboard. Follows the mesh stream with the
// Clone client, keeps the live surface, writes PLY / GLB / PNG on an interval
// and at exit, shows a status line, and gives up loudly when it keeps
// falling behind (more than --max-resyncs resyncs in --resync-window s).
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>

#include "bus_options.hpp"
#include "commands.hpp"
#include "isostream/cluster/shard_follower.hpp"
#include "isostream/cli/env.hpp"
#include "isostream/subscriber/clone_client.hpp"
#include "isostream/io/mesh_io.hpp"
#include "isostream/io/render.hpp"

namespace isostream::cli {

namespace {
using Clock = std::chrono::steady_clock;

struct WatchArgs {
  subscriber::CloneOptions clone;
  CurveArgs curve;
  std::string out_dir = "out";
  std::string name = "surface";
  bool ply = true, glb = true, png = true;
  double interval = 5;
  double duration = 0;
  double idle_exit = 0;
  int max_resyncs = 5;
  double resync_window = 30;
  RenderOptions render;
  bool quiet = false;
  BusArgs bus;  // --bus: follow every shard of a cluster as one surface
};

void write_outputs(const WatchArgs& a, const Mesh& m) {
  std::filesystem::create_directories(a.out_dir);
  const std::string base = (std::filesystem::path(a.out_dir) / a.name).string();
  // Write to a temporary name and rename, so a reader never sees half a file.
  auto atomic = [](const std::string& path, auto&& writer) {
    const std::string tmp = path + ".tmp";
    writer(tmp);
    std::filesystem::rename(tmp, path);
  };
  if (a.ply) atomic(base + ".ply", [&](const std::string& p) { write_ply(m, p); });
  if (a.glb) atomic(base + ".glb", [&](const std::string& p) { write_glb(m, p); });
  if (a.png) atomic(base + ".png", [&](const std::string& p) { write_png(render_mesh(m, a.render), p); });
}

void print_written(const WatchArgs& a) {
  const std::string base = (std::filesystem::path(a.out_dir) / a.name).string();
  std::cerr << "watch: wrote";
  if (a.ply) std::cerr << " " << base << ".ply";
  if (a.glb) std::cerr << " " << base << ".glb";
  if (a.png) std::cerr << " " << base << ".png";
  std::cerr << "\n";
}

// --bus: the cluster's shards as one surface (cluster/shard_follower.hpp).
int run_cluster(const WatchArgs& a, const sigset_t& mask) {
  auto conn = connect_bus(a.bus, "isostream-watch");
  cluster::ClusterConfig config;
  try {
    config = cluster::read_config(conn, a.bus.cluster);
  } catch (const std::runtime_error& e) {
    throw CommandError(e.what());
  }
  subscriber::CloneOptions co = a.clone;
  co.curve = load_curve(a.curve);
  zmq::context_t ctx(1);
  cluster::ShardFollower f(ctx, conn, config, co);
  try {
    f.sync(std::chrono::milliseconds(std::max<long>(co.snapshot_timeout.count(), 5000)));
  } catch (const std::runtime_error& e) {
    throw CommandError(e.what());
  }
  const auto t0 = Clock::now();
  auto last_write = t0, last_status = t0, last_delta = t0;
  const bool tty = isatty(STDERR_FILENO);
  while (true) {
    if (f.poll(std::chrono::milliseconds(100)) > 0) last_delta = Clock::now();
    const auto now = Clock::now();
    timespec zero{0, 0};
    if (sigtimedwait(&mask, nullptr, &zero) > 0) break;
    if (a.duration > 0 && now - t0 >= std::chrono::duration<double>(a.duration)) break;
    if (a.idle_exit > 0 && now - last_delta >= std::chrono::duration<double>(a.idle_exit)) break;
    if (a.interval > 0 && now - last_write >= std::chrono::duration<double>(a.interval)) {
      write_outputs(a, f.merged());
      last_write = now;
    }
    if (!a.quiet && now - last_status >= std::chrono::seconds(1)) {
      std::string shards;
      for (std::size_t k = 0; k < f.shards().size(); ++k) {
        const auto& s = f.shards()[k];
        shards += " " + std::to_string(k) + ":" + (s.client ? std::to_string(s.client->seq()) : std::string("down"));
      }
      std::fprintf(stderr, "%sshards%s  bricks %zu  triangles %zu%s%s", tty ? "\r" : "", shards.c_str(), f.bricks(),
                   f.triangles(), f.settled() ? "" : "  (a Control is still switching shards)", tty ? "   " : "\n");
      last_status = now;
    }
  }
  write_outputs(a, f.merged());
  const auto s = f.stats();
  std::uint64_t takeovers = 0;
  for (const auto& sh : f.shards()) takeovers += sh.takeovers;
  if (!a.quiet && tty) std::fprintf(stderr, "\n");
  std::cout << "{\"shards\":" << f.shards().size() << ",\"bricks\":" << f.bricks() << ",\"triangles\":" << f.triangles()
            << ",\"deltas\":" << s.deltas_applied << ",\"snapshots\":" << s.snapshots << ",\"resyncs\":" << s.resyncs
            << ",\"gaps\":" << s.gaps << ",\"epoch_changes\":" << s.epoch_changes << ",\"takeovers\":" << takeovers
            << "}" << std::endl;
  if (!a.quiet) print_written(a);
  return 0;
}

int run(const WatchArgs& a) {
  sigset_t mask;
  sigemptyset(&mask);
  sigaddset(&mask, SIGINT);
  sigaddset(&mask, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &mask, nullptr);
  if (!a.bus.urls.empty()) return run_cluster(a, mask);

  subscriber::CloneOptions co = a.clone;
  co.curve = load_curve(a.curve);
  zmq::context_t ctx(1);
  subscriber::CloneClient c(ctx, co);
  c.sync();
  const auto t0 = Clock::now();
  auto last_write = t0, last_status = t0, last_delta = t0;
  std::uint64_t deltas_at_status = 0;
  int rc = 0;
  const bool tty = isatty(STDERR_FILENO);
  while (true) {
    if (c.poll(std::chrono::milliseconds(100)) > 0) last_delta = Clock::now();
    const auto now = Clock::now();
    timespec zero{0, 0};
    if (sigtimedwait(&mask, nullptr, &zero) > 0) break;
    if (a.duration > 0 && now - t0 >= std::chrono::duration<double>(a.duration)) break;
    if (a.idle_exit > 0 && now - last_delta >= std::chrono::duration<double>(a.idle_exit)) break;
    // Falling behind: too many resyncs within the window.
    const auto& rs = c.resync_times();
    int recent = 0;
    for (auto it = rs.rbegin(); it != rs.rend() && now - *it < std::chrono::duration<double>(a.resync_window); ++it) ++recent;
    if (recent > a.max_resyncs) {
      std::cerr << "\nisostream watch: error: " << recent << " resyncs in the last " << a.resync_window
                << " s: this subscriber cannot keep up with the daemon; giving up\n";
      rc = 3;
      break;
    }
    if (a.interval > 0 && now - last_write >= std::chrono::duration<double>(a.interval)) {
      write_outputs(a, c.store().merged());
      last_write = now;
    }
    if (!a.quiet && now - last_status >= std::chrono::seconds(1)) {
      const auto& s = c.stats();
      const double dt = std::chrono::duration<double>(now - last_status).count();
      std::fprintf(stderr, "%sseq %llu  bricks %zu  vertices %zu  triangles %zu  deltas/s %.1f  lag %llu seq / %.1f ms  resyncs %llu%s",
                   tty ? "\r" : "", (unsigned long long)c.seq(), c.store().bricks(), c.store().vertices(),
                   c.store().triangles(), double(s.deltas_applied - deltas_at_status) / dt,
                   (unsigned long long)(s.daemon_seq > c.seq() ? s.daemon_seq - c.seq() : 0), s.last_delta_age_s * 1e3,
                   (unsigned long long)s.resyncs, tty ? "   " : "\n");
      deltas_at_status = s.deltas_applied;
      last_status = now;
    }
  }
  write_outputs(a, c.store().merged());
  const auto& s = c.stats();
  if (!a.quiet && tty) std::fprintf(stderr, "\n");
  std::cout << "{\"seq\":" << c.seq() << ",\"epoch\":" << c.epoch() << ",\"bricks\":" << c.store().bricks()
            << ",\"triangles\":" << c.store().triangles() << ",\"deltas\":" << s.deltas_applied
            << ",\"snapshots\":" << s.snapshots << ",\"resyncs\":" << s.resyncs << ",\"gaps\":" << s.gaps
            << ",\"epoch_changes\":" << s.epoch_changes << "}" << std::endl;
  if (!a.quiet) print_written(a);
  return rc;
}
}  // namespace

void add_watch(CLI::App& app) {
  auto a = std::make_shared<WatchArgs>();
  CLI::App* cmd = app.add_subcommand("watch", "follow the live surface; write PLY, GLB and PNG; show a status line");
  cmd->footer(
      "Example:\n"
      "  isostream watch --publish tcp://127.0.0.1:5557 --snapshot tcp://127.0.0.1:5556 --out out --interval 5\n"
      "  isostream watch --bus nats://h1:4222,nats://h2:4222 --out out --duration 60\n"
      "Prints a JSON summary on stdout at exit; exit code 3 when it cannot keep up.");
  cmd->add_option("--publish", a->clone.publish_endpoint, "daemon PUB endpoint")->capture_default_str();
  cmd->add_option("--snapshot", a->clone.snapshot_endpoint, "daemon snapshot endpoint")->capture_default_str();
  cmd->add_option("--out", a->out_dir, "output folder")->capture_default_str();
  cmd->add_option("--name", a->name, "output file name without extension")->capture_default_str();
  cmd->add_flag("--ply,!--no-ply", a->ply, "write NAME.ply (default on)");
  cmd->add_flag("--glb,!--no-glb", a->glb, "write NAME.glb (default on)");
  cmd->add_flag("--png,!--no-png", a->png, "render NAME.png (default on)");
  cmd->add_option("--interval", a->interval, "seconds between writes (0 = only at exit)")->capture_default_str();
  cmd->add_option("--duration", a->duration, "exit after this many seconds (0 = run until SIGINT/SIGTERM)");
  cmd->add_option("--idle-exit", a->idle_exit, "exit after this many seconds without a delta (0 = never)");
  cmd->add_option("--max-resyncs", a->max_resyncs, "give up after more resyncs than this within --resync-window")->capture_default_str();
  cmd->add_option("--resync-window", a->resync_window, "seconds")->capture_default_str();
  cmd->add_option("--width", a->render.width, "PNG width")->capture_default_str()->check(CLI::Range(16, 8192));
  cmd->add_option("--height", a->render.height, "PNG height")->capture_default_str()->check(CLI::Range(16, 8192));
  cmd->add_option("--azimuth", a->render.camera.azimuth_deg, "camera azimuth (degrees)")->capture_default_str();
  cmd->add_option("--elevation", a->render.camera.elevation_deg, "camera elevation (degrees)")->capture_default_str();
  cmd->add_option("--zoom", a->render.camera.zoom, "camera zoom")->capture_default_str();
  cmd->add_option("--snapshot-timeout-ms", a->clone.snapshot_timeout, "wait this long for a snapshot");
  add_curve_options(cmd, a->curve);
  cmd->add_option("--rcvhwm", a->clone.rcvhwm, "SUB receive queue, messages")->capture_default_str()->check(CLI::Range(1, 100000000));
  cmd->add_flag("--quiet", a->quiet, "no status line");
  add_bus_options(cmd, a->bus, false);
  env_from_option_names(*cmd, "ISOSTREAM_WATCH_");
  cmd->callback([a] {
    const int rc = run(*a);
    if (rc) throw CLI::RuntimeError(rc);
  });
}

}  // namespace isostream::cli
