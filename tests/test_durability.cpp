// Durable state and acknowledged frames, with the real programs as
// processes, real sockets and the real LMDB store: kill -9 at random moments
// loses no frame and applies none twice; a clean restart keeps epoch and seq
// so a subscriber never resyncs; damaged or foreign stores are refused by
// name; a full disk stops acks and readiness until space returns.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/mount.h>
#include <sys/socket.h>

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <future>
#include <random>
#include <thread>

#include "isostream/subscriber/clone_client.hpp"
#include "isostream/gateway/gateway_link.hpp"
#include "isostream/io/mesh_io.hpp"
#include "isostream/server/http.hpp"
#include "support/daemon_harness.hpp"
#include "support/process.hpp"
#include "support/same_ply.hpp"
#include "support/scratch_test.hpp"

namespace isostream {
namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;
using test::Process;
using test::same_ply;

class Durability : public test::ScratchTest {
 protected:
  Durability() : ScratchTest("isostream_durable_") {}
  std::string frames = test::unique_ipc("f"), pub = test::unique_ipc("p"), snap = test::unique_ipc("s");
  std::string state = (dir / "state").string();

  Process daemon(const std::string& tag, std::vector<std::string> extra = {}, int n = 40) {
    std::vector<std::string> argv = {test::bin("server/isostreamd"), "--field", "six-peaks", "--n", std::to_string(n),
                                     "--iso", "0", "--brick", "8", "--tick-ms", "5", "--frames", frames, "--publish",
                                     pub, "--snapshot", snap, "--state-dir", state, "--log-level", "warn"};
    if (std::find(extra.begin(), extra.end(), "--metrics") == extra.end()) extra.insert(extra.end(), {"--metrics", ""});
    argv.insert(argv.end(), extra.begin(), extra.end());
    return Process::start(argv, path(tag));
  }
  Process gateway(const std::string& tag, int count, int rate, const std::string& save, std::uint64_t seed,
                  const std::string& evolve = "drift") {
    return Process::start({test::bin("client/isostream"), "gateway", "--field", "six-peaks", "--n", "40", "--evolve",
                           evolve, "--dropout", "0.05", "--box", "8", "--rate", std::to_string(rate), "--count",
                           std::to_string(count), "--connect", frames, "--publish", pub, "--snapshot", snap, "--id",
                           "gw", "--seed", std::to_string(seed), "--save-grid", save, "--ack-timeout", "60",
                           "--resend-ms", "300", "--connect-timeout", "20"},
                          path(tag));
  }
  // A GatewayLink's options for this test's daemon.
  gateway::LinkOptions link_options(std::chrono::milliseconds connect_timeout = 10000ms,
                                   std::chrono::milliseconds resend_after = 1000ms) const {
    gateway::LinkOptions o;
    o.frames_endpoint = frames;
    o.publish_endpoint = pub;
    o.snapshot_endpoint = snap;
    o.connect_timeout = connect_timeout;
    o.resend_after = resend_after;
    return o;
  }
  // Where the daemon says the gateway's stream stands (its committed record).
  std::pair<std::uint64_t, std::uint64_t> stream_standing() {
    zmq::context_t ctx;
    gateway::GatewayLink q(ctx, link_options(), "gw", 0);
    const std::uint64_t next = q.open();
    return {next - 1, q.stats().daemon_applied};
  }
  // The daemon's surface now, through the client library, as a PLY file.
  void snapshot_ply(const std::string& out) {
    zmq::context_t ctx;
    subscriber::CloneClient c(ctx, {pub, snap, 10000ms});
    c.sync();
    write_ply(c.store().merged(), out);
  }
  void extract(std::vector<std::string> args, const std::string& out) {
    args.insert(args.begin(), {test::bin("client/isostream"), "extract"});
    args.insert(args.end(), {"--iso", "0", "-o", out});
    Process x = Process::start(args, path("extract"));
    ASSERT_EQ(x.wait(60s), 0) << x.read_err();
  }
  // After the daemon stopped: its store holds exactly the grid the gateway
  // sent (no frame lost, none applied twice: the data alone, --missing hole,
  // equals the saved grid's), and the surface it served is the store's
  // (isostream extract --state-dir: the data with its sample histories).
  void expect_store_matches(const std::string& served_ply, const std::string& sent_nrrd,
                            const std::string& store_dir) {
    extract({sent_nrrd, "--missing", "hole"}, path("sent-data.ply"));
    extract({"--state-dir", store_dir, "--missing", "hole"}, path("store-data.ply"));
    EXPECT_TRUE(same_ply(path("store-data.ply"), path("sent-data.ply"))) << "the stored data is not the data sent";
    extract({"--state-dir", store_dir}, path("store.ply"));
    EXPECT_TRUE(same_ply(served_ply, path("store.ply"))) << "the surface served is not the stored state's";
  }
};

TEST_F(Durability, KillNineAtRandomMomentsLosesNoFrameAndAppliesNoneTwice) {
  const int frames_total = 5000;
  Process d = daemon("daemon0");
  Process gw = gateway("gw", frames_total, 500, path("final.nrrd"), 3);
  std::mt19937 rng(20261216);
  std::uniform_int_distribution<int> pause_ms(150, 700);
  int kills = 0;
  for (; kills < 10; ++kills) {
    std::this_thread::sleep_for(std::chrono::milliseconds(pause_ms(rng)));
    d.signal(SIGKILL);
    EXPECT_EQ(d.wait(5s), 128 + SIGKILL);
    d = daemon("daemon" + std::to_string(kills + 1));
  }
  ASSERT_EQ(gw.wait(120s), 0) << gw.read_err() << Process::slurp(d.err);
  const auto [durable, applied] = stream_standing();
  EXPECT_EQ(durable, std::uint64_t(frames_total));
  EXPECT_EQ(applied, std::uint64_t(frames_total)) << "frames applied more than once or not at all";
  EXPECT_NE(gw.read_err().find("acked to frame_seq " + std::to_string(frames_total)), std::string::npos)
      << gw.read_err();
  snapshot_ply(path("daemon.ply"));
  d.signal(SIGTERM);
  EXPECT_EQ(d.wait(5s), 0) << Process::slurp(d.err);
  expect_store_matches(path("daemon.ply"), path("final.nrrd"), state);
}

using test::corner_frame;

TEST_F(Durability, FramesLostWithADaemonThatNeverCommittedThemAreResentNotSkipped) {
  Process d = daemon("daemon0");
  zmq::context_t ctx;
  gateway::GatewayLink link(ctx, link_options(10000ms, 500ms), "gw", 0);
  ASSERT_EQ(link.open(), 1u);
  std::this_thread::sleep_for(300ms);  // the frame connection's handshake done: sends go out at once
  // Frames 1..50 go into a daemon that never reads them, then dies: no
  // record of the stream was ever committed.
  d.signal(SIGSTOP);
  for (std::uint64_t seq = 1; seq <= 50; ++seq) link.send(corner_frame(seq));
  link.pump(100ms);
  d.signal(SIGKILL);
  EXPECT_EQ(d.wait(5s), 128 + SIGKILL);
  d = daemon("daemon1");
  // The restarted daemon first sees 51: it must not start the stream there.
  for (std::uint64_t seq = 51; seq <= 60; ++seq) link.send(corner_frame(seq));
  ASSERT_TRUE(link.flush(30s)) << Process::slurp(d.err);
  EXPECT_EQ(link.acked_seq(), 60u);
  const auto [durable, applied] = stream_standing();
  EXPECT_EQ(durable, 60u);
  EXPECT_EQ(applied, 60u) << "frames 1..50 were skipped";
  d.signal(SIGTERM);
  EXPECT_EQ(d.wait(5s), 0) << Process::slurp(d.err);
}

TEST_F(Durability, AStreamTheDaemonForgotIsReopenedAtTheOldestUnacknowledgedFrame) {
  Process d = daemon("daemon0");
  zmq::context_t ctx;
  gateway::GatewayLink link(ctx, link_options(10000ms, 500ms), "gw", 0);
  ASSERT_EQ(link.open(), 1u);
  for (std::uint64_t seq = 1; seq <= 20; ++seq) link.send(corner_frame(seq));
  ASSERT_TRUE(link.flush(30s));
  d.signal(SIGTERM);
  ASSERT_EQ(d.wait(5s), 0) << Process::slurp(d.err);
  // A deliberate fresh start: the daemon knows nothing of the stream, and
  // in-order frames past 1 are refused until the link re-opens it.
  d = daemon("daemon1", {"--state-reset"});
  for (std::uint64_t seq = 21; seq <= 30; ++seq) link.send(corner_frame(seq));
  ASSERT_TRUE(link.flush(30s)) << Process::slurp(d.err);
  EXPECT_EQ(link.stats().reopens, 1u);
  const auto [durable, applied] = stream_standing();
  EXPECT_EQ(durable, 30u);
  EXPECT_EQ(applied, 10u);  // this daemon's life: 21..30, once each
  d.signal(SIGTERM);
  EXPECT_EQ(d.wait(5s), 0) << Process::slurp(d.err);
}

TEST_F(Durability, ALinkToldToWaitANegativeTimeDoesNotWaitForEver) {
  // A gateway pacing its frames computes its wait from a deadline; under
  // load that deadline can pass between the check and the call, and the
  // wait comes out as -1 ms, which zmq_poll takes as "for ever". A link
  // whose daemon died with its frames then waited for an ack that never
  // came, and its ack timeout never fired (the kill -9 test hung so).
  zmq::context_t ctx;
  gateway::GatewayLink link(ctx, link_options(), "gw", 0);  // no daemon: no ack will ever come
  link.send(corner_frame(1));
  std::promise<void> returned;
  std::thread t([&] {
    try {
      link.pump(-1ms);
      link.pump(-1000ms);
    } catch (const zmq::error_t&) {  // the context shut down under a wait that never ended
    }
    returned.set_value();
  });
  const bool in_time = returned.get_future().wait_for(10s) == std::future_status::ready;
  if (!in_time) ctx.shutdown();  // ends the poll, so the test can report instead of hanging
  t.join();
  EXPECT_TRUE(in_time) << "pump() with a negative wait blocked";
  EXPECT_EQ(link.unacked(), 1u);
}

TEST_F(Durability, AQuestionAskedOfADaemonThatDiedIsAskedAgainOfTheNextOne) {
  // A stream query, then a snapshot request, each taken by a "daemon" that
  // dies before answering (a ROUTER that reads the question and closes: a
  // daemon killed between reading a request and its answer). The question
  // is gone with it; the client must ask the next daemon instead of
  // waiting out its timeout.
  zmq::context_t ctx;
  auto swallow_one_request = [&] {
    zmq::socket_t dying(ctx, zmq::socket_type::router);
    dying.set(zmq::sockopt::linger, 0);
    dying.bind(snap);
    zmq::pollitem_t item{dying.handle(), 0, ZMQ_POLLIN, 0};
    zmq::poll(&item, 1, 10000ms);
    ASSERT_TRUE(item.revents & ZMQ_POLLIN) << "no request came";
    (void)proto::receive(dying, true);
  };
  auto asked = std::async(std::launch::async, [&] {
    gateway::GatewayLink q(ctx, link_options(8000ms), "gw", 0);
    return q.open();
  });
  swallow_one_request();
  Process d = daemon("daemon0");
  EXPECT_NO_THROW(EXPECT_EQ(asked.get(), 1u));
  d.signal(SIGTERM);
  EXPECT_EQ(d.wait(5s), 0) << Process::slurp(d.err);

  auto synced = std::async(std::launch::async, [&] {
    subscriber::CloneClient c(ctx, {pub, snap, 8000ms});
    c.sync();
    return c.store().bricks();
  });
  swallow_one_request();
  d = daemon("daemon1");
  EXPECT_NO_THROW(EXPECT_GT(synced.get(), 0u));
  d.signal(SIGTERM);
  EXPECT_EQ(d.wait(5s), 0) << Process::slurp(d.err);
}

TEST_F(Durability, ACleanRestartKeepsEpochAndSeqSoASubscriberNeverResyncs) {
  Process d = daemon("daemon1");
  {
    Process gw = gateway("gw1", 300, 300, path("first.nrrd"), 4);
    ASSERT_EQ(gw.wait(60s), 0) << gw.read_err();
  }
  zmq::context_t ctx;
  subscriber::CloneClient c(ctx, {pub, snap, 10000ms});
  c.sync();
  const std::uint64_t epoch = c.epoch();
  d.signal(SIGTERM);
  ASSERT_EQ(d.wait(5s), 0) << Process::slurp(d.err);
  d = daemon("daemon2");
  // The second run continues the stream (its first frame_seq is 301) and
  // changes the surface; the subscriber follows across the restart.
  Process gw = gateway("gw2", 300, 300, path("second.nrrd"), 5, "pulse");
  while (gw.pid > 0 && waitpid(gw.pid, nullptr, WNOHANG) == 0) c.poll(50ms);
  gw.pid = -1;
  EXPECT_NE(gw.read_err().find("starting at frame_seq 301"), std::string::npos) << gw.read_err();
  for (int i = 0; i < 100; ++i) c.poll(30ms);  // the last deltas and a heartbeat
  EXPECT_EQ(c.epoch(), epoch);
  EXPECT_EQ(c.stats().resyncs, 0u);
  EXPECT_EQ(c.stats().gaps, 0u);
  EXPECT_GT(c.stats().deltas_applied, 0u);
  write_ply(c.store().merged(), path("subscriber.ply"));
  const auto [durable, applied] = stream_standing();
  EXPECT_EQ(durable, 600u);
  EXPECT_EQ(applied, 600u);
  d.signal(SIGTERM);
  EXPECT_EQ(d.wait(5s), 0);
  expect_store_matches(path("subscriber.ply"), path("second.nrrd"), state);
}

TEST_F(Durability, DamagedOrForeignStoresAreRefusedByNameAndResetStartsFresh) {
  {
    Process d = daemon("first");
    zmq::context_t ctx;
    subscriber::CloneClient c(ctx, {pub, snap, 10000ms});
    c.sync();  // up, and its initial state committed
    d.signal(SIGTERM);
    ASSERT_EQ(d.wait(5s), 0) << Process::slurp(d.err);
  }
  // Another grid than the store's.
  Process other = daemon("other", {}, 32);
  EXPECT_EQ(other.wait(10s), 1);
  EXPECT_NE(other.read_err().find("holds a 40x40x40 grid"), std::string::npos) << other.read_err();
  EXPECT_NE(other.read_err().find("data.mdb"), std::string::npos) << other.read_err();
  // Emptied: an error naming the file and --state-reset, not a new epoch.
  fs::resize_file(fs::path(state) / "data.mdb", 0);
  Process emptied = daemon("emptied");
  EXPECT_EQ(emptied.wait(10s), 1);
  EXPECT_NE(emptied.read_err().find("data.mdb: empty (0 bytes)"), std::string::npos) << emptied.read_err();
  EXPECT_NE(emptied.read_err().find("--state-reset"), std::string::npos) << emptied.read_err();
  // Garbage where the store was.
  {
    std::ofstream junk(fs::path(state) / "data.mdb", std::ios::binary);
    junk << std::string(20000, '\x5a');
  }
  Process bad = daemon("bad");
  EXPECT_EQ(bad.wait(10s), 1);
  EXPECT_NE(bad.read_err().find((fs::path(state) / "data.mdb").string()), std::string::npos) << bad.read_err();
  // --state-reset: a fresh start on the same folder.
  Process fresh = daemon("fresh", {"--state-reset"});
  {
    zmq::context_t ctx;
    subscriber::CloneClient c(ctx, {pub, snap, 10000ms});
    EXPECT_NO_THROW(c.sync());
    EXPECT_GT(c.store().bricks(), 0u);
  }
  fresh.signal(SIGTERM);
  EXPECT_EQ(fresh.wait(5s), 0) << fresh.read_err();
}

TEST_F(Durability, AFullDiskStopsAcksAndReadinessUntilSpaceReturns) {
  const fs::path mnt = dir / "small-disk";
  fs::create_directories(mnt);
  if (mount("tmpfs", mnt.c_str(), "tmpfs", 0, "size=8m") != 0)
    GTEST_SKIP() << "cannot mount a tmpfs here (" << std::strerror(errno) << "); needs root or CAP_SYS_ADMIN";
  struct Unmount {
    fs::path p;
    ~Unmount() { umount2(p.c_str(), MNT_DETACH); }
  } unmount{mnt};
  state = (mnt / "state").string();
  const int port = test::free_tcp_port();
  const std::string base = "http://127.0.0.1:" + std::to_string(port);
  Process d = daemon("daemon", {"--metrics", "127.0.0.1:" + std::to_string(port)});
  for (int i = 0; i < 500 && server::http_get_status(base + "/readyz", 200) != 200; ++i) std::this_thread::sleep_for(20ms);
  ASSERT_EQ(server::http_get_status(base + "/readyz", 1000), 200) << Process::slurp(d.err);
  // Fill the disk.
  {
    std::ofstream fill(mnt / "filler", std::ios::binary);
    const std::string mib(1 << 20, '\0');
    for (int i = 0; i < 16 && fill; ++i) fill << mib << std::flush;
  }
  Process gw = gateway("gw", 600, 200, path("final.nrrd"), 6);
  std::string metrics;
  bool refused = false;
  for (int i = 0; i < 200 && !refused; ++i) {
    std::this_thread::sleep_for(50ms);
    refused = server::http_get_status(base + "/readyz", 1000) == 503;
  }
  EXPECT_TRUE(refused) << "readyz kept answering 200 on a full disk";
  server::http_get_status(base + "/metrics", 1000, &metrics);
  EXPECT_NE(metrics.find("isostream_store_ok 0"), std::string::npos);
  EXPECT_EQ(metrics.find("isostream_store_failures_total 0\n"), std::string::npos);
  std::this_thread::sleep_for(1s);
  EXPECT_EQ(waitpid(gw.pid, nullptr, WNOHANG), 0) << "the gateway finished without acks";
  // The log names the cause: the full file system, not just an I/O error.
  EXPECT_NE((d.read_out() + d.read_err()).find("bytes free: it is full"), std::string::npos) << d.read_out();
  EXPECT_EQ(server::http_get_status(base + "/healthz", 1000), 200) << "the daemon must keep running";
  // Space returns: acks resume, the gateway finishes with everything applied.
  fs::remove(mnt / "filler");
  ASSERT_EQ(gw.wait(90s), 0) << gw.read_err();
  EXPECT_EQ(server::http_get_status(base + "/readyz", 1000), 200);
  const auto [durable, applied] = stream_standing();
  EXPECT_EQ(durable, 600u);
  EXPECT_EQ(applied, 600u);
  snapshot_ply(path("daemon.ply"));
  d.signal(SIGTERM);
  EXPECT_EQ(d.wait(5s), 0);
  expect_store_matches(path("daemon.ply"), path("final.nrrd"), state);
}

}  // namespace
}  // namespace isostream
