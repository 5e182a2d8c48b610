// isostreamd over real ZeroMQ sockets (ipc://) and real protobuf: incremental
// == full, late joiners, every bad-input kind, epoch changes, SIGTERM.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>

#include "isostream.pb.h"
#include "isostream/subscriber/clone_client.hpp"
#include "isostream/fields.hpp"
#include "isostream/marching_cubes.hpp"
#include "isostream/random.hpp"
#include "support/daemon_harness.hpp"
#include "support/mesh_compare.hpp"
#include "support/random_frames.hpp"

namespace isostream {
namespace {

using namespace std::chrono_literals;
namespace v1 = ::isostream::v1;  // forging malformed messages field by field
using proto::Kind;

// Follows the stream until the client has applied everything published.
void catch_up(subscriber::CloneClient& c, test::DaemonHarness& d) {
  const auto until = std::chrono::steady_clock::now() + 10s;
  while (std::chrono::steady_clock::now() < until) {
    c.poll(20ms);
    if (c.epoch() == d.metrics.epoch && c.seq() == d.metrics.publish_seq) return;
  }
  FAIL() << "client did not catch up: seq " << c.seq() << " vs " << d.metrics.publish_seq.load();
}

struct Gateway {
  zmq::socket_t push;
  Gateway(zmq::context_t& ctx, const std::string& ep) : push(ctx, zmq::socket_type::push) {
    push.set(zmq::sockopt::linger, 1000);
    push.connect(ep);
  }
};

std::string random_frame(Grid& mirror, std::uint64_t seed, std::uint64_t seq) {
  const test::RandomBox r = test::random_box(mirror, seed, seq, 10, 1, 0.3);
  return test::dense_frame("gw-" + std::to_string(seed), seq, r.box, r.values);
}

TEST(Daemon, IncrementalEqualsFullAndLateJoinerConverges) {
  Grid g = sample_field(Field::SixPeaks, 32);
  Grid mirror = g;
  test::DaemonHarness d(g, 0, NormalOptions{}, 8, /*tick_ms=*/5);
  subscriber::CloneClient early(d.ctx, {d.cfg.publish_endpoint, d.cfg.snapshot_endpoint});
  early.sync();
  Gateway gw(d.ctx, d.cfg.frames_endpoint);
  std::uint64_t sent = 0;
  for (std::uint64_t seed = 1; seed <= 3; ++seed) {
    for (std::uint64_t s = 1; s <= 40; ++s) {
      test::send_frame(gw.push, "gw-" + std::to_string(seed), random_frame(mirror, seed, s));
      ++sent;
      if (s % 8 == 0) early.poll(1ms);
    }
    ASSERT_TRUE(d.wait_handled(sent));
    catch_up(early, d);
    EXPECT_TRUE(test::same_surface(early.store().merged(), test::full_mesh(mirror, 0, Estimator::Spline)))
        << "after sequence " << seed;
  }
  EXPECT_EQ(d.metrics.frames_accepted, sent);
  EXPECT_GT(early.stats().deltas_applied, 0u);
  subscriber::CloneClient late(d.ctx, {d.cfg.publish_endpoint, d.cfg.snapshot_endpoint});
  late.sync();
  catch_up(late, d);
  EXPECT_TRUE(test::same_surface(late.store().merged(), early.store().merged()));
  EXPECT_EQ(late.stats().deltas_applied, 0u);  // everything came in the snapshot
}

TEST(Daemon, EstimatedSurfaceStreamsWithVertexFlagsThatAnIndependentDecoderSees) {
  Grid g = sample_field(Field::SixPeaks, 32);
  Grid mirror = g;
  server::MissingOptions mo;
  mo.policy = MissingPolicy::Estimate;
  NormalOptions opt;
  opt.method = Estimator::Auto;
  test::DaemonHarness d(g, 0, opt, 8, 5, 100000, mo);
  zmq::socket_t sub(d.ctx, zmq::socket_type::sub);
  sub.set(zmq::sockopt::subscribe, "M/");
  sub.set(zmq::sockopt::rcvhwm, 0);
  sub.connect(d.cfg.publish_endpoint);
  subscriber::CloneClient c(d.ctx, {d.cfg.publish_endpoint, d.cfg.snapshot_endpoint});
  c.sync();
  std::this_thread::sleep_for(100ms);  // the raw SUB's subscription reaches the daemon
  EXPECT_EQ(c.grid_info().missing, MissingPolicy::Estimate);
  EXPECT_EQ(c.grid_info().estimate_radius, mo.estimate_radius);
  Gateway gw(d.ctx, d.cfg.frames_endpoint);
  // A twin surface fed the same frames in the same order keeps the same
  // sample histories (space-time estimation): they are state, as the data is.
  server::LiveSurface twin(g, 0, opt, 8, mo);
  for (std::uint64_t s = 1; s <= 40; ++s) {
    const test::RandomBox r = test::random_box(mirror, 9, s, 10, 1, 0.3);
    twin.write(r.box, r.values);
    test::send_frame(gw.push, "gw-9", test::dense_frame("gw-9", s, r.box, r.values));
  }
  ASSERT_TRUE(d.wait_handled(40));
  catch_up(c, d);
  EXPECT_GT(twin.history_samples(), 0u);
  const Mesh full = test::full_mesh(mirror, 0, opt, MissingPolicy::Estimate, mo.estimate_radius, nullptr,
                                    twin.histories().data());
  EXPECT_TRUE(test::same_surface(c.store().merged(), full));
  EXPECT_TRUE(test::same_flags(c.store().merged(), full));
  EXPECT_GT(d.metrics.estimated_samples, 0u);
  EXPECT_EQ(d.metrics.history_samples, twin.history_samples());
  // Straight off the wire with the generated protobuf code, not our codec.
  std::size_t bricks = 0, flagged = 0;
  while (auto msg = test::next_message(sub)) {
    v1::BrickMesh b;
    ASSERT_TRUE(b.ParseFromArray(msg->parts[2].data(), int(msg->parts[2].size())));
    if (b.removed()) continue;
    ++bricks;
    const std::string& f = b.vertex_flags();
    ASSERT_TRUE(f.empty() || f.size() * 12 == b.positions_f32le().size());
    for (char x : f) flagged += (std::uint8_t(x) & 1u);
  }
  EXPECT_GT(bricks, 0u);
  EXPECT_GT(flagged, 0u);
}

TEST(Daemon, EachBadInputKindIsRejectedAndCountedWhileValidTrafficContinues) {
  Grid g = sample_field(Field::Sphere, 24);
  test::DaemonHarness d(g, 0, NormalOptions{}, 8);
  Gateway gw(d.ctx, d.cfg.frames_endpoint);
  const PointBox box{{4, 4, 4}, {3, 3, 3}};
  const std::vector<float> ones(27, 1.0f);
  const std::string good = test::dense_frame("good", 1, box, ones);
  const std::string hdr = proto::encode_header(proto::make_header(Kind::Frame, 0, 0));
  auto raw = [&](std::vector<std::string> parts) {
    for (std::size_t i = 0; i < parts.size(); ++i)
      gw.push.send(zmq::buffer(parts[i]), i + 1 < parts.size() ? zmq::send_flags::sndmore : zmq::send_flags::none);
  };
  std::uint64_t n = 0;
  raw({"F/x", hdr});                                                   ++n;  // frames
  raw({"F/x", hdr, good, "extra"});                                   ++n;  // frames
  raw({"F/x", std::string("\xff\xff\xff", 3), good});                 ++n;  // header
  proto::Header h2 = proto::make_header(Kind::Frame, 0, 0);
  h2.schema = 2;
  raw({"F/x", proto::encode_header(h2), good});                       ++n;  // schema
  raw({"F/x", proto::encode_header(proto::make_header(Kind::Brick, 0, 0)), good});  ++n;  // kind
  raw({"F/x", hdr, std::string("\x0a\xff\x01", 3)});                   ++n;  // payload
  raw({"F/x", hdr, test::dense_frame("bad", 1, {{22, 4, 4}, {3, 3, 3}}, ones)});  ++n;  // box
  raw({"F/x", hdr, test::dense_frame("bad", 2, box, std::vector<float>(26, 1.0f))});  ++n;  // count
  v1::SensorFrame sp;
  sp.set_gateway_id("bad");
  sp.set_frame_seq(3);
  *sp.mutable_box() = [] { v1::Box b; b.set_nx(2); b.set_ny(2); b.set_nz(2); return b; }();
  sp.mutable_sparse()->add_index_delta(3);
  sp.mutable_sparse()->add_value(1);
  sp.mutable_sparse()->add_index_delta(9);
  sp.mutable_sparse()->add_value(1);
  raw({"F/x", hdr, sp.SerializeAsString()});                           ++n;  // index
  raw({"F/x", hdr, std::string(std::size_t(2) << 20, 'x')});           ++n;  // oversize (limit 1 MiB)
  raw({"F/x", hdr, good});                                             ++n;  // topic: not F/good
  raw({"F/good", hdr, test::dense_frame("good", 0, box, ones)});       ++n;  // seq: counts from 1
  raw({"F/" + std::string(65, 'g'), hdr, test::dense_frame(std::string(65, 'g'), 1, box, ones)});  ++n;  // identity
  raw({"F/good", hdr, good});                                          ++n;  // accepted
  raw({"F/good", hdr, good});                                          ++n;  // duplicate
  raw({"F/good", hdr, test::dense_frame("good", 5, box, ones)});       ++n;  // accepted, 3 lost
  raw({"F/good", hdr, test::dense_frame("good", 4, box, ones)});       ++n;  // stale
  raw({"F/good", hdr, test::dense_frame("good", 5 + 2'000'000, box, ones)});  ++n;  // seq_jump
  ASSERT_TRUE(d.wait_handled(n));
  using server::Reject;
  EXPECT_EQ(d.rejected(Reject::Frames), 2u);
  EXPECT_EQ(d.rejected(Reject::Header), 1u);
  EXPECT_EQ(d.rejected(Reject::Schema), 1u);
  EXPECT_EQ(d.rejected(Reject::Kind), 1u);
  EXPECT_EQ(d.rejected(Reject::Payload), 1u);
  EXPECT_EQ(d.rejected(Reject::Box), 1u);
  EXPECT_EQ(d.rejected(Reject::Count), 1u);
  EXPECT_EQ(d.rejected(Reject::Index), 1u);
  EXPECT_EQ(d.rejected(Reject::Oversize), 1u);
  EXPECT_EQ(d.rejected(Reject::Duplicate), 1u);
  EXPECT_EQ(d.rejected(Reject::Stale), 1u);
  EXPECT_EQ(d.rejected(Reject::Topic), 1u);
  EXPECT_EQ(d.rejected(Reject::Seq), 1u);
  EXPECT_EQ(d.rejected(Reject::Identity), 1u);
  EXPECT_EQ(d.rejected(Reject::SeqJump), 1u);
  EXPECT_EQ(d.metrics.frames_accepted, 2u);
  EXPECT_EQ(d.metrics.lost_frames, 3u);
  // The accepted frames really changed the surface (samples set outside the sphere).
  EXPECT_EQ(d.metrics.samples_changed, 27u);
  const std::string text = d.metrics.render();
  EXPECT_NE(text.find("isostream_frames_rejected_total{reason=\"oversize\"} 1"), std::string::npos);
}

TEST(Daemon, ControlMessageStartsANewEpochAndSubscribersResync) {
  Grid g = sample_field(Field::Flower, 28);
  test::DaemonHarness d(g, 0, NormalOptions{}, 8);
  subscriber::CloneClient c(d.ctx, {d.cfg.publish_endpoint, d.cfg.snapshot_endpoint});
  c.sync();
  const std::uint64_t first_epoch = c.epoch();
  proto::Control ctl;
  ctl.isovalue = 0.1f;
  ctl.estimator = Estimator::Lsn;
  const auto reply = subscriber::send_control(d.ctx, d.cfg.snapshot_endpoint, ctl, 5s);
  ASSERT_TRUE(reply.ok) << reply.error;
  EXPECT_GT(reply.epoch, first_epoch);  // epochs are ordered
  std::this_thread::sleep_for(50ms);
  catch_up(c, d);
  EXPECT_EQ(c.epoch(), reply.epoch);
  EXPECT_EQ(c.stats().epoch_changes, 1u);
  EXPECT_GE(c.stats().resyncs, 1u);
  EXPECT_FLOAT_EQ(c.grid_info().isovalue, 0.1f);
  EXPECT_EQ(c.grid_info().estimator, Estimator::Lsn);
  EXPECT_TRUE(test::same_surface(c.store().merged(), test::full_mesh(g, 0.1f, Estimator::Lsn)));
  // A bad control is refused and counted; the epoch stays.
  proto::Control bad;
  bad.isovalue = std::numeric_limits<float>::quiet_NaN();
  const auto r2 = subscriber::send_control(d.ctx, d.cfg.snapshot_endpoint, bad, 5s);
  EXPECT_FALSE(r2.ok);
  EXPECT_EQ(r2.epoch, reply.epoch);
  EXPECT_EQ(d.metrics.requests_rejected, 1u);
}

TEST(Daemon, MalformedRequestsGetAnErrorReplyNotSilence) {
  Grid g = sample_field(Field::Sphere, 16);
  test::DaemonHarness d(g, 0, NormalOptions{}, 8);
  zmq::socket_t dealer(d.ctx, zmq::socket_type::dealer);
  dealer.set(zmq::sockopt::linger, 0);
  dealer.connect(d.cfg.snapshot_endpoint);
  auto answer = [&]() -> std::string {
    zmq::pollitem_t item{dealer.handle(), 0, ZMQ_POLLIN, 0};
    zmq::poll(&item, 1, std::chrono::milliseconds(5000));
    auto msg = proto::receive(dealer, true);
    if (!msg || msg->parts_seen != 3) return "no answer";
    if (proto::decode_header(msg->part(1)).kind != Kind::RequestError) return "not an error";
    return proto::decode_request_error(msg->part(2)).error;
  };
  const std::string good_hdr = proto::encode_header(proto::make_header(Kind::SnapshotRequest, 0, 0));
  dealer.send(zmq::str_buffer("ICANHAZ"), zmq::send_flags::none);  // 1 part after the identity
  EXPECT_NE(answer().find("expected 4 parts"), std::string::npos);
  proto::send(dealer, "ICANHAZ", std::string("\xff\xff", 2), "");
  EXPECT_NE(answer().find("header"), std::string::npos);
  proto::send(dealer, "ICANHAZ", good_hdr, std::string("\x0a\xff\x01", 3));
  EXPECT_NE(answer().find("SnapshotRequest"), std::string::npos);
  proto::send(dealer, "ICANHAZ", proto::encode_header(proto::make_header(Kind::Brick, 0, 0)), "");
  EXPECT_NE(answer().find("not a request"), std::string::npos);
  EXPECT_EQ(d.metrics.requests_rejected, 4u);
  // The client library turns the error into an exception, not a timeout.
  v1::Control unknown;
  unknown.set_estimator(v1::Estimator(99));
  proto::send(dealer, "CONTROL", proto::encode_header(proto::make_header(Kind::Control, 0, 0)), unknown.SerializeAsString());
  zmq::pollitem_t item{dealer.handle(), 0, ZMQ_POLLIN, 0};
  zmq::poll(&item, 1, std::chrono::milliseconds(5000));
  auto msg = proto::receive(dealer, true);
  ASSERT_TRUE(msg);
  const auto reply = proto::decode_control_reply(msg->part(2));
  EXPECT_FALSE(reply.ok);
  EXPECT_NE(reply.error.find("unknown estimator"), std::string::npos);
}

TEST(Daemon, SnapshotPeersThatNeverReadBlockNobodyAndAreDropped) {
  // Many bricks, tiny queues: a snapshot cannot fit in what libzmq buffers.
  Grid g = sample_field(Field::Sphere, 48);
  test::DaemonHarness d(g, 0, NormalOptions{}, 4, 0, 100000, {}, [](server::DaemonConfig& c) {
    c.router_hwm = 8;
    c.max_snapshots = 4;
    c.snapshot_stall_ms = 400;
  });
  std::vector<zmq::socket_t> silent;
  for (int i = 0; i < 6; ++i) {
    silent.emplace_back(d.ctx, zmq::socket_type::dealer);
    silent.back().set(zmq::sockopt::rcvhwm, 1);
    silent.back().set(zmq::sockopt::linger, 0);
    silent.back().connect(d.cfg.snapshot_endpoint);
    for (int k = 0; k < 3; ++k)
      proto::send(silent.back(), "ICANHAZ", proto::make_header(Kind::SnapshotRequest, 0, 0),
                  proto::encode_snapshot_request({}));
  }
  std::this_thread::sleep_for(100ms);
  // The loop still answers a Control at once, applies frames, and a reading
  // client gets its snapshot (after "busy" answers while the silent peers
  // hold every slot, until they are dropped).
  const auto t0 = std::chrono::steady_clock::now();
  proto::Control ctl;
  ctl.isovalue = 0.05f;
  EXPECT_TRUE(subscriber::send_control(d.ctx, d.cfg.snapshot_endpoint, ctl, 2s).ok);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 1s);
  Gateway gw(d.ctx, d.cfg.frames_endpoint);
  test::send_frame(gw.push, "g", test::dense_frame("g", 1, {{1, 1, 1}, {2, 2, 2}}, std::vector<float>(8, 1.0f)));
  ASSERT_TRUE(d.wait_handled(1, 2s));
  subscriber::CloneClient c(d.ctx, {d.cfg.publish_endpoint, d.cfg.snapshot_endpoint, 5000ms});
  c.sync();
  EXPECT_GT(c.store().bricks(), 100u);
  EXPECT_GE(d.metrics.snapshots_dropped, 4u);
  EXPECT_GE(d.metrics.snapshots_busy, 1u);
  EXPECT_TRUE(d.wait_count(d.metrics.snapshots_served, 1, 2s)) << "served " << d.metrics.snapshots_served.load();
  // And it stops promptly whatever the silent peers hold.
  const auto t1 = std::chrono::steady_clock::now();
  d.stop();
  EXPECT_LT(std::chrono::steady_clock::now() - t1, 2s);
}

TEST(Daemon, PeersThatKeepAskingAndNeverReadCannotStarveAReadingClient) {
  // The silent peers ask again every 20 ms, faster than a reading client's
  // "busy" retry (200 ms): without a penalty for a stalled snapshot they
  // would take every slot the moment it frees, for ever.
  Grid g = sample_field(Field::Sphere, 48);
  test::DaemonHarness d(g, 0, NormalOptions{}, 4, 0, 100000, {}, [](server::DaemonConfig& c) {
    c.router_hwm = 8;
    c.max_snapshots = 2;
    c.snapshot_stall_ms = 150;
  });
  std::atomic<bool> stop{false};
  std::thread silent([&] {
    zmq::context_t ctx;
    std::vector<zmq::socket_t> peers;
    for (int i = 0; i < 4; ++i) {
      peers.emplace_back(ctx, zmq::socket_type::dealer);
      peers.back().set(zmq::sockopt::rcvhwm, 1);
      peers.back().set(zmq::sockopt::linger, 0);
      peers.back().connect(d.cfg.snapshot_endpoint);
    }
    while (!stop) {
      for (auto& p : peers)
        proto::send(p, "ICANHAZ", proto::make_header(Kind::SnapshotRequest, 0, 0), proto::encode_snapshot_request({}),
                    true);
      std::this_thread::sleep_for(20ms);
    }
  });
  std::this_thread::sleep_for(100ms);
  for (int i = 0; i < 3; ++i) {
    subscriber::CloneClient c(d.ctx, {d.cfg.publish_endpoint, d.cfg.snapshot_endpoint, 3000ms});
    EXPECT_NO_THROW(c.sync()) << "reading client " << i;
    EXPECT_GT(c.store().bricks(), 100u);
  }
  stop = true;
  silent.join();
  EXPECT_GE(d.metrics.snapshots_dropped, 2u);
  EXPECT_GE(d.metrics.snapshots_busy, 1u);
}

TEST(Daemon, HugeSamplesAreDropoutsAndNothingPublishedIsNonFinite) {
  Grid g = sample_field(Field::SixPeaks, 24);
  server::MissingOptions mo;
  mo.policy = MissingPolicy::Estimate;
  NormalOptions opt;
  opt.method = Estimator::Auto;
  test::DaemonHarness d(g, 0, opt, 8, 0, 100000, mo);
  zmq::socket_t sub(d.ctx, zmq::socket_type::sub);
  sub.set(zmq::sockopt::subscribe, "M/");
  sub.set(zmq::sockopt::rcvhwm, 0);
  sub.connect(d.cfg.publish_endpoint);
  std::this_thread::sleep_for(100ms);
  Gateway gw(d.ctx, d.cfg.frames_endpoint);
  std::uint64_t huge = 0;
  for (std::uint64_t k = 1; k <= 40; ++k) {
    const PointBox box{{int(k % 3) * 6, int(k % 4) * 5, int(k % 5) * 4}, {8, 8, 8}};
    std::vector<float> v(box.count());
    for (std::size_t i = 0; i < v.size(); ++i) {
      const double u = uniform01(k, 1, i);
      v[i] = u < 0.2 ? 3.4e38f : (u < 0.4 ? -1e38f : (u < 0.45 ? 2e30f : float(u - 0.7)));
      huge += u < 0.45;
    }
    test::send_frame(gw.push, "big", test::dense_frame("big", k, box, v));
  }
  ASSERT_TRUE(d.wait_handled(40));
  EXPECT_EQ(d.metrics.frames_accepted, 40u);
  EXPECT_EQ(d.metrics.samples_out_of_range, huge);
  EXPECT_NE(d.metrics.render().find("isostream_samples_rejected_total{reason=\"range\"} " + std::to_string(huge)),
            std::string::npos);
  std::size_t bricks = 0;
  while (auto msg = test::next_message(sub)) {
    v1::BrickMesh b;
    ASSERT_TRUE(b.ParseFromArray(msg->parts[2].data(), int(msg->parts[2].size())));
    for (const std::string* f : {&b.positions_f32le(), &b.normals_f32le()})
      for (std::size_t i = 0; i + 4 <= f->size(); i += 4) {
        float x;
        std::memcpy(&x, f->data() + i, 4);
        ASSERT_TRUE(std::isfinite(x)) << "brick " << b.bx() << "," << b.by() << "," << b.bz();
      }
    ++bricks;
  }
  EXPECT_GT(bricks, 10u);
}

TEST(Daemon, ASubscriberThatDropsUpdatesResyncsAndConverges) {
  // Tiny queues on both sides of the PUB pipe: a burst of brick updates that
  // the client does not read overflows them, libzmq drops, the client sees a
  // seq gap and must resync to the same final surface.
  Grid g = sample_field(Field::SixPeaks, 33);
  Grid mirror = g;
  test::DaemonHarness d(g, 0, NormalOptions{}, 4, 0, /*pub_hwm=*/4);
  subscriber::CloneClient c(d.ctx, {d.cfg.publish_endpoint, d.cfg.snapshot_endpoint, 5000ms, /*rcvhwm=*/4});
  c.sync();
  c.poll(300ms);
  Gateway gw(d.ctx, d.cfg.frames_endpoint);
  std::vector<float> v(g.size());
  for (std::size_t p = 0; p < g.size(); ++p) {
    const Index3 x = g.coords(p);
    v[p] = float(field_value(Field::SixPeaks, g.position(x[0], x[1], x[2]) + Vec3{0.15, 0, 0}));
    mirror.values[p] = v[p];
  }
  test::send_frame(gw.push, "g", test::dense_frame("g", 1, {{0, 0, 0}, g.dims}, v));
  ASSERT_TRUE(d.wait_handled(1));
  ASSERT_GT(d.metrics.bricks_published, 40u);
  catch_up(c, d);
  EXPECT_GE(c.stats().gaps, 1u);
  EXPECT_GE(c.stats().resyncs, 1u);
  EXPECT_TRUE(test::same_surface(c.store().merged(), test::full_mesh(mirror, 0, Estimator::Spline)));
}

TEST(Daemon, SigtermStopsTheRealBinaryCleanlyWithinTwoSeconds) {
  const std::string bin = std::string(ISOSTREAM_BINARY_DIR) + "/server/isostreamd";
  ASSERT_TRUE(std::filesystem::exists(bin)) << bin;
  const std::string f = test::unique_ipc("f"), p = test::unique_ipc("p"), s = test::unique_ipc("s");
  const pid_t pid = fork();
  if (pid == 0) {
    execl(bin.c_str(), bin.c_str(), "--field", "sphere", "--n", "24", "--frames", f.c_str(), "--publish", p.c_str(),
          "--snapshot", s.c_str(), "--metrics", "", "--log-level", "warn", (char*)nullptr);
    _exit(127);
  }
  zmq::context_t ctx;
  subscriber::CloneClient c(ctx, {p, s, 10000ms});
  c.sync();  // the daemon is up and serving
  EXPECT_GT(c.store().bricks(), 0u);
  const auto t0 = std::chrono::steady_clock::now();
  kill(pid, SIGTERM);
  int status = 0;
  while (waitpid(pid, &status, WNOHANG) == 0) {
    ASSERT_LT(std::chrono::steady_clock::now() - t0, 2s) << "isostreamd did not exit within 2 s";
    std::this_thread::sleep_for(10ms);
  }
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
}

}  // namespace
}  // namespace isostream

namespace isostream {
namespace {
// A frame stamped 57 years ago or an hour ahead must not poison the latency
// histogram: counted by side, left out; a frame stamped now is observed.
TEST(Daemon, SendTimesFarFromTheDaemonsClockAreCountedAndLeftOutOfLatency) {
  Grid g = sample_field(Field::SixPeaks, 24);
  NormalOptions opt;
  test::DaemonHarness d(g, 0, opt, 8);
  zmq::socket_t push(d.ctx, zmq::socket_type::push);
  push.connect(d.cfg.frames_endpoint);
  const std::uint64_t now = proto::now_unix_ns();
  const std::uint64_t stamps[] = {1, now + 3600'000'000'000ull, now};
  for (std::uint64_t k = 1; k <= 3; ++k) {
    const PointBox box{{int(k) * 4, 0, 0}, {4, 4, 4}};
    std::vector<float> v(box.count(), 0.25f * float(k));
    proto::Header h = proto::make_header(proto::Kind::Frame, 0, 0);
    h.sent_unix_ns = stamps[k - 1];
    proto::send(push, proto::frame_topic("clock"), h, test::dense_frame("clock", k, box, v));
  }
  ASSERT_TRUE(d.wait_handled(3));
  std::string text;
  for (int i = 0; i < 200; ++i, std::this_thread::sleep_for(10ms)) {
    text = d.metrics.render();
    if (text.find("isostream_frame_to_publish_seconds_count 1\n") != std::string::npos) break;
  }
  EXPECT_NE(text.find("isostream_frame_stamps_outside_window_total{side=\"past\"} 1\n"), std::string::npos) << text;
  EXPECT_NE(text.find("isostream_frame_stamps_outside_window_total{side=\"future\"} 1\n"), std::string::npos);
  EXPECT_NE(text.find("isostream_frame_to_publish_seconds_count 1\n"), std::string::npos) << "only the sane stamp";
  const auto at = text.find("isostream_frame_to_publish_seconds_sum ");
  ASSERT_NE(at, std::string::npos);
  EXPECT_LT(std::stod(text.substr(at + 39)), 60.0) << "a sum of years would be a poisoned stamp";
}
}  // namespace
}  // namespace isostream
