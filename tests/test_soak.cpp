// A bounded soak of the real daemon process with everything hostile or slow
// at once: a gateway with dropouts and bursts, a gateway sending garbage, two
// normal watchers, a subscriber that never reads, five snapshot DEALERs that
// never read, a Control every second and a flood of HTTP connections. During
// it the daemon's RSS stays under its bound and /healthz keeps answering;
// after it the watchers hold exactly what an offline extraction of the
// gateway's final grid gives, and SIGTERM ends the daemon cleanly.
//
// ISOSTREAM_SOAK_SECONDS sets the load phase (default 20 s; CI keeps the
// whole test under 2 minutes). It runs alone (RUN_SERIAL), so the health
// latency it checks is the daemon's, not that of tests beside it.
//
// Soak.AFloodOfLargeFramesIsHeldToTheIngestBudget: 8 connections flooding
// 1 MiB frames faster than the daemon applies them; its RSS stays within
// the ingest queue and the per-connection pipes (frame_intake.hpp).
#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>

#include <gtest/gtest.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <thread>

#include "isostream/http/server.hpp"
#include "isostream/subscriber/clone_client.hpp"
#include "isostream/io/mesh_io.hpp"
#include "isostream/proto/codec.hpp"
#include "isostream/proto/transport.hpp"
#include "isostream/random.hpp"
#include "isostream/server/http.hpp"
#include "support/daemon_harness.hpp"
#include "support/process.hpp"
#include "support/same_ply.hpp"

namespace isostream {
namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;
using test::Process;

int env_int(const char* name, int fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::atoi(v) : fallback;
}

int connect_tcp(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM | SOCK_NONBLOCK, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(std::uint16_t(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  (void)connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);  // completes in the background
  return fd;
}

long rss_kib(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmRSS:", 0) == 0) return std::atol(line.c_str() + 6);
  return 0;
}

using test::same_ply;

TEST(Soak, EverythingHostileAtOnceStaysBoundedAndEndsExact) {
  const int seconds = env_int("ISOSTREAM_SOAK_SECONDS", 20);
  // The daemon's memory bound for these flags: a base of tens of MiB, plus
  // each peer's queue at its limit (--pub-hwm 5000 brick messages of a few
  // KiB for the subscriber that never reads; --router-hwm 512 per DEALER).
  // Under AddressSanitizer the daemon is several times slower and keeps
  // freed memory in quarantine, so both bounds are wider there.
#if defined(__SANITIZE_ADDRESS__)
  const int health_ms = 1000;
  const long rss_bound_kib = 1024 * 1024;
#else
  const int health_ms = 100;
  const long rss_bound_kib = 128 * 1024;
#endif

  const fs::path dir = fs::temp_directory_path() / ("isostream_soak_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  auto path = [&](const std::string& n) { return (dir / n).string(); };
  const std::string frames = test::unique_ipc("f"), pub = test::unique_ipc("p"), snap = test::unique_ipc("s");
  const int http_port = test::free_tcp_port();
  const std::string health = "http://127.0.0.1:" + std::to_string(http_port) + "/healthz";

  Process d = Process::start(
      {test::bin("server/isostreamd"), "--field", "six-peaks", "--n", "48", "--iso", "0", "--brick", "8", "--tick-ms",
       "5", "--frames", frames, "--publish", pub, "--snapshot", snap, "--metrics",
       "127.0.0.1:" + std::to_string(http_port), "--pub-hwm", "5000", "--max-snapshots", "4", "--snapshot-stall-ms",
       "1000", "--http-max-connections", "256", "--log-level", "warn",
       // Spatial estimation only: the end is compared with an offline
       // extraction of the grid the gateway saved, which has no histories.
       "--history-frames", "0"},
      path("daemon"));
  for (int i = 0; i < 500 && server::http_get_status(health, 200) != 200; ++i) std::this_thread::sleep_for(20ms);
  ASSERT_EQ(server::http_get_status(health, 1000), 200) << Process::slurp(d.err);

  auto watcher = [&](const std::string& name) {
    return Process::start({test::bin("client/isostream"), "watch", "--publish", pub, "--snapshot", snap, "--out",
                           dir.string(), "--name", name, "--interval", "0", "--idle-exit", "3", "--max-resyncs",
                           "100000", "--snapshot-timeout-ms", "20000", "--no-glb", "--no-png", "--quiet"},
                          path(name));
  };
  Process w1 = watcher("w1"), w2 = watcher("w2");
  Process gw = Process::start({test::bin("client/isostream"), "gateway", "--field", "six-peaks", "--n", "48",
                               "--evolve", "drift", "--dropout", "0.05", "--burst", "0.2", "--burst-size", "3",
                               "--box", "8", "--rate", "400", "--duration", std::to_string(seconds), "--connect",
                               frames, "--publish", pub, "--snapshot", snap, "--id", "real", "--seed", "11", "--save-grid", path("final.nrrd")},
                              path("gw"));

  std::atomic<bool> load{true}, hold{true};
  std::vector<std::thread> peers;
  // Garbage of every shape on the frames socket, and frames in the name of
  // the real gateway with absurd sequence numbers.
  peers.emplace_back([&] {
    zmq::context_t ctx;
    zmq::socket_t push(ctx, zmq::socket_type::push);
    push.set(zmq::sockopt::linger, 0);
    push.set(zmq::sockopt::sndhwm, 100);
    push.connect(frames);
    for (std::uint64_t i = 0; load; ++i) {
      std::string junk(std::size_t(1 + uniform01(5, 1, i) * 2000), char(i));
      if (i % 3 == 0) push.send(zmq::buffer(junk), zmq::send_flags::dontwait);
      else proto::send(push, i % 3 == 1 ? "F/evil" : "F/real", proto::make_header(proto::Kind::Frame, 0, 0), junk,
                       true);
      std::this_thread::sleep_for(5ms);
    }
  });
  // A subscriber that never reads.
  peers.emplace_back([&] {
    zmq::context_t ctx;
    zmq::socket_t sub(ctx, zmq::socket_type::sub);
    sub.set(zmq::sockopt::linger, 0);
    sub.set(zmq::sockopt::subscribe, "");
    sub.connect(pub);
    while (hold) std::this_thread::sleep_for(20ms);
  });
  // Five DEALERs that ask for snapshots again and again and never read.
  peers.emplace_back([&] {
    zmq::context_t ctx;
    std::vector<zmq::socket_t> dealers;
    for (int i = 0; i < 5; ++i) {
      dealers.emplace_back(ctx, zmq::socket_type::dealer);
      dealers.back().set(zmq::sockopt::linger, 0);
      dealers.back().set(zmq::sockopt::sndhwm, 50);
      dealers.back().set(zmq::sockopt::rcvhwm, 2);
      dealers.back().connect(snap);
    }
    while (load) {
      for (auto& s : dealers)
        proto::send(s, proto::kSnapshotRequestTopic, proto::make_header(proto::Kind::SnapshotRequest, 0, 0),
                    proto::encode_snapshot_request({}), true);
      std::this_thread::sleep_for(100ms);
    }
    while (hold) std::this_thread::sleep_for(20ms);
  });
  // A Control every second: isovalue and estimator change for everyone.
  std::atomic<int> controls_ok{0};
  peers.emplace_back([&] {
    zmq::context_t ctx;
    for (int i = 1; load; ++i) {
      proto::Control c;
      c.isovalue = (i % 2) ? 0.05f : -0.05f;
      try {
        if (subscriber::send_control(ctx, snap, c, 2000ms).ok) ++controls_ok;
      } catch (const std::exception&) {
      }
      for (int k = 0; k < 10 && load; ++k) std::this_thread::sleep_for(100ms);
    }
  });
  // An HTTP flood: up to 1500 idle or half-sent connections, reopened as the
  // daemon closes them (up to 4000 new connections a second).
  peers.emplace_back([&] {
    std::vector<int> fds;
    while (hold) {
      for (auto it = fds.begin(); it != fds.end();) {
        char buf[256];
        const ssize_t n = recv(*it, buf, sizeof buf, MSG_DONTWAIT);
        if (n == 0 || (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != ENOTCONN)) {
          close(*it);
          it = fds.erase(it);
        } else {
          ++it;
        }
      }
      for (int opened = 0; fds.size() < 1500 && opened < 200 && load; ++opened) {  // up to 4000 new ones a second
        const int fd = connect_tcp(http_port);
        if (fd < 0) break;
        if (fds.size() % 2) (void)!send(fd, "GET /metr", 9, MSG_NOSIGNAL | MSG_DONTWAIT);
        fds.push_back(fd);
      }
      std::this_thread::sleep_for(50ms);
    }
    for (int fd : fds) close(fd);
  });

  // Watch the daemon from outside while all that runs.
  long max_rss = 0;
  std::int64_t worst_health_us = 0;
  int health_failures = 0, probes = 0;
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(seconds);
  while (std::chrono::steady_clock::now() < end) {
    max_rss = std::max(max_rss, rss_kib(d.pid));
    const auto t0 = std::chrono::steady_clock::now();
    const int status = server::http_get_status(health, 2000);
    const auto us = std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::steady_clock::now() - t0).count();
    ++probes;
    if (status != 200) {
      ++health_failures;
      std::cout << "health probe " << probes << " answered " << status << " after " << us / 1000.0 << " ms\n";
    }
    worst_health_us = std::max<std::int64_t>(worst_health_us, us);
    std::this_thread::sleep_for(200ms);
  }
  ASSERT_EQ(gw.wait(60s), 0) << gw.read_err();
  load = false;
  peers[0].join();
  peers[3].join();  // the Control thread
  {
    // The last word on the isovalue, so the offline extraction knows it.
    zmq::context_t ctx;
    proto::Control c;
    c.isovalue = 0.0f;
    ASSERT_TRUE(subscriber::send_control(ctx, snap, c, 5000ms).ok);
  }
  EXPECT_EQ(w1.wait(90s), 0) << w1.read_err();
  EXPECT_EQ(w2.wait(90s), 0) << w2.read_err();
  max_rss = std::max(max_rss, rss_kib(d.pid));
  std::string metrics;
  EXPECT_EQ(server::http_get_status("http://127.0.0.1:" + std::to_string(http_port) + "/metrics", 2000, &metrics), 200);

  // The quiet peers are still connected (and the flood still holds its
  // connections) when the daemon is told to stop.
  const auto t0 = std::chrono::steady_clock::now();
  d.signal(SIGTERM);
  const int rc = d.wait(10s);
  const auto stop_took = std::chrono::steady_clock::now() - t0;
  hold = false;
  for (auto& t : peers)
    if (t.joinable()) t.join();

  std::cout << "soak: " << seconds << " s, " << probes << " health probes, worst "
            << worst_health_us / 1000.0 << " ms, max RSS " << max_rss / 1024 << " MiB, " << controls_ok
            << " controls, stop took "
            << std::chrono::duration_cast<std::chrono::milliseconds>(stop_took).count() << " ms\n";
  EXPECT_EQ(health_failures, 0);
  EXPECT_LE(worst_health_us, std::int64_t(health_ms) * 1000) << "a /healthz probe took too long";
  EXPECT_LT(max_rss, rss_bound_kib);
  EXPECT_GE(controls_ok, seconds / 2);
  EXPECT_EQ(rc, 0) << Process::slurp(d.err);
  EXPECT_LT(stop_took, 2s);
  // The load really happened: garbage rejected, snapshots dropped or busy,
  // HTTP connections evicted.
  auto series = [&](const std::string& name) {
    const auto at = metrics.find("\n" + name + " ");
    return at == std::string::npos ? -1.0 : std::atof(metrics.c_str() + at + name.size() + 2);
  };
  EXPECT_GT(series("isostream_frames_accepted_total"), 100);
  EXPECT_GT(series("isostream_frames_rejected_total{reason=\"payload\"}") +
                series("isostream_frames_rejected_total{reason=\"frames\"}"),
            10);
  EXPECT_GT(series("isostream_snapshots_dropped_total") + series("isostream_snapshots_busy_total"), 0);
  EXPECT_GT(series("isostream_http_connections_evicted_total"), 0);

  Process x = Process::start({test::bin("client/isostream"), "extract", path("final.nrrd"), "--iso", "0", "-o",
                              path("offline.ply")},
                             path("extract"));
  ASSERT_EQ(x.wait(60s), 0) << x.read_err();
  EXPECT_TRUE(same_ply(path("w1.ply"), path("offline.ply")));
  EXPECT_TRUE(same_ply(path("w2.ply"), path("offline.ply")));
  if (!HasFailure() && !std::getenv("ISOSTREAM_KEEP_TEST_FILES")) fs::remove_all(dir);
}

}  // namespace
}  // namespace isostream
namespace isostream {
namespace {
using namespace std::chrono_literals;
namespace fs = std::filesystem;
using test::Process;

// A flood of 1 MiB frames from 8 connections, faster than the daemon can
// remesh them: ingest memory stays within --ingest-queue-mib plus the
// per-connection pipes (16 messages each), the senders are slowed instead
// (backpressure, counted), and the daemon keeps answering /healthz. Long
// pipes (10,000 messages per connection) would hold gigabytes here.
TEST(Soak, AFloodOfLargeFramesIsHeldToTheIngestBudget) {
  const std::string frames = test::unique_ipc("f"), pub = test::unique_ipc("p"), snap = test::unique_ipc("s");
  const fs::path log = fs::temp_directory_path() / ("isostream_flood_" + std::to_string(::getpid()));
  const int port = test::free_tcp_port();
  Process d = Process::start({test::bin("server/isostreamd"), "--dims", "128", "128", "128", "--brick", "16",
                              "--max-frame-bytes", "2097152", "--ingest-queue-mib", "64", "--frames", frames,
                              "--publish", pub, "--snapshot", snap, "--metrics", "127.0.0.1:" + std::to_string(port),
                              "--log-level", "warn"},
                             log.string());
  const std::string url = "http://127.0.0.1:" + std::to_string(port);
  for (int i = 0; i < 100 && http::get_status(url + "/readyz", 500) != 200; ++i) std::this_thread::sleep_for(50ms);
  const long base = rss_kib(d.pid);
  ASSERT_GT(base, 0);
  zmq::context_t ctx;
  std::vector<zmq::socket_t> push;
  for (int c = 0; c < 8; ++c) {
    push.emplace_back(ctx, zmq::socket_type::push);
    push.back().set(zmq::sockopt::sndhwm, 8);
    push.back().set(zmq::sockopt::linger, 0);
    push.back().connect(frames);
  }
  // A plane that moves with every frame: each frame changes every sample
  // (work for the daemon) while the surface, and so the meshes, stay small.
  std::vector<float> values(std::size_t(64) * 64 * 64);
  auto plane_at = [&](std::uint64_t s) {
    for (std::size_t i = 0; i < values.size(); ++i) values[i] = float(i % 64) - float(2 + s % 60) - 0.5f;
  };
  std::vector<std::uint64_t> seq(8, 0);
  std::vector<std::string> next(8);
  long peak = base;
  std::uint64_t sent = 0;
  int healthy = 0, probes = 0;
  const auto until = std::chrono::steady_clock::now() + 8s;
  auto next_probe = std::chrono::steady_clock::now();
  while (std::chrono::steady_clock::now() < until) {
    for (int c = 0; c < 8; ++c) {
      const std::string id = "flood-" + std::to_string(c);
      if (next[c].empty()) {  // encoded once, offered until the socket takes it
        const PointBox box{{64 * (c & 1), 64 * ((c >> 1) & 1), 64 * (c >> 2)}, {64, 64, 64}};
        plane_at(seq[c]);
        next[c] = test::dense_frame(id, seq[c] + 1, box, values);
      }
      if (proto::send(push[c], proto::frame_topic(id), proto::make_header(proto::Kind::Frame, 0, 0), next[c], true) ==
          proto::SendResult::Sent) {
        next[c].clear();
        ++seq[c];
        ++sent;
      }
    }
    if (std::chrono::steady_clock::now() >= next_probe) {
      peak = std::max(peak, rss_kib(d.pid));
      ++probes;
      healthy += http::get_status(url + "/healthz", 2000) == 200;
      next_probe = std::chrono::steady_clock::now() + 100ms;
    }
  }
  std::string body;
  ASSERT_EQ(http::get_status(url + "/metrics", 2000, &body), 200);
  const auto at = body.find("\nisostream_ingest_backpressure_total ");
  ASSERT_NE(at, std::string::npos);
  const long full = std::stol(body.substr(at + 37));
  // 64 MiB of queue + 8 connections x 17 messages of 1 MiB in libzmq, and
  // 128 MiB for everything else (decoding, the grid's pages, meshes,
  // allocator slack); under AddressSanitizer, which keeps 256 MiB of freed
  // memory in quarantine and pads every block, 768 MiB.
#if defined(__SANITIZE_ADDRESS__)
  const long other_mib = 768;
#else
  const long other_mib = 128;
#endif
  const long bound_kib = (64 + 8 * 17 + other_mib) * 1024;
  std::printf("flood: %llu frames of 1 MiB offered, daemon RSS %ld -> peak %ld KiB (bound +%ld), backpressure %ld\n",
              (unsigned long long)sent, base, peak, bound_kib, full);
  EXPECT_GT(full, 0) << "the flood never outran the daemon: the test did not test the bound";
  EXPECT_LE(peak - base, bound_kib);
  EXPECT_EQ(healthy, probes) << "/healthz failed under the flood";
  d.signal(SIGTERM);
  EXPECT_EQ(d.wait(20s), 0) << d.read_err();
}
}  // namespace
}  // namespace isostream
