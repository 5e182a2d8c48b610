// Cluster mode end to end, with real nats-server processes and the real
// programs: `isostream cluster init`, `isostreamd --bus --shard K` and
// `--standby`, `isostream gateway --bus`, `isostream watch --bus`,
// `isostream control --bus`. The union of the shards' surfaces equals one
// daemon's (byte for byte in the watchers' PLY files) and an offline
// extraction; a SIGKILLed shard is taken over by the standby with every
// frame acknowledged and applied once; a frozen shard woken after its
// takeover steps down without taking a frame; a shard restarted on its state
// directory applies nothing twice; losing one of three NATS nodes loses
// nothing; a Control switches every shard to one epoch; a bus that is down
// is retried with /readyz 503 meanwhile.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <map>
#include <fstream>
#include <regex>
#include <thread>

#include "isostream/bus/bus.hpp"
#include "isostream/bus/publisher.hpp"
#include "isostream/fields.hpp"
#include "isostream/http/server.hpp"
#include "isostream/io/volume_io.hpp"
#include "support/daemon_harness.hpp"
#include "support/nats_server.hpp"
#include "support/process.hpp"
#include "support/same_ply.hpp"
#include "support/scratch_test.hpp"

namespace isostream {
namespace {

using namespace std::chrono_literals;
using test::Process;

class Cluster : public test::ScratchTest {
 protected:
  Cluster() : ScratchTest("isostream_cluster_") {}
  void SetUp() override {
    ScratchTest::SetUp();
    if (!test::have_nats_server()) GTEST_SKIP() << "nats-server not installed (deploy/install-deps.sh)";
  }
  void start_nats(int nodes, const std::string& include = {}) {
    nats_ = std::make_unique<test::NatsCluster>(path("nats"), nodes, include);
  }
  std::string urls() const { return nats_->urls(); }

  int run(const std::vector<std::string>& args, const std::string& tag, std::string* out = nullptr) {
    std::vector<std::string> argv{test::bin("client/isostream")};
    argv.insert(argv.end(), args.begin(), args.end());
    Process p = Process::start(argv, path(tag));
    const int rc = p.wait(120s);
    if (out) *out = p.read_out() + p.read_err();
    if (rc != 0) ADD_FAILURE() << tag << ": " << p.read_out() << p.read_err();
    return rc;
  }
  // Spatial estimation only (--history-frames 0) unless `histories_`: the
  // tests that compare the cluster with an offline extraction of the grid the
  // gateway saved need it, since sample histories are not in that grid.
  void init(int shards, const std::vector<std::string>& extra = {}) {
    std::vector<std::string> a{"cluster", "init", "--bus", urls(), "--shards", std::to_string(shards),
                               "--field", "six-peaks", "--n", "40", "--iso", "0", "--brick", "8"};
    if (!histories_) a.insert(a.end(), {"--history-frames", "0"});
    a.insert(a.end(), extra.begin(), extra.end());
    ASSERT_EQ(run(a, "init"), 0);
  }
  Process shard(const std::string& which, const std::string& tag, const std::vector<std::string>& extra = {}) {
    const int port = test::free_tcp_port();
    metrics_[tag] = port;
    std::vector<std::string> a{test::bin("server/isostreamd"), "--bus", urls(), "--publish", "tcp://127.0.0.1:*",
                               "--snapshot", "tcp://127.0.0.1:*", "--metrics", "127.0.0.1:" + std::to_string(port),
                               "--tick-ms", "5"};
    if (which == "standby") a.push_back("--standby");
    else a.insert(a.end(), {"--shard", which});
    a.insert(a.end(), extra.begin(), extra.end());
    return Process::start(a, path(tag));
  }
  Process gateway(const std::string& id, int count, int rate, const std::vector<std::string>& extra = {}) {
    std::vector<std::string> a{test::bin("client/isostream"), "gateway", "--bus", urls(), "--field", "six-peaks",
                               "--n", "40", "--evolve", "drift", "--dropout", "0.1", "--box", "8", "--rate",
                               std::to_string(rate), "--count", std::to_string(count), "--id", id, "--seed", "7",
                               "--save-grid", path(id + ".nrrd")};
    a.insert(a.end(), extra.begin(), extra.end());
    return Process::start(a, path(id));
  }
  Process watcher(const std::string& name, double idle_exit) {
    return Process::start({test::bin("client/isostream"), "watch", "--bus", urls(), "--out", dir.string(), "--name",
                           name, "--interval", "0", "--idle-exit", std::to_string(idle_exit), "--no-glb", "--no-png",
                           "--quiet"},
                          path(name));
  }
  // Waits until a process's log holds `text`.
  static bool wait_for_log(const Process& p, const std::string& text, std::chrono::milliseconds timeout) {
    const auto until = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < until) {
      if ((p.read_out() + p.read_err()).find(text) != std::string::npos) return true;
      std::this_thread::sleep_for(20ms);
    }
    return false;
  }
  void offline(const std::string& grid, const std::string& out, const std::vector<std::string>& extra = {"--iso", "0"}) {
    std::vector<std::string> a{"extract", grid, "-o", out};
    a.insert(a.end(), extra.begin(), extra.end());
    ASSERT_EQ(run(a, "extract"), 0);
  }
  static std::string bytes(const std::string& file) { return Process::slurp(file); }
  // Every shard's stream messages, from `cluster status --json`.
  long stored_pieces() {
    // Retried: a stream whose leader is being elected reports null for a moment.
    for (int attempt = 0; attempt < 50; ++attempt) {
      std::string out;
      Process p = Process::start({test::bin("client/isostream"), "cluster", "status", "--bus", urls(), "--json"},
                                 path("status"));
      if (p.wait(30s) == 0 && (out = p.read_out()).find("\"stream_last_seq\":null") == std::string::npos) {
        long total = 0;
        std::regex re("\"stream_last_seq\":([0-9]+)");
        for (auto it = std::sregex_iterator(out.begin(), out.end(), re); it != std::sregex_iterator(); ++it)
          total += std::stol((*it)[1]);
        return total;
      }
      std::this_thread::sleep_for(200ms);
    }
    ADD_FAILURE() << "cluster status never gave every stream's figures";
    return -1;
  }
  // Until every shard has committed its whole stream (lag 0 in `cluster
  // status`): then a watcher started now sees the final surface.
  bool wait_settled(std::chrono::seconds timeout) {
    const auto until = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < until) {
      std::string out;
      Process p = Process::start({test::bin("client/isostream"), "cluster", "status", "--bus", urls(), "--json"},
                                 path("settle"));
      if (p.wait(30s) == 0) {
        out = p.read_out();
        std::regex lag("\"lag\":([0-9]+)");
        bool zero = out.find("\"lag\":") != std::string::npos;
        for (auto it = std::sregex_iterator(out.begin(), out.end(), lag); it != std::sregex_iterator(); ++it)
          zero = zero && (*it)[1] == "0";
        if (zero) return true;
      }
      std::this_thread::sleep_for(200ms);
    }
    return false;
  }
  static long pieces_sent(const std::string& gateway_log) {
    std::smatch m;
    std::regex re(", ([0-9]+) pieces, acknowledged");
    return std::regex_search(gateway_log, m, re) ? std::stol(m[1]) : -1;
  }

  void four_shards_equal_one_daemon(const std::vector<std::string>& settings);
  // Shards 0 and 1 serving (lease 1.5 s) and a standby waiting for a lease,
  // in that order in `out`.
  void two_shards_and_a_standby(std::vector<Process>& out) {
    start_nats(1);
    init(2, {"--lease-ms", "1500"});
    out.push_back(shard("0", "shard0"));
    out.push_back(shard("1", "shard1"));
    for (const Process& s : out) ASSERT_TRUE(wait_for_log(s, "ready epoch", 20s)) << s.read_out();
    out.push_back(shard("standby", "standby"));
    ASSERT_TRUE(wait_for_log(out[2], "waiting for a lease", 20s)) << out[2].read_out();
  }
  // Frames (pieces) the shard daemons started as `tags` applied, summed: with
  // each piece applied once, the gateway's count of distinct pieces.
  long applied(const std::vector<std::string>& tags) {
    long total = 0;
    for (const auto& t : tags) {
      std::string body;
      if (http::get_status("http://127.0.0.1:" + std::to_string(metrics_.at(t)) + "/metrics", 2000, &body) != 200) return -1;
      const auto at = body.find("\nisostream_frames_accepted_total ");
      if (at == std::string::npos) return -1;
      total += std::stol(body.substr(at + 33));
    }
    return total;
  }

  std::unique_ptr<test::NatsCluster> nats_;
  std::map<std::string, int> metrics_;  // shard tag -> its /metrics port
  bool histories_ = false;              // init: space-time estimation (the default of cluster init)
};

// Four shards and one daemon on the whole grid, sent the same frames (a
// recording), under `settings` (cluster init, daemon and extract flags alike).
void Cluster::four_shards_equal_one_daemon(const std::vector<std::string>& settings) {
  start_nats(1);
  histories_ = true;  // the default: shards and the single daemon keep sample histories alike
  init(4, settings);
  std::vector<Process> shards;
  for (int k = 0; k < 4; ++k) shards.push_back(shard(std::to_string(k), "shard" + std::to_string(k)));
  for (auto& s : shards) ASSERT_TRUE(wait_for_log(s, "ready epoch", 20s)) << s.read_out();
  Process early = watcher("cluster", 3.0);
  // Frames straddling the four shards' seams, with dropouts, recorded for
  // the single daemon below.
  Process gw = gateway("gw", 300, 400, {"--record", path("frames.rec")});
  ASSERT_EQ(gw.wait(60s), 0) << gw.read_err();
  ASSERT_EQ(early.wait(60s), 0) << early.read_err();
  EXPECT_EQ(applied({"shard0", "shard1", "shard2", "shard3"}), pieces_sent(gw.read_err())) << "every piece applied once";
  EXPECT_EQ(stored_pieces(), pieces_sent(gw.read_err())) << "no piece lost, so none published again";

  // One daemon on the whole grid, sent the same frames.
  const std::string frames = test::unique_ipc("f"), pub = test::unique_ipc("p"), snap = test::unique_ipc("s");
  std::vector<std::string> sa{test::bin("server/isostreamd"), "--field", "six-peaks", "--n", "40", "--iso", "0",
                               "--brick", "8", "--tick-ms", "5", "--frames", frames, "--publish", pub,
                               "--snapshot", snap, "--metrics", "", "--log-level", "warn", "--state-dir",
                               path("single-state")};
  sa.insert(sa.end(), settings.begin(), settings.end());
  Process single = Process::start(sa, path("single"));
  Process one = Process::start({test::bin("client/isostream"), "watch", "--publish", pub, "--snapshot", snap, "--out",
                                dir.string(), "--name", "single", "--interval", "0", "--idle-exit", "3", "--no-glb",
                                "--no-png", "--quiet"},
                               path("single-watch"));
  ASSERT_EQ(run({"gateway", "--replay", path("frames.rec"), "--rate", "400", "--connect", frames, "--publish", pub,
                 "--snapshot", snap, "--id", "gw"},
                "replay"),
            0);
  ASSERT_EQ(one.wait(60s), 0) << one.read_err();
  const std::string a = bytes(path("cluster.ply")), b = bytes(path("single.ply"));
  ASSERT_GT(a.size(), 10000u);
  EXPECT_TRUE(a == b) << "the cluster's surface differs from the single daemon's";
  EXPECT_EQ(test::json_field(early.read_out(), "shards"), 4);
  for (auto& s : shards) {
    s.signal(SIGTERM);
    EXPECT_EQ(s.wait(10s), 0) << s.read_err();
  }
  single.signal(SIGTERM);
  ASSERT_EQ(single.wait(10s), 0) << single.read_err();
  // Offline: the single daemon's store holds the data the gateway sent, and
  // its data with its sample histories give the cluster's surface.
  offline(path("gw.nrrd"), path("sent-data.ply"), {"--iso", "0", "--missing", "hole", "--normals", "auto"});
  ASSERT_EQ(run({"extract", "--state-dir", path("single-state"), "--missing", "hole", "--normals", "auto", "-o",
                 path("store-data.ply")},
                "extract-data"),
            0);
  EXPECT_TRUE(test::same_ply(path("store-data.ply"), path("sent-data.ply")));
  ASSERT_EQ(run({"extract", "--state-dir", path("single-state"), "-o", path("offline.ply")}, "extract-state"), 0);
  EXPECT_TRUE(test::same_ply(path("cluster.ply"), path("offline.ply")));
}

TEST_F(Cluster, FourShardsPublishTheSingleDaemonsSurfaceBitForBit) { four_shards_equal_one_daemon({}); }

TEST_F(Cluster, FourShardsPublishTheSingleDaemonsSurfaceBitForBitWithLsnAndHoles) {
  four_shards_equal_one_daemon({"--normals", "lsn", "--missing", "hole"});
}

TEST_F(Cluster, AStandbyTakesOverAKilledShardAndEveryFrameIsAcknowledgedAndAppliedOnce) {
  std::vector<Process> daemons;
  ASSERT_NO_FATAL_FAILURE(two_shards_and_a_standby(daemons));
  Process &s1 = daemons[1], &standby = daemons[2];
  Process w = watcher("watch", 4.0);
  Process gw = gateway("gw", 800, 250);
  std::this_thread::sleep_for(1500ms);
  const auto killed = std::chrono::steady_clock::now();
  s1.signal(SIGKILL);
  ASSERT_TRUE(wait_for_log(standby, "caught up with its stream", 30s)) << standby.read_out();
  const double failover = std::chrono::duration<double>(std::chrono::steady_clock::now() - killed).count();
  std::printf("failover: SIGKILL to standby serving shard 1 in %.2f s (lease 1.5 s)\n", failover);
  ASSERT_EQ(gw.wait(90s), 0) << gw.read_err();  // every frame acknowledged
  ASSERT_EQ(w.wait(60s), 0) << w.read_err();
  EXPECT_NE(standby.read_out().find("lease shard.1 taken"), std::string::npos);
  EXPECT_GE(test::json_field(w.read_out(), "takeovers"), 1) << w.read_out();
  offline(path("gw.nrrd"), path("offline.ply"));
  // The watcher that lived through the takeover, and one started once every
  // shard has committed its stream.
  EXPECT_TRUE(test::same_ply(path("watch.ply"), path("offline.ply")));
  ASSERT_TRUE(wait_settled(60s));
  // Shard 0's daemon and the standby (which rebuilt shard 1 from its stream)
  // applied every piece once.
  EXPECT_EQ(applied({"shard0", "standby"}), pieces_sent(gw.read_err())) << "every piece applied once";
  Process late = watcher("late", 1.5);
  ASSERT_EQ(late.wait(60s), 0) << late.read_err();
  EXPECT_TRUE(test::same_ply(path("late.ply"), path("offline.ply")));
}

// A shard daemon frozen (SIGSTOP: a paused VM, a stalled machine) past its
// lease is taken over; woken again, it must step down without pulling a
// frame from the consumer its successor recreated under the same name, or
// the standby would never apply that frame.
TEST_F(Cluster, AFrozenShardWokenAfterItsTakeoverStepsDownAndTakesNoFrame) {
  std::vector<Process> daemons;
  ASSERT_NO_FATAL_FAILURE(two_shards_and_a_standby(daemons));
  Process &s1 = daemons[1], &standby = daemons[2];
  Process gw = gateway("gw", 800, 250);
  std::this_thread::sleep_for(1500ms);
  s1.signal(SIGSTOP);
  ASSERT_TRUE(wait_for_log(standby, "caught up with its stream", 30s)) << standby.read_out();
  std::this_thread::sleep_for(300ms);  // pieces flowing to the standby's consumer
  s1.signal(SIGCONT);
  EXPECT_NE(s1.wait(15s), 0) << "the woken daemon kept running";
  EXPECT_NE((s1.read_out() + s1.read_err()).find("lost to another owner"), std::string::npos) << s1.read_err();
  ASSERT_EQ(gw.wait(90s), 0) << gw.read_err();
  ASSERT_TRUE(wait_settled(60s));
  EXPECT_EQ(applied({"shard0", "standby"}), pieces_sent(gw.read_err())) << "every piece applied once";
  offline(path("gw.nrrd"), path("offline.ply"));
  Process late = watcher("late", 1.5);
  ASSERT_EQ(late.wait(60s), 0) << late.read_err();
  EXPECT_TRUE(test::same_ply(path("late.ply"), path("offline.ply")));
}

TEST_F(Cluster, AShardRestartedOnItsStateDirectoryAppliesNothingTwice) {
  start_nats(1);
  init(2);
  const std::vector<std::string> state{"--state-dir", path("state")};
  Process s0 = shard("0", "shard0", state), s1 = shard("1", "shard1");
  ASSERT_TRUE(wait_for_log(s0, "ready epoch", 20s));
  ASSERT_TRUE(wait_for_log(s1, "ready epoch", 20s));
  Process first = gateway("gw", 200, 0);
  ASSERT_EQ(first.wait(60s), 0) << first.read_err();
  std::this_thread::sleep_for(500ms);  // committed
  s0.signal(SIGKILL);
  s0.wait(5s);
  Process again = shard("0", "shard0-again", state);
  ASSERT_TRUE(wait_for_log(again, "caught up with its stream", 30s)) << again.read_out();
  const std::string log = again.read_out();
  std::smatch m;
  ASSERT_TRUE(std::regex_search(log, m, std::regex("restored from \\S+ at stream sequence ([0-9]+)"))) << log;
  const long restored = std::stol(m[1]);
  EXPECT_GT(restored, 0);
  EXPECT_NE(log.find("from sequence " + std::to_string(restored + 1)), std::string::npos) << log;
  Process w = watcher("watch", 3.0);
  Process second = gateway("gw", 100, 0);
  ASSERT_EQ(second.wait(60s), 0) << second.read_err();
  EXPECT_NE(second.read_err().find("starting at frame_seq 201"), std::string::npos) << second.read_err();
  ASSERT_EQ(w.wait(60s), 0) << w.read_err();
}

TEST_F(Cluster, AControlSwitchesEveryShardToOneEpoch) {
  start_nats(1);
  init(3);
  std::vector<Process> shards;
  for (int k = 0; k < 3; ++k) shards.push_back(shard(std::to_string(k), "shard" + std::to_string(k)));
  for (auto& s : shards) ASSERT_TRUE(wait_for_log(s, "ready epoch", 20s));
  Process gw = gateway("gw", 150, 0);
  ASSERT_EQ(gw.wait(60s), 0) << gw.read_err();
  std::string out;
  ASSERT_EQ(run({"control", "--bus", urls(), "--iso", "0.1", "--normals", "spline"}, "control", &out), 0);
  std::smatch m;
  ASSERT_TRUE(std::regex_search(out, m, std::regex("ok, epoch ([0-9]+) \\(all 3 shards switched\\)"))) << out;
  const std::string epoch = m[1];
  for (auto& s : shards) EXPECT_TRUE(wait_for_log(s, "control applied iso=0.1 normals=spline epoch=" + epoch, 5s));
  Process w = watcher("watch", 1.5);
  ASSERT_EQ(w.wait(30s), 0) << w.read_err();
  offline(path("gw.nrrd"), path("offline.ply"), {"--iso", "0.1", "--normals", "spline"});
  EXPECT_TRUE(test::same_ply(path("watch.ply"), path("offline.ply")));
}

TEST_F(Cluster, ABusThatIsDownIsRetriedWithReadyz503Meanwhile) {
  const int port = test::free_tcp_port(), metrics = test::free_tcp_port();
  const std::string url = "nats://127.0.0.1:" + std::to_string(port);
  Process s = Process::start({test::bin("server/isostreamd"), "--bus", url, "--shard", "0", "--publish",
                              "tcp://127.0.0.1:*", "--snapshot", "tcp://127.0.0.1:*", "--metrics",
                              "127.0.0.1:" + std::to_string(metrics)},
                             path("shard0"));
  ASSERT_TRUE(wait_for_log(s, "retrying in", 10s)) << s.read_out();
  const std::string readyz = "http://127.0.0.1:" + std::to_string(metrics) + "/readyz";
  EXPECT_EQ(http::get_status(readyz, 1000), 503);
  // The bus comes up on that port and the cluster is made: the shard goes on.
  std::filesystem::create_directories(path("nats"));
  std::ofstream(path("nats/n0.conf")) << "listen: 127.0.0.1:" << port << "\njetstream { store_dir: \"" << path("nats/n0")
                                      << "\" }\n";
  Process bus = Process::start({test::kNatsServer, "-c", path("nats/n0.conf")}, path("nats/n0-log"));
  std::this_thread::sleep_for(1s);
  ASSERT_EQ(run({"cluster", "init", "--bus", url, "--shards", "1", "--field", "six-peaks", "--n", "24", "--iso", "0"},
                "init"),
            0);
  ASSERT_TRUE(wait_for_log(s, "ready epoch", 30s)) << s.read_out();
  int status = 0;
  for (int i = 0; i < 50 && status != 200; ++i, std::this_thread::sleep_for(100ms)) status = http::get_status(readyz, 1000);
  EXPECT_EQ(status, 200);
  EXPECT_EQ(s.wait(0ms), -1) << "still running";  // never crashed
}

TEST_F(Cluster, LosingOneOfThreeNatsNodesLosesNothing) {
  start_nats(3);
  init(2);
  Process s0 = shard("0", "shard0"), s1 = shard("1", "shard1");
  ASSERT_TRUE(wait_for_log(s0, "ready epoch", 30s)) << s0.read_out();
  ASSERT_TRUE(wait_for_log(s1, "ready epoch", 30s)) << s1.read_out();
  Process gw = gateway("gw", 600, 200);
  std::this_thread::sleep_for(1200ms);
  nats_->kill(2);
  ASSERT_EQ(gw.wait(90s), 0) << gw.read_err();  // every frame acknowledged, with a node gone
  ASSERT_TRUE(wait_settled(90s));
  EXPECT_EQ(applied({"shard0", "shard1"}), pieces_sent(gw.read_err())) << "every piece applied once";
  EXPECT_GE(stored_pieces(), pieces_sent(gw.read_err()));
  Process w = watcher("watch", 1.5);
  ASSERT_EQ(w.wait(60s), 0) << w.read_err();
  offline(path("gw.nrrd"), path("offline.ply"));
  EXPECT_TRUE(test::same_ply(path("watch.ply"), path("offline.ply")));
}

// The shipped users (deploy/cluster/nats-users.conf): each role does its
// job, a gateway's credentials cannot send a Control and a subscriber's
// cannot send frames.
TEST_F(Cluster, NatsPermissionsKeepEveryRoleToItsJob) {
  for (const char* role : {"OPERATOR", "SHARD", "GATEWAY", "SUBSCRIBER"})
    setenv((std::string("ISO_") + role + "_PASSWORD").c_str(), (std::string("pw-") + role).c_str(), 1);
  start_nats(1, std::string(ISOSTREAM_SOURCE_DIR) + "/deploy/cluster/nats-users.conf");
  auto as = [](const char* user, const char* role) {
    return std::vector<std::string>{"--bus-user", user, "--bus-password", std::string("pw-") + role};
  };
  init(2, as("operator", "OPERATOR"));
  Process s0 = shard("0", "shard0", as("shard", "SHARD")), s1 = shard("1", "shard1", as("shard", "SHARD"));
  ASSERT_TRUE(wait_for_log(s0, "ready epoch", 20s)) << s0.read_out();
  ASSERT_TRUE(wait_for_log(s1, "ready epoch", 20s)) << s1.read_out();
  auto gw_args = as("gateway", "GATEWAY");
  Process gw = gateway("gw", 100, 0, gw_args);
  ASSERT_EQ(gw.wait(60s), 0) << gw.read_err();  // a gateway may send frames

  // A subscriber may follow the surface.
  std::vector<std::string> watch{"watch", "--bus", urls(), "--out", dir.string(), "--name", "watch", "--duration", "1",
                                 "--no-glb", "--no-png", "--quiet"};
  for (const auto& a : as("subscriber", "SUBSCRIBER")) watch.push_back(a);
  ASSERT_EQ(run(watch, "watch"), 0);
  EXPECT_GT(test::json_field(Process::slurp(path("watch.out")), "bricks"), 10);

  // A gateway may not send a Control...
  std::vector<std::string> control{"control", "--bus", urls(), "--iso", "0.2", "--timeout", "2"};
  for (const auto& a : gw_args) control.push_back(a);
  control.insert(control.begin(), test::bin("client/isostream"));
  Process c = Process::start(control, path("control-as-gateway"));
  EXPECT_NE(c.wait(60s), 0);
  EXPECT_NE(c.read_err().find("Permissions Violation"), std::string::npos) << c.read_err();
  // ...and the config is as it was.
  std::string status;
  ASSERT_EQ(run({"cluster", "status", "--bus", urls(), "--bus-user", "operator", "--bus-password", "pw-OPERATOR"},
                "status", &status),
            0);
  EXPECT_NE(status.find("iso 0,"), std::string::npos) << status;
  // A subscriber may not send frames.
  Process bad = gateway("sub", 5, 0, {"--bus-user", "subscriber", "--bus-password", "pw-SUBSCRIBER", "--ack-timeout", "3"});
  EXPECT_NE(bad.wait(60s), 0);
  EXPECT_NE(bad.read_err().find("Permissions Violation"), std::string::npos) << bad.read_err();
  // Nor publish a piece on the frames subjects itself.
  {
    bus::BusOptions o;
    o.urls = bus::parse_bus_urls(urls());
    o.user = "subscriber";
    o.password = "pw-SUBSCRIBER";
    o.timeout = 1000ms;
    auto conn = bus::Connection::open(o);
    bus::AsyncPublisher pub(conn);
    pub.publish("iso.frames.0.sub", "piece", "sub.0.1.0");
    pub.drain(5000ms);
    const auto r = pub.take_results();
    EXPECT_TRUE(r.acked.empty());
    EXPECT_EQ(r.failed.size(), 1u);
    EXPECT_NE(conn.last_async_error().find("Permissions Violation for Publish to \"iso.frames.0.sub\""), std::string::npos)
        << conn.last_async_error();
  }
  // An operator may.
  std::vector<std::string> ok{"control", "--bus", urls(), "--iso", "0.2"};
  for (const auto& a : as("operator", "OPERATOR")) ok.push_back(a);
  EXPECT_EQ(run(ok, "control-as-operator"), 0);
}

// `cluster init --init VOLUME` sends the volume to the shards as frames:
// the shards' union is the volume's offline surface.
TEST_F(Cluster, AVolumeGivenToInitReachesEveryShard) {
  start_nats(1);
  Grid g = sample_field(Field::SixPeaks, 30);
  for (std::size_t p = 0; p < g.size(); p += 17) g.valid.set(p, false);  // dropouts in the file
  save_nrrd(g, path("start.nrrd"));
  std::string out;
  ASSERT_EQ(run({"cluster", "init", "--bus", urls(), "--shards", "3", "--init", path("start.nrrd"), "--iso", "0",
                 "--brick", "8"},
                "init", &out),
            0);
  EXPECT_NE(out.find("frames sent and acknowledged"), std::string::npos) << out;
  std::vector<Process> shards;
  for (int k = 0; k < 3; ++k) shards.push_back(shard(std::to_string(k), "shard" + std::to_string(k)));
  for (auto& s : shards) ASSERT_TRUE(wait_for_log(s, "caught up with its stream", 30s)) << s.read_out();
  Process w = watcher("watch", 1.5);
  ASSERT_EQ(w.wait(30s), 0) << w.read_err();
  offline(path("start.nrrd"), path("offline.ply"));
  EXPECT_TRUE(test::same_ply(path("watch.ply"), path("offline.ply")));
}

TEST_F(Cluster, InitRefusesAMapTheGridCannotHoldAndASecondInit) {
  start_nats(1);
  std::string out;
  Process p = Process::start({test::bin("client/isostream"), "cluster", "init", "--bus", urls(), "--shards", "100",
                              "--field", "six-peaks", "--n", "24", "--iso", "0", "--brick", "16"},
                             path("bad"));
  EXPECT_NE(p.wait(30s), 0);
  EXPECT_NE(p.read_err().find("2x2x2 bricks of 16 cannot be split into 100 shards"), std::string::npos) << p.read_err();
  init(2);
  Process again = Process::start({test::bin("client/isostream"), "cluster", "init", "--bus", urls(), "--shards", "2",
                                  "--field", "six-peaks", "--n", "40", "--iso", "0"},
                                 path("again"));
  EXPECT_NE(again.wait(30s), 0);
  EXPECT_NE(again.read_err().find("initialised already"), std::string::npos) << again.read_err();
}

}  // namespace
}  // namespace isostream
