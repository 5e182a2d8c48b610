// cluster_bench.cpp: the cluster section of isostream-bench (cluster_bench.hpp).
#include "cluster_bench.hpp"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "isostream/bus/bus.hpp"
#include "isostream/bus/kv.hpp"
#include "isostream/bus/publisher.hpp"
#include "isostream/cluster/bus_gateway.hpp"
#include "isostream/cluster/cluster_client.hpp"
#include "isostream/cluster/shard_follower.hpp"
#include "isostream/fields.hpp"
#include "isostream/http/server.hpp"
#include "isostream/proto/codec.hpp"

namespace isostream::bench {

namespace {
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

constexpr const char* kNatsServer = "/usr/sbin/nats-server";

pid_t spawn(const std::vector<std::string>& argv, const std::string& log) {
  const pid_t pid = fork();
  if (pid == 0) {
    const FILE* f = std::freopen(log.c_str(), "w", stdout);
    (void)f;
    dup2(1, 2);
    std::vector<char*> a;
    for (const auto& s : argv) a.push_back(const_cast<char*>(s.c_str()));
    a.push_back(nullptr);
    execv(a[0], a.data());
    _exit(127);
  }
  return pid;
}

void stop(pid_t& pid, int sig = SIGTERM) {
  if (pid <= 0) return;
  kill(pid, sig);
  int st = 0;
  waitpid(pid, &st, 0);
  pid = -1;
}

int free_port() {
  // Ports from a range this process owns by pid, far from the other sections'.
  static int next = 0;
  return 21000 + (int(getpid()) % 500) * 40 + next++;
}

struct Nats {
  fs::path dir;
  std::vector<int> ports, monitors;
  std::vector<pid_t> pids;
  std::string urls() const {
    std::string u;
    for (int p : ports) u += (u.empty() ? "" : ",") + std::string("nats://127.0.0.1:") + std::to_string(p);
    return u;
  }
  ~Nats() {
    for (pid_t& p : pids) stop(p, SIGKILL);
    fs::remove_all(dir);
  }
};

// Three JetStream nodes in one cluster, each with its own store; waits
// until every /healthz says JetStream is current.
std::unique_ptr<Nats> start_nats(int nodes) {
  auto n = std::make_unique<Nats>();
  n->dir = fs::temp_directory_path() / ("isostream-bench-nats-" + std::to_string(getpid()));
  fs::remove_all(n->dir);
  fs::create_directories(n->dir);
  std::vector<int> routes;
  for (int i = 0; i < nodes; ++i) {
    n->ports.push_back(free_port());
    n->monitors.push_back(free_port());
    routes.push_back(free_port());
  }
  for (int i = 0; i < nodes; ++i) {
    const fs::path conf = n->dir / ("n" + std::to_string(i) + ".conf");
    std::ofstream c(conf);
    c << "server_name: n" << i << "\nlisten: 127.0.0.1:" << n->ports[std::size_t(i)] << "\nhttp: 127.0.0.1:"
      << n->monitors[std::size_t(i)] << "\njetstream { store_dir: \"" << (n->dir / ("n" + std::to_string(i))).string()
      << "\" }\n";
    if (nodes > 1) {
      c << "cluster { name: bench\n listen: 127.0.0.1:" << routes[std::size_t(i)] << "\n routes: [";
      for (int j = 0; j < nodes; ++j)
        if (j != i) c << "\n  nats://127.0.0.1:" << routes[std::size_t(j)];
      c << "\n ] }\n";
    }
    c.close();
    n->pids.push_back(spawn({kNatsServer, "-c", conf.string()}, (n->dir / ("n" + std::to_string(i) + ".log")).string()));
  }
  for (int i = 0; i < nodes; ++i) {
    const std::string url = "http://127.0.0.1:" + std::to_string(n->monitors[std::size_t(i)]) + "/healthz";
    for (int t = 0; t < 200 && http::get_status(url, 500) != 200; ++t) std::this_thread::sleep_for(100ms);
  }
  return n;
}

bus::Connection connect(const std::string& urls) {
  bus::BusOptions o;
  o.urls = bus::parse_bus_urls(urls);
  o.timeout = 5000ms;
  for (int i = 0;; ++i) {
    try {
      return bus::Connection::open(o);
    } catch (const bus::BusError&) {
      if (i > 50) throw;
      std::this_thread::sleep_for(100ms);
    }
  }
}

// JetStream alone: `count` messages of `bytes` to one file-backed stream of
// `replicas`, published asynchronously until all are acknowledged.
double jetstream_rate(bus::Connection& c, int replicas, std::size_t bytes, int count, const std::string& name) {
  for (int i = 0;; ++i) {
    try {
      c.ensure_stream({name, {name + ".>"}, replicas});
      break;
    } catch (const bus::BusError&) {
      if (i > 50) throw;
      std::this_thread::sleep_for(200ms);
    }
  }
  bus::AsyncPublisher pub(c, 4096);
  const std::string data(bytes, 'x');
  const auto t0 = Clock::now();
  std::size_t acked = 0;
  for (int i = 0; i < count; ++i) {
    pub.publish(name + ".a", data, name + "-" + std::to_string(i));
    if (i % 512 == 511) acked += pub.take_results().acked.size();
  }
  while (acked < std::size_t(count)) {
    pub.drain(5000ms);
    const auto r = pub.take_results();
    acked += r.acked.size();
    if (r.acked.empty() && pub.pending() == 0) break;  // failures: report what was acknowledged
  }
  const double s = std::chrono::duration<double>(Clock::now() - t0).count();
  return double(acked) / s;
}

// A shard's frames_accepted_total from its /metrics.
long accepted(int port) {
  std::string body;
  if (http::get_status("http://127.0.0.1:" + std::to_string(port) + "/metrics", 1000, &body) != 200) return -1;
  const auto at = body.find("\nisostream_frames_accepted_total ");
  return at == std::string::npos ? -1 : std::stol(body.substr(at + 33));
}

std::string exe_dir() { return fs::read_symlink("/proc/self/exe").parent_path().string(); }

struct ClusterFigures {
  double acked_fps = 0, applied_fps = 0, median_ms = 0, p99_ms = 0, piece_bytes = 0;
};

// One-brick frames (12^3 interior of a surface brick, as the e2e section),
// spread over the shards' bricks, from one BusGateway as fast as its acks
// allow; then 100 frames/s for latency to a follower of every shard.
ClusterFigures run_shards(const ClusterBenchOptions& o, const std::string& urls, int shards, int n) {
  auto conn = connect(urls);
  cluster::ClusterConfig cfg;
  cfg.array = "bench" + std::to_string(shards);
  const Grid g = sample_field(Field::MarschnerLobb, n);
  cfg.dims = g.dims;
  cfg.spacing = g.spacing;
  cfg.origin = g.origin;
  cfg.field = "marschner-lobb";
  cfg.n = n;
  cfg.missing.policy = MissingPolicy::Hole;  // as the single daemon's e2e section
  cfg.map = cluster::make_shard_map(g.dims, 16, shards);
  cfg.replicas = 3;
  cluster::init_cluster(conn, cfg, true);
  const std::string daemon = exe_dir() + "/../server/isostreamd";
  std::vector<pid_t> pids;
  std::vector<int> metrics;
  for (int k = 0; k < shards; ++k) {
    metrics.push_back(free_port());
    pids.push_back(spawn({daemon, "--bus", urls, "--cluster", cfg.array, "--shard", std::to_string(k), "--publish",
                          "tcp://127.0.0.1:*", "--snapshot", "tcp://127.0.0.1:*", "--metrics",
                          "127.0.0.1:" + std::to_string(metrics.back()), "--threads", std::to_string(o.threads),
                          "--log-level", "warn"},
                         (fs::temp_directory_path() / ("isostream-bench-shard" + std::to_string(k) + ".log")).string()));
  }
  zmq::context_t ctx(1);
  cluster::ShardFollower follower(ctx, conn, cfg, subscriber::CloneOptions{});
  follower.sync(60s);
  // Bricks the surface passes through, one list per shard, interleaved.
  std::vector<Index3> busy;
  {
    std::vector<std::vector<Index3>> per(static_cast<std::size_t>(shards));
    for (const auto& s : follower.shards())
      for (const auto& [key, b] : s.client->store().all())
        if (b.mesh.triangle_count() > 200)
          for (int k = 0; k < shards; ++k)
            if (cfg.map.shards[std::size_t(k)].contains({key.x, key.y, key.z})) per[std::size_t(k)].push_back({key.x, key.y, key.z});
    for (std::size_t i = 0;; ++i) {
      bool any = false;
      for (auto& v : per)
        if (i < v.size()) {
          busy.push_back(v[i]);
          any = true;
        }
      if (!any) break;
    }
  }
  auto frame = [&](std::uint64_t seq, std::size_t which, float shift) {
    proto::SensorFrame f;
    const Index3 bc = busy[which % busy.size()];
    f.box = {{bc[0] * 16 + 2, bc[1] * 16 + 2, bc[2] * 16 + 2}, {12, 12, 12}};
    f.frame_seq = seq;
    for (int z = 0; z < 12; ++z)
      for (int y = 0; y < 12; ++y)
        for (int x = 0; x < 12; ++x)
          f.samples.push_back(g.values[g.index(f.box.lo[0] + x, f.box.lo[1] + y, f.box.lo[2] + z)] + shift);
    return f;
  };
  ClusterFigures r;
  r.piece_bytes = double(proto::encode_frame(frame(1, 0, 0)).size());
  cluster::BusGateway gw(conn, cfg, "bench", 0);
  std::uint64_t seq = gw.open();
  const int frames = o.quick ? 3000 : 20000;
  std::vector<long> before;
  for (int p : metrics) before.push_back(std::max(0L, accepted(p)));
  const auto t0 = Clock::now();
  for (int i = 0; i < frames; ++i) gw.send(frame(seq++, std::size_t(i) * 7919, (i % 2) ? 0.02f : -0.02f));
  gw.flush(120s);
  r.acked_fps = frames / std::chrono::duration<double>(Clock::now() - t0).count();
  bool all = false;
  while (!all && Clock::now() - t0 < 120s) {
    long sum = 0;
    for (std::size_t k = 0; k < metrics.size(); ++k) sum += accepted(metrics[k]) - before[k];
    all = sum >= frames;
    if (!all) std::this_thread::sleep_for(2ms);
  }
  if (!all) {
    std::printf("cluster %d shard(s): not every frame applied within 120 s (a shard died? its log is in %s)\n", shards,
                fs::temp_directory_path().string().c_str());
    for (pid_t& p : pids) stop(p);
    return r;
  }
  r.applied_fps = frames / std::chrono::duration<double>(Clock::now() - t0).count();
  // Latency: the frame's brick's shard's delta reaching the follower.
  std::vector<double> lat;
  follower.poll(200ms);
  const int paced = o.quick ? 100 : 400;
  for (int i = 0; i < paced; ++i) {
    const std::size_t which = std::size_t(i) * 7919;
    const Index3 bc = busy[which % busy.size()];
    int owner = 0;
    for (int k = 0; k < shards; ++k)
      if (cfg.map.shards[std::size_t(k)].contains(bc)) owner = k;
    if (!follower.shards()[std::size_t(owner)].client) continue;  // its daemon is gone
    auto& client = *follower.shards()[std::size_t(owner)].client;
    const std::uint64_t at = client.seq();
    const auto sent = Clock::now();
    gw.send(frame(seq++, which, (i % 2) ? 0.03f : -0.03f));
    while (client.seq() <= at && Clock::now() - sent < 2s) {
      gw.pump(0ms);
      follower.poll(1ms);
    }
    lat.push_back(std::chrono::duration<double, std::milli>(Clock::now() - sent).count());
    std::this_thread::sleep_until(sent + 10ms);
  }
  if (lat.empty()) return r;
  std::sort(lat.begin(), lat.end());
  r.median_ms = lat[lat.size() / 2];
  r.p99_ms = lat[std::min(lat.size() - 1, lat.size() * 99 / 100)];
  for (pid_t& p : pids) stop(p);
  return r;
}

// SIGKILL of shard 1's owner -> the standby advertising shard 1.
double failover_seconds(const ClusterBenchOptions& o, const std::string& urls, int lease_ms) {
  auto conn = connect(urls);
  cluster::ClusterConfig cfg;
  cfg.array = "benchfail";
  const Grid g = field_geometry(Field::MarschnerLobb, 64);
  cfg.dims = g.dims;
  cfg.spacing = g.spacing;
  cfg.origin = g.origin;
  cfg.field = "marschner-lobb";
  cfg.n = 64;
  cfg.map = cluster::make_shard_map(g.dims, 16, 2);
  cfg.replicas = 3;
  cfg.lease_ms = lease_ms;
  cluster::init_cluster(conn, cfg, true);
  const std::string daemon = exe_dir() + "/../server/isostreamd";
  auto start = [&](const std::string& which) {
    std::vector<std::string> a{daemon, "--bus", urls, "--cluster", cfg.array, "--publish", "tcp://127.0.0.1:*",
                               "--snapshot", "tcp://127.0.0.1:*", "--metrics", "", "--threads",
                               std::to_string(o.threads), "--log-level", "warn"};
    if (which == "standby") a.push_back("--standby");
    else a.insert(a.end(), {"--shard", which});
    return spawn(a, (fs::temp_directory_path() / ("isostream-bench-fail-" + which + ".log")).string());
  };
  pid_t s0 = start("0"), s1 = start("1");
  const cluster::Names names{cfg.array};
  auto owner = [&](int k) {
    const auto ads = cluster::read_ads(conn, names, 2);
    return ads[std::size_t(k)] ? ads[std::size_t(k)]->owner : std::string();
  };
  while (owner(0).empty() || owner(1).empty()) std::this_thread::sleep_for(20ms);
  pid_t sb = start("standby");
  // Past the standby's start-up grace (two lease times, so that it does not
  // race the owners at a cold start): from here it waits for a lapse.
  std::this_thread::sleep_for(std::chrono::milliseconds(2 * lease_ms + 1000));
  const std::string before = owner(1);
  const auto killed = Clock::now();
  stop(s1, SIGKILL);
  while (owner(1) == before && Clock::now() - killed < 60s) std::this_thread::sleep_for(10ms);
  const double s = std::chrono::duration<double>(Clock::now() - killed).count();
  stop(s0);
  stop(sb);
  return s;
}
}  // namespace

int run_cluster_bench(const ClusterBenchOptions& o) {
  if (!fs::exists(kNatsServer)) {
    std::printf("cluster: skipped (%s not installed; deploy/install-deps.sh installs it)\n", kNatsServer);
    return 77;
  }
  auto nats = start_nats(3);
  auto conn = connect(nats->urls());
  const int count = o.quick ? 4000 : 20000;
  const int n = o.quick ? 128 : 256;
  // The piece the cluster sends for a one-brick frame, and the sizes.
  proto::SensorFrame f;
  f.box = {{0, 0, 0}, {12, 12, 12}};
  f.samples.assign(f.box.count(), 0.5f);
  const std::size_t piece = proto::encode_frame(f).size() + 64;
  std::printf("cluster: 3 nats-server %s on loopback, file storage; 2 cores: every process below shares them\n",
              "2.9 nodes");
  for (const auto& [bytes, label] : std::vector<std::pair<std::size_t, const char*>>{
           {6960, "6,960 B (one-brick frame)"}, {piece, "one-brick piece as sent"}, {55000, "55 kB"}}) {
    const double r3 = jetstream_rate(conn, 3, bytes, bytes > 20000 ? count / 4 : count, "JS3_" + std::to_string(bytes));
    const double r1 = jetstream_rate(conn, 1, bytes, bytes > 20000 ? count / 4 : count, "JS1_" + std::to_string(bytes));
    std::printf("jetstream publish %-26s R3 %7.0f msg/s (%5.1f MB/s)   R1 %7.0f msg/s (%5.1f MB/s)\n", label, r3,
                r3 * double(bytes) / 1e6, r1, r1 * double(bytes) / 1e6);
  }
  std::printf("single daemon, ZeroMQ, 1 gateway, %d^3: %.0f frames/s; latency at 100 frames/s median %.2f ms "
              "(the e2e section's figures, this run)\n",
              n, o.single_daemon_fps, o.single_daemon_median_ms);
  for (int shards = 1; shards <= 3; ++shards) {
    const ClusterFigures r = run_shards(o, nats->urls(), shards, n);
    std::printf("cluster %d shard(s), R3, %d^3, 1 gateway: %6.0f frames/s acknowledged, %6.0f applied (%.2f of the "
                "single daemon); frame -> delta median %.2f ms, p99 %.2f ms (piece %.0f B)\n",
                shards, n, r.acked_fps, r.applied_fps, o.single_daemon_fps > 0 ? r.applied_fps / o.single_daemon_fps : 0,
                r.median_ms, r.p99_ms, r.piece_bytes);
  }
  for (int lease : {3000, 1500}) {
    const double s = failover_seconds(o, nats->urls(), lease);
    std::printf("failover, lease %d ms: SIGKILL of a shard -> the standby advertising it in %.2f s\n", lease, s);
  }
  return 0;
}

}  // namespace isostream::bench
