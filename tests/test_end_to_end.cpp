// End to end with the real programs as processes over ipc:// sockets:
// isostreamd + isostream gateway + isostream watch (two, one late), compared
// with an offline `isostream extract` of the gateway's final grid; watcher
// restart, daemon restart (new epoch) and a garbage-sending gateway.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <thread>

#include "isostream/gateway/recording.hpp"
#include "isostream/http/server.hpp"
#include "isostream/subscriber/clone_client.hpp"
#include "isostream/fields.hpp"
#include "isostream/io/mesh_io.hpp"
#include "isostream/io/volume_io.hpp"
#include "isostream/random.hpp"
#include "isostream/proto/transport.hpp"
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

class EndToEnd : public test::ScratchTest {
 protected:
  EndToEnd() : ScratchTest("isostream_e2e_") {}
  std::string frames = test::unique_ipc("f"), pub = test::unique_ipc("p"), snap = test::unique_ipc("s");
  // `extra`: by default spatial estimation only (--history-frames 0), whose
  // surface an offline extraction of the gateway's saved grid reproduces; a
  // daemon with sample histories is reproduced from its --state-dir instead
  // (RecordedFramesReplayToTheSameSurface).
  Process daemon(const std::string& tag, const std::vector<std::string>& extra = {"--history-frames", "0"}) {
    std::vector<std::string> argv{test::bin("server/isostreamd"), "--field", "six-peaks", "--n", "40", "--iso", "0",
                                  "--brick", "8", "--tick-ms", "5", "--frames", frames, "--publish", pub, "--snapshot", snap,
                                  "--metrics", "", "--log-level", "warn"};
    argv.insert(argv.end(), extra.begin(), extra.end());
    return Process::start(argv, path(tag));
  }
  Process watcher(const std::string& name, double idle_exit) {
    return Process::start({test::bin("client/isostream"), "watch", "--publish", pub, "--snapshot", snap, "--out",
                           dir.string(), "--name", name, "--interval", "0", "--idle-exit", std::to_string(idle_exit),
                           "--no-glb", "--width", "160", "--height", "120", "--quiet"},
                          path(name));
  }
  // Box by box at 500 frames/s: the frames take a while, so the watchers
  // started before the gateway follow them as deltas.
  Process gateway(const std::string& name, int count, const std::string& save) {
    return Process::start({test::bin("client/isostream"), "gateway", "--field", "six-peaks", "--n", "40", "--evolve",
                           "drift", "--dropout", "0.1", "--box", "8", "--rate", "500", "--sampling", "box",
                           "--count", std::to_string(count),
                           "--connect", frames, "--publish", pub, "--snapshot", snap, "--id", name, "--seed", "7", "--save-grid", save},
                          path(name));
  }
  void offline(const std::string& grid, const std::string& out, const std::vector<std::string>& extra = {}) {
    // The defaults on both sides (--missing estimate --normals auto): the
    // daemon's surface must equal an offline extraction of the same grid.
    std::vector<std::string> argv{test::bin("client/isostream"), "extract"};
    if (!grid.empty()) argv.push_back(grid);
    argv.insert(argv.end(), {"--iso", "0", "-o", out});
    argv.insert(argv.end(), extra.begin(), extra.end());
    Process x = Process::start(argv, path("extract"));
    ASSERT_EQ(x.wait(60s), 0) << x.read_err();
  }
};

TEST_F(EndToEnd, TwoWatchersOneLateConvergeToOfflineExtractDespiteAGarbageGateway) {
  Process d = daemon("daemon");
  Process early = watcher("early", 2.0);
  Process gw = gateway("gw", 400, path("final.nrrd"));
  // A misbehaving gateway on the same socket: garbage of every shape.
  std::thread garbage([&] {
    zmq::context_t ctx;
    zmq::socket_t push(ctx, zmq::socket_type::push);
    push.set(zmq::sockopt::linger, 500);
    push.connect(frames);
    for (int i = 0; i < 200; ++i) {
      std::string junk(std::size_t(1 + uniform01(3, 1, std::uint64_t(i)) * 300), char(i));
      if (i % 3 == 0) push.send(zmq::buffer(junk), zmq::send_flags::none);
      else proto::send(push, "F/evil", proto::make_header(proto::Kind::Frame, 0, 0), junk);
      std::this_thread::sleep_for(2ms);
    }
  });
  std::this_thread::sleep_for(400ms);
  Process late = watcher("late", 2.0);
  ASSERT_EQ(gw.wait(30s), 0) << gw.read_err();
  garbage.join();
  ASSERT_EQ(early.wait(30s), 0) << early.read_err();
  ASSERT_EQ(late.wait(30s), 0) << late.read_err();
  offline(path("final.nrrd"), path("offline.ply"));
  EXPECT_TRUE(same_ply(path("early.ply"), path("offline.ply")));
  EXPECT_TRUE(same_ply(path("late.ply"), path("offline.ply")));
  EXPECT_GT(test::json_field(early.read_out(), "deltas"), 100);
  EXPECT_TRUE(fs::exists(path("early.png")));
  d.signal(SIGTERM);
  EXPECT_EQ(d.wait(5s), 0);
  EXPECT_NE(d.read_out().find("frame rejected"), std::string::npos);  // the garbage was seen and refused
}

TEST_F(EndToEnd, AKilledWatcherRestartsAndResyncs) {
  Process d = daemon("daemon");
  Process w1 = watcher("w", 30.0);
  Process gw = gateway("gw", 400, path("final.nrrd"));
  std::this_thread::sleep_for(300ms);
  w1.signal(SIGKILL);
  EXPECT_NE(w1.wait(5s), 0);
  Process w2 = watcher("w", 2.0);
  ASSERT_EQ(gw.wait(30s), 0) << gw.read_err();
  ASSERT_EQ(w2.wait(30s), 0) << w2.read_err();
  // One snapshot, or two: the SUB's subscription reaches the daemon
  // asynchronously, and on a loaded machine a delta published after the
  // snapshot but before that is lost, so the Clone client sees the gap and
  // resyncs at once (seen in CI). More would mean it keeps falling behind.
  const long snapshots = test::json_field(w2.read_out(), "snapshots");
  EXPECT_GE(snapshots, 1);
  EXPECT_LE(snapshots, 2);
  offline(path("final.nrrd"), path("offline.ply"));
  EXPECT_TRUE(same_ply(path("w.ply"), path("offline.ply")));
}

TEST_F(EndToEnd, ADaemonRestartMakesEveryWatcherResyncToTheNewEpoch) {
  Process d1 = daemon("daemon1");
  Process a = watcher("a", 4.0), b = watcher("b", 4.0);
  Process gw = gateway("gw", 100, path("ignored.nrrd"));
  ASSERT_EQ(gw.wait(30s), 0) << gw.read_err();
  d1.signal(SIGTERM);
  ASSERT_EQ(d1.wait(5s), 0);
  Process d2 = daemon("daemon2");  // same endpoints, fresh epoch, the field at t = 0
  ASSERT_EQ(a.wait(30s), 0) << a.read_err();
  ASSERT_EQ(b.wait(30s), 0) << b.read_err();
  for (Process* w : {&a, &b}) {
    EXPECT_GE(test::json_field(w->read_out(), "epoch_changes"), 1) << w->read_out();
    EXPECT_GE(test::json_field(w->read_out(), "resyncs"), 1);
  }
  // Both now show the restarted daemon's surface: the clean field.
  Process x = Process::start({test::bin("client/isostream"), "extract", "--field", "six-peaks", "--n", "40", "--iso",
                              "0", "-o", path("field.ply")},
                             path("extract"));
  ASSERT_EQ(x.wait(60s), 0);
  EXPECT_TRUE(same_ply(path("a.ply"), path("field.ply")));
  EXPECT_TRUE(same_ply(path("b.ply"), path("field.ply")));
  d2.signal(SIGTERM);
  EXPECT_EQ(d2.wait(5s), 0);
}

TEST_F(EndToEnd, RecordedFramesReplayToTheSameSurface) {
  // Record a run against one daemon, replay the file to a fresh one: both end
  // with the same data as the grid the gateway saved, and with the same
  // sample histories (space-time estimation, the default), so the same
  // surface, which an offline extraction of either's --state-dir reproduces.
  {
    Process d = daemon("daemon1", {"--state-dir", path("state1")});
    Process gw = Process::start({test::bin("client/isostream"), "gateway", "--field", "six-peaks", "--n", "40",
                                 "--evolve", "pulse", "--dropout", "0.05", "--box", "8", "--rate", "0", "--count",
                                 "200", "--connect", frames, "--publish", pub, "--snapshot", snap, "--record", path("frames.rec"), "--save-grid",
                                 path("final.nrrd")},
                                path("recorder"));
    ASSERT_EQ(gw.wait(30s), 0) << gw.read_err();
    d.signal(SIGTERM);
    ASSERT_EQ(d.wait(5s), 0);
  }
  Process d = daemon("daemon2", {"--state-dir", path("state2")});
  Process w = watcher("replayed", 2.0);
  Process gw = Process::start({test::bin("client/isostream"), "gateway", "--replay", path("frames.rec"), "--rate", "0",
                               "--connect", frames, "--publish", pub, "--snapshot", snap, "--id", "replayer"},
                              path("replayer"));
  ASSERT_EQ(gw.wait(30s), 0) << gw.read_err();
  EXPECT_NE(gw.read_err().find("sent 200 frames"), std::string::npos) << gw.read_err();
  ASSERT_EQ(w.wait(30s), 0) << w.read_err();
  d.signal(SIGTERM);
  ASSERT_EQ(d.wait(5s), 0);
  // The data: both stores hold the grid the gateway saved.
  offline(path("final.nrrd"), path("sent-data.ply"), {"--missing", "hole"});
  for (const char* state : {"state1", "state2"}) {
    offline("", path(std::string(state) + "-data.ply"), {"--state-dir", path(state), "--missing", "hole"});
    EXPECT_TRUE(same_ply(path(std::string(state) + "-data.ply"), path("sent-data.ply"))) << state;
  }
  // The surface: the replayed daemon's, from either store.
  for (const char* state : {"state1", "state2"}) {
    offline("", path(std::string(state) + ".ply"), {"--state-dir", path(state)});
    EXPECT_TRUE(same_ply(path("replayed.ply"), path(std::string(state) + ".ply"))) << state;
  }
  // The histories made a difference: without them (the saved grid alone)
  // the surface is another.
  offline(path("final.nrrd"), path("spatial.ply"));
  EXPECT_FALSE(same_ply(path("replayed.ply"), path("spatial.ply")));
}

// `isostream extract --state-dir` names what is wrong instead of making a
// store: a folder without one, and a store a running daemon holds.
TEST_F(EndToEnd, ExtractingAStateDirThatIsNotAStoppedDaemonsStoreIsAClearError) {
  auto extract = [&](const std::string& state, const std::string& tag) {
    Process x = Process::start({test::bin("client/isostream"), "extract", "--state-dir", state, "-o", path(tag + ".ply")},
                               path(tag));
    const int rc = x.wait(30s);
    EXPECT_NE(rc, 0) << tag;
    EXPECT_FALSE(fs::exists(path(tag + ".ply"))) << tag;
    return x.read_err();
  };
  fs::create_directories(path("empty"));
  EXPECT_NE(extract(path("empty"), "empty").find("no isostream state store in " + path("empty")), std::string::npos);
  EXPECT_FALSE(fs::exists(path("empty") + "/data.mdb")) << "extract made a store";
  Process d = daemon("daemon", {"--state-dir", path("held")});
  zmq::context_t ctx;
  subscriber::CloneClient c(ctx, {pub, snap, 10000ms});
  c.sync();  // the daemon has opened its store
  const std::string err = extract(path("held"), "held");
  EXPECT_NE(err.find("held"), std::string::npos) << err;
  EXPECT_NE(err.find("another"), std::string::npos) << err;
  d.signal(SIGTERM);
  EXPECT_EQ(d.wait(5s), 0);
}

TEST_F(EndToEnd, DaemonSettingsComeFromFlagsThenEnvironmentThenConfigFile) {
  std::ofstream(path("isostreamd.toml")) << "field = \"sphere\"\nn = 20\niso = 0.3\nbrick = 4\n";
  auto iso_of = [&](const std::string& tag, std::vector<std::string> extra_env, std::vector<std::string> extra_args) {
    std::vector<std::string> argv = {"/usr/bin/env"};
    for (auto& e : extra_env) argv.push_back(e);
    argv.insert(argv.end(), {test::bin("server/isostreamd"), "--config", path("isostreamd.toml"), "--frames", frames,
                             "--publish", pub, "--snapshot", snap, "--metrics", "", "--log-level", "warn"});
    for (auto& a : extra_args) argv.push_back(a);
    Process d = Process::start(argv, path(tag));
    zmq::context_t ctx;
    subscriber::CloneClient c(ctx, {pub, snap, 10000ms});
    c.sync();
    d.signal(SIGTERM);
    EXPECT_EQ(d.wait(5s), 0);
    EXPECT_EQ(c.grid_info().brick_size, 4);  // from the file in every case
    return c.grid_info().isovalue;
  };
  EXPECT_FLOAT_EQ(iso_of("file", {}, {}), 0.3f);
  EXPECT_FLOAT_EQ(iso_of("env", {"ISOSTREAM_ISO=0.2"}, {}), 0.2f);
  EXPECT_FLOAT_EQ(iso_of("flag", {"ISOSTREAM_ISO=0.2"}, {"--iso", "0.1"}), 0.1f);
}

TEST_F(EndToEnd, BadDaemonArgumentsAreStartUpErrorsNamingTheFlagAndValue) {
  auto fails_with = [&](std::vector<std::string> extra, const std::string& expect) {
    std::vector<std::string> argv = {test::bin("server/isostreamd"), "--field", "sphere", "--n", "12",
                                     "--frames", test::unique_ipc("f"), "--publish", test::unique_ipc("p"),
                                     "--snapshot", test::unique_ipc("s"), "--metrics", ""};
    argv.insert(argv.end(), extra.begin(), extra.end());
    Process d = Process::start(argv, path("bad"));
    const int rc = d.wait(10s);
    EXPECT_NE(rc, 0) << expect;
    EXPECT_NE(d.read_err().find(expect), std::string::npos) << d.read_err();
  };
  fails_with({"--frames", "bogus://x"}, "--frames 'bogus://x'");
  fails_with({"--frames", "tcp://127.0.0.1:99999"}, "--frames 'tcp://127.0.0.1:99999': the port must be 1-65535");
  fails_with({"--snapshot", "ipc:///nonexistent/dir/sock"}, "--snapshot 'ipc:///nonexistent/dir/sock'");
  fails_with({"--metrics", "127.0.0.1:abc"}, "--metrics '127.0.0.1:abc'");
  fails_with({"--metrics", "127.0.0.1:99999"}, "--metrics '127.0.0.1:99999'");
  fails_with({"--iso", "nan"}, "--iso must be finite");
  fails_with({"--max-frame-bytes", "0"}, "--max-frame-bytes");
  // A metrics port in use (here one this test holds) is refused, not shared.
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  ASSERT_EQ(::listen(fd, 1), 0);
  socklen_t len = sizeof a;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  const std::string busy = "127.0.0.1:" + std::to_string(ntohs(a.sin_port));
  fails_with({"--metrics", busy}, "--metrics '" + busy + "': cannot listen");
  ::close(fd);
}

TEST_F(EndToEnd, AWatcherExitsOnTimeUnderAControlFlood) {
  Process d = daemon("daemon");
  {
    zmq::context_t ctx;
    subscriber::CloneClient probe(ctx, {pub, snap, 10000ms});
    probe.sync();  // the daemon is up
  }
  const auto t0 = std::chrono::steady_clock::now();
  Process w = Process::start({test::bin("client/isostream"), "watch", "--publish", pub, "--snapshot", snap, "--out",
                              dir.string(), "--name", "flood", "--interval", "0", "--duration", "3", "--no-glb",
                              "--no-png", "--quiet", "--max-resyncs", "100000"},
                             path("flood"));
  std::atomic<bool> stop{false};
  std::thread flood([&] {
    zmq::context_t ctx;
    for (int i = 0; !stop; ++i) {
      proto::Control c;
      c.isovalue = (i % 2) ? 0.01f : -0.01f;
      try { subscriber::send_control(ctx, snap, c, 1000ms); } catch (const std::exception&) {}
      std::this_thread::sleep_for(10ms);
    }
  });
  const int rc = w.wait(10s);
  const auto took = std::chrono::steady_clock::now() - t0;
  stop = true;
  flood.join();
  EXPECT_EQ(rc, 0) << w.read_err();
  EXPECT_LT(took, 4500ms) << "--duration 3 under a Control flood";
  d.signal(SIGTERM);
  EXPECT_EQ(d.wait(5s), 0);
}

TEST_F(EndToEnd, AWatcherThatCannotKeepUpGivesUpLoudly) {
  // Queues of 2 messages on both sides of the PUB pipe and a flood of
  // whole-grid changes: the watcher keeps losing updates, resyncs each time,
  // and after more than --max-resyncs within the window exits with code 3.
  Process d = Process::start({test::bin("server/isostreamd"), "--field", "six-peaks", "--n", "40", "--brick", "4",
                              "--tick-ms", "0", "--pub-hwm", "2", "--frames", frames, "--publish", pub, "--snapshot",
                              snap, "--metrics", "", "--log-level", "warn"},
                             path("daemon"));
  Process w = Process::start({test::bin("client/isostream"), "watch", "--publish", pub, "--snapshot", snap, "--out",
                              dir.string(), "--interval", "0", "--rcvhwm", "2", "--max-resyncs", "2",
                              "--resync-window", "30", "--duration", "60", "--no-png", "--no-glb", "--quiet",
                              "--snapshot-timeout-ms", "20000"},
                             path("watch"));
  Process gw = Process::start({test::bin("client/isostream"), "gateway", "--field", "six-peaks", "--n", "40",
                               "--evolve", "pulse", "--period", "0.05", "--box", "40", "--rate", "200", "--duration",
                               "30", "--connect", frames, "--publish", pub, "--snapshot", snap},
                              path("gw"));
  EXPECT_EQ(w.wait(40s), 3) << w.read_err();
  EXPECT_NE(w.read_err().find("cannot keep up"), std::string::npos) << w.read_err();
  EXPECT_GE(test::json_field(w.read_out(), "resyncs"), 3);
}

TEST_F(EndToEnd, GatewayFailsClearlyWhenTheDaemonIsUnreachable) {
  Process gw = Process::start({test::bin("client/isostream"), "gateway", "--count", "5", "--connect", frames, "--publish", pub, "--snapshot", snap,
                               "--connect-timeout", "0.5"},
                              path("gw"));
  EXPECT_EQ(gw.wait(10s), 1);
  EXPECT_NE(gw.read_err().find("daemon unreachable"), std::string::npos) << gw.read_err();
}

}  // namespace
}  // namespace isostream

namespace isostream {
namespace {
// --sampling step (the default): a real array samples all of its sensors at
// each time step, so the boxes of one sweep carry one time. The first
// step of a drifting field is then the field at t = 0, box for box (the
// static field's frames); with --sampling box each box is sampled at its
// own later time, so the boxes after the first differ from it.
class GatewaySampling : public test::ScratchTest {
 protected:
  GatewaySampling() : ScratchTest("isostream_sampling_") {}
  std::string frames = test::unique_ipc("f"), pub = test::unique_ipc("p"), snap = test::unique_ipc("s");
  std::vector<proto::SensorFrame> record(const std::string& name, const std::vector<std::string>& extra) {
    std::vector<std::string> a{test::bin("client/isostream"), "gateway", "--field", "six-peaks", "--n", "40", "--box",
                               "8", "--rate", "2000", "--count", "250", "--connect", frames, "--publish", pub,
                               "--snapshot", snap, "--id", name, "--record", path(name + ".rec")};
    a.insert(a.end(), extra.begin(), extra.end());
    Process gw = Process::start(a, path(name));
    EXPECT_EQ(gw.wait(60s), 0) << gw.read_err();
    return gateway::read_recording(path(name + ".rec"));
  }
};

TEST_F(GatewaySampling, EveryBoxOfAStepIsSampledAtTheStepsTime) {
  Process d = Process::start({test::bin("server/isostreamd"), "--field", "six-peaks", "--n", "40", "--brick", "8",
                              "--frames", frames, "--publish", pub, "--snapshot", snap, "--metrics", "",
                              "--log-level", "warn"},
                             path("daemon"));
  const auto still = record("still", {"--evolve", "none"});
  const auto step = record("step", {"--evolve", "drift"});
  const auto box = record("box", {"--evolve", "drift", "--sampling", "box"});
  ASSERT_EQ(still.size(), 250u);
  ASSERT_EQ(step.size(), 250u);
  ASSERT_EQ(box.size(), 250u);
  const std::size_t tiles = 125;  // (40 / 8)^3
  std::size_t box_differs = 0;
  for (std::size_t i = 0; i < tiles; ++i) {
    ASSERT_EQ(step[i].box.lo, still[i].box.lo);
    EXPECT_TRUE(step[i].samples == still[i].samples) << "box " << i << " of the first step is not the field at t = 0";
    box_differs += box[i].samples != still[i].samples;
    EXPECT_EQ(step[i].capture_unix_ns, step[0].capture_unix_ns) << "one capture time per step";
    EXPECT_EQ(step[tiles + i].capture_unix_ns, step[tiles].capture_unix_ns);
  }
  EXPECT_GT(step[tiles].capture_unix_ns, step[0].capture_unix_ns);
  EXPECT_GT(box_differs, tiles / 2) << "--sampling box samples each box at its own time";
  EXPECT_FALSE(step[tiles].samples == still[0].samples) << "the second step is later in the drift";
  d.signal(SIGTERM);
  EXPECT_EQ(d.wait(10s), 0);
}
}  // namespace
}  // namespace isostream

namespace isostream {
namespace {
// Two gateways run with one id: the daemon takes the stream from the first
// and refuses the second's frames (reason shared); the second exits non-zero
// saying so, instead of both exiting 0 with half the frames dropped as
// duplicates. The first's frames are all applied.
TEST_F(EndToEnd, TwoLiveGatewaysWithOneIdAreToldAndOnlyOneSucceeds) {
  const int port = test::free_tcp_port();
  Process d = Process::start({test::bin("server/isostreamd"), "--field", "six-peaks", "--n", "40", "--brick", "8",
                              "--frames", frames, "--publish", pub, "--snapshot", snap, "--metrics",
                              "127.0.0.1:" + std::to_string(port), "--log-level", "warn"},
                             path("daemon"));
  auto gw = [&](const std::string& tag) {
    return Process::start({test::bin("client/isostream"), "gateway", "--field", "six-peaks", "--n", "40", "--box", "8",
                           "--rate", "100", "--count", "600", "--connect", frames, "--publish", pub, "--snapshot",
                           snap, "--id", "twin"},
                          path(tag));
  };
  // Whichever reaches the daemon first takes the stream; the other is told.
  Process first = gw("first");
  std::this_thread::sleep_for(300ms);
  Process second = gw("second");
  const int rc_first = first.wait(90s), rc_second = second.wait(90s);
  ASSERT_TRUE((rc_first == 0) != (rc_second == 0)) << "exit codes " << rc_first << " and " << rc_second << ":\n"
                                                 << first.read_err() << "\n" << second.read_err();
  const Process& winner = rc_first == 0 ? first : second;
  const Process& loser = rc_first == 0 ? second : first;
  EXPECT_NE(loser.read_err().find("give every gateway its own --id"), std::string::npos) << loser.read_err();
  const std::string log = winner.read_err();
  std::smatch m;
  ASSERT_TRUE(std::regex_search(log, m, std::regex("sent ([0-9]+) frames"))) << log;
  EXPECT_NE(log.find("daemon applied " + m[1].str()), std::string::npos) << "the winner's frames all applied: " << log;
  std::string body;
  ASSERT_EQ(http::get_status("http://127.0.0.1:" + std::to_string(port) + "/metrics", 2000, &body), 200);
  EXPECT_NE(body.find("isostream_frames_rejected_total{reason=\"shared\"} "), std::string::npos);
  EXPECT_EQ(body.find("isostream_frames_rejected_total{reason=\"shared\"} 0\n"), std::string::npos) << "none counted";
  d.signal(SIGTERM);
}
}  // namespace
}  // namespace isostream

namespace isostream {
namespace {
Grid load(const std::string& file) { return load_volume(file).grid; }

// --save-truth: the field as last sent, without any fault, so a run can be
// measured against the complete current field. A volume given with
// --evolve moves (sub-voxel drift, intensity pulse); without it, it is still.
TEST_F(GatewaySampling, SaveTruthIsTheFaultFreeFieldAsSentAndVolumesCanMove) {
  Process d = Process::start({test::bin("server/isostreamd"), "--field", "six-peaks", "--n", "40", "--brick", "8",
                              "--frames", frames, "--publish", pub, "--snapshot", snap, "--metrics", "",
                              "--log-level", "warn"},
                             path("daemon"));
  auto run = [&](const std::string& name, const std::vector<std::string>& extra) {
    std::vector<std::string> a{test::bin("client/isostream"), "gateway", "--box", "8", "--rate", "2000", "--count",
                               "250", "--connect", frames, "--publish", pub, "--snapshot", snap, "--id", name,
                               "--save-grid", path(name + "-sent.nrrd"), "--save-truth", path(name + "-truth.nrrd")};
    a.insert(a.end(), extra.begin(), extra.end());
    Process gw = Process::start(a, path(name));
    EXPECT_EQ(gw.wait(60s), 0) << gw.read_err();
  };
  // A still field with dropouts: the truth is complete, and every sample
  // that was sent equals it.
  run("field", {"--field", "six-peaks", "--n", "40", "--evolve", "none", "--dropout", "0.2", "--stuck", "0"});
  const Grid truth = load(path("field-truth.nrrd")), sent = load(path("field-sent.nrrd"));
  const Grid volume = sample_field(Field::SixPeaks, 40);
  std::size_t dropped = 0;
  for (std::size_t p = 0; p < truth.values.size(); ++p) {
    ASSERT_TRUE(truth.valid.get(p));
    ASSERT_EQ(truth.values[p], volume.values[p]);
    if (!sent.valid.get(p)) ++dropped;
    else ASSERT_EQ(sent.values[p], truth.values[p]);
  }
  EXPECT_GT(dropped, truth.values.size() / 10) << "the dropouts are in --save-grid, not in --save-truth";
  // That field as a volume file: still by default, moving with --evolve.
  run("still", {"--volume", path("field-truth.nrrd")});
  run("drift", {"--volume", path("field-truth.nrrd"), "--evolve", "drift", "--period", "0.5"});
  run("pulse", {"--volume", path("field-truth.nrrd"), "--evolve", "pulse", "--period", "0.5"});
  const Grid still = load(path("still-truth.nrrd")), drift = load(path("drift-truth.nrrd")),
             pulse = load(path("pulse-truth.nrrd"));
  EXPECT_TRUE(still.values == volume.values) << "a --volume without --evolve is replayed as it is";
  std::size_t moved = 0, far = 0, pulsed = 0;
  for (std::size_t p = 0; p < volume.values.size(); ++p) {
    const int x = int(p % 40);
    const float step = x + 1 < 40 ? std::abs(volume.values[p + 1] - volume.values[p]) : 0.f;
    const float back = x > 0 ? std::abs(volume.values[p] - volume.values[p - 1]) : 0.f;
    const float d = std::abs(drift.values[p] - volume.values[p]);
    moved += d > 1e-6f;
    far += d > 0.5f * std::max(step, back) + 1e-5f;  // at most half a sample: sub-voxel
    pulsed += std::abs(pulse.values[p] - volume.values[p]) > 1e-6f;
  }
  EXPECT_GT(moved, volume.values.size() / 2) << "the drift moved the volume";
  EXPECT_EQ(far, 0u) << "the drift went further than half a sample";
  EXPECT_GT(pulsed, volume.values.size() / 2) << "the pulse changed the intensity";
  d.signal(SIGTERM);
  EXPECT_EQ(d.wait(10s), 0);
}
}  // namespace
}  // namespace isostream
