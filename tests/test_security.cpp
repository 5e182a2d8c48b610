// CURVE and ZAP with real libzmq, real keys and the real event loop: keys in
// the ZeroMQ certificate format, roles per allowlist folder, the identity
// check (gateway_id = certificate name), refusals that apply and publish
// nothing and are each counted, a SIGHUP that revokes a key (real
// isostreamd), and a daemon that will not start without its ZAP handler.
#include <sys/eventfd.h>
#include <sys/stat.h>

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <thread>

#include "isostream/subscriber/clone_client.hpp"
#include "isostream/gateway/gateway_link.hpp"
#include "isostream/fields.hpp"
#include "isostream/proto/curve.hpp"
#include "isostream/server/http.hpp"
#include "support/daemon_harness.hpp"
#include "support/process.hpp"

namespace isostream {
namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;
using server::AuthFailure;
using server::AuthSocket;

fs::path scratch(const std::string& tag) {
  const fs::path d = fs::temp_directory_path() / ("isostream_security_" + std::to_string(::getpid()) + "_" + tag);
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

void write_text(const fs::path& p, const std::string& text) {
  std::ofstream(p, std::ios::binary) << text;
}

// ---- certificate files ----------------------------------------------------

TEST(Certificate, KeygenWritesAPairThatReadsBackWithTheSecretPrivate) {
  const fs::path d = scratch("keygen");
  const proto::CurveKey k = proto::write_certificate_pair((d / "keys").string(), "gw-1");
  const proto::CurveKey pub = proto::read_certificate((d / "keys" / "gw-1.key").string());
  const proto::CurveKey sec = proto::read_certificate((d / "keys" / "gw-1.key_secret").string());
  EXPECT_EQ(pub.public_key, k.public_key);
  EXPECT_TRUE(pub.secret_key.empty()) << "the public certificate must not hold the secret";
  EXPECT_EQ(sec.public_key, k.public_key);
  EXPECT_EQ(sec.secret_key, k.secret_key);
  EXPECT_FALSE(sec.secret_exposed);
  struct stat st {};
  ASSERT_EQ(::stat((d / "keys" / "gw-1.key_secret").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600u);
  EXPECT_EQ(proto::certificate_name((d / "keys" / "gw-1.key_secret").string()), "gw-1");
  // A key is never replaced by accident.
  EXPECT_THROW(proto::write_certificate_pair((d / "keys").string(), "gw-1"), proto::CertificateError);
  EXPECT_THROW(proto::write_certificate_pair((d / "keys").string(), "../evil"), proto::CertificateError);
  EXPECT_THROW(proto::write_certificate_pair((d / "keys").string(), ""), proto::CertificateError);
  fs::remove_all(d);
}

TEST(Certificate, ReadsTheZcertAndPyzmqLayoutsAndRefusesBrokenFilesByName) {
  const fs::path d = scratch("read");
  char pk[41], sk[41];
  ASSERT_EQ(zmq_curve_keypair(pk, sk), 0);
  // pyzmq's zmq.auth layout: metadata entries, single or double quotes.
  write_text(d / "py.key_secret", std::string("#   ****  Generated on 2026-01-01 by pyzmq  ****\n\nmetadata\n    role = 'x'\ncurve\n"
                                              "    public-key = \"") + pk + "\"\n    secret-key = '" + sk + "'\n");
  const proto::CurveKey py = proto::read_certificate((d / "py.key_secret").string());
  EXPECT_EQ(py.public_key, pk);
  EXPECT_EQ(py.secret_key, sk);
  // A public-key line outside the curve section is not a key.
  write_text(d / "nocurve.key", std::string("metadata\n    public-key = \"") + pk + "\"\n");
  char other_pk[41], other_sk[41];
  ASSERT_EQ(zmq_curve_keypair(other_pk, other_sk), 0);
  write_text(d / "mismatch.key_secret",
             std::string("curve\n    public-key = \"") + pk + "\"\n    secret-key = \"" + other_sk + "\"\n");
  write_text(d / "short.key", "curve\n    public-key = \"abc\"\n");
  write_text(d / "huge.key", std::string(proto::kMaxCertificateBytes + 10, '#'));
  fs::create_directories(d / "dir.key");
  for (const char* bad : {"nocurve.key", "mismatch.key_secret", "short.key", "huge.key", "dir.key", "missing.key"}) {
    try {
      proto::read_certificate((d / bad).string());
      ADD_FAILURE() << bad << " was read";
    } catch (const proto::CertificateError& e) {
      EXPECT_NE(std::string(e.what()).find(bad), std::string::npos) << "the error names the file: " << e.what();
    }
  }
  // A client needs both files, and its own must be the secret one.
  EXPECT_THROW(proto::load_curve_client((d / "py.key_secret").string(), ""), proto::CertificateError);
  write_text(d / "pub.key", std::string("curve\n    public-key = \"") + pk + "\"\n");
  EXPECT_THROW(proto::load_curve_client((d / "pub.key").string(), (d / "pub.key").string()), proto::CertificateError);
  EXPECT_FALSE(proto::load_curve_client("", "").enabled());
  fs::remove_all(d);
}

// ---- roles and refusals, in process ---------------------------------------

using test::corner_frame;

class Security : public ::testing::Test {
 protected:
  fs::path dir = scratch(::testing::UnitTest::GetInstance()->current_test_info()->name());
  fs::path keys = dir / "keys", gateways = dir / "gateways", subscribers = dir / "subscribers",
           operators = dir / "operators";
  void SetUp() override {
    for (const char* n : {"server", "gw-1", "gw-2", "viewer", "op", "stranger"})
      proto::write_certificate_pair(keys.string(), n);
    for (const auto& [folder, name] : std::vector<std::pair<fs::path, std::string>>{
             {gateways, "gw-1"}, {gateways, "gw-2"}, {subscribers, "viewer"}, {operators, "op"}}) {
      fs::create_directories(folder);
      fs::copy_file(keys / (name + ".key"), folder / (name + ".key"));
    }
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir);
  }
  server::SecurityOptions security() const {
    return {(keys / "server.key_secret").string(), gateways.string(), subscribers.string(), operators.string()};
  }
  proto::CurveClient curve(const std::string& name) const {
    return proto::load_curve_client((keys / "server.key").string(), (keys / (name + ".key_secret")).string());
  }
  std::unique_ptr<test::DaemonHarness> start() {
    return std::make_unique<test::DaemonHarness>(sample_field(Field::SixPeaks, 24), 0.0f, NormalOptions{}, 8, 5,
                                                 100000, server::MissingOptions{},
                                                 [this](server::DaemonConfig& c) { c.security = security(); });
  }
  gateway::LinkOptions link(const test::DaemonHarness& d, const std::string& key) const {
    gateway::LinkOptions o;
    o.frames_endpoint = d.cfg.frames_endpoint;
    o.publish_endpoint = d.cfg.publish_endpoint;
    o.snapshot_endpoint = d.cfg.snapshot_endpoint;
    o.connect_timeout = 3000ms;
    o.resend_after = 300ms;
    if (!key.empty()) o.curve = curve(key);
    return o;
  }
  subscriber::CloneOptions clone(const test::DaemonHarness& d, const std::string& key) const {
    subscriber::CloneOptions o{d.cfg.publish_endpoint, d.cfg.snapshot_endpoint, 1500ms};
    if (!key.empty()) o.curve = curve(key);
    return o;
  }
  static std::uint64_t failures(const test::DaemonHarness& d, AuthSocket s, AuthFailure f) {
    return d.metrics.auth_failures[std::size_t(s)][std::size_t(f)];
  }
  // Waits until `pred` holds, up to `timeout`.
  template <class Pred>
  static bool eventually(Pred pred, std::chrono::milliseconds timeout = 10s) {
    for (const auto until = std::chrono::steady_clock::now() + timeout; std::chrono::steady_clock::now() < until;
         std::this_thread::sleep_for(10ms))
      if (pred()) return true;
    return pred();
  }
};

TEST_F(Security, AllowedPeersWorkEndToEndAndEveryRefusedOneGetsNothingAndIsCounted) {
  auto d = start();
  zmq::context_t ctx;
  // Allowed: a gateway's frames are applied and acknowledged, a subscriber
  // syncs and follows deltas, an operator changes the isovalue.
  subscriber::CloneClient viewer(ctx, clone(*d, "viewer"));
  viewer.sync();
  gateway::GatewayLink gw1(ctx, link(*d, "gw-1"), "gw-1", 0);
  ASSERT_EQ(gw1.open(), 1u);
  for (std::uint64_t s = 1; s <= 10; ++s) gw1.send(corner_frame(s));
  ASSERT_TRUE(gw1.flush(10s));
  EXPECT_EQ(gw1.acked_seq(), 10u);
  ASSERT_TRUE(eventually([&] {
    viewer.poll(20ms);
    return viewer.stats().deltas_applied > 0;
  })) << "the subscriber saw no delta";
  proto::Control c;
  c.isovalue = 0.5f;
  EXPECT_TRUE(subscriber::send_control(ctx, d->cfg.snapshot_endpoint, c, 5s, curve("op")).ok);
  ASSERT_TRUE(d->wait_handled(10));
  ASSERT_TRUE(eventually([&] {
    viewer.poll(20ms);
    return viewer.stats().resyncs == 1;
  })) << "the subscriber did not follow the operator's new epoch";
  const std::uint64_t accepted = d->metrics.frames_accepted, seq = d->metrics.publish_seq;

  // A subscriber without a key, and one with an unknown key: nothing arrives.
  zmq::socket_t plain_sub(ctx, zmq::socket_type::sub);
  plain_sub.set(zmq::sockopt::subscribe, "");
  plain_sub.connect(d->cfg.publish_endpoint);
  zmq::socket_t stranger_sub(ctx, zmq::socket_type::sub);
  proto::apply_curve(stranger_sub, curve("stranger"));
  stranger_sub.set(zmq::sockopt::subscribe, "");
  stranger_sub.connect(d->cfg.publish_endpoint);
  subscriber::CloneClient stranger_clone(ctx, clone(*d, "stranger"));
  EXPECT_THROW(stranger_clone.sync(), proto::SnapshotTimeout);
  // An unknown key, a subscriber's key and another gateway's key push frames.
  gateway::GatewayLink stranger(ctx, link(*d, "stranger"), "stranger", 0);
  EXPECT_THROW(stranger.open(), gateway::LinkError);
  gateway::GatewayLink as_viewer(ctx, link(*d, "viewer"), "viewer", 0);
  ASSERT_EQ(as_viewer.open(), 1u);  // a known key may ask where a stream stands
  gateway::GatewayLink impostor(ctx, link(*d, "gw-2"), "gw-1", 0);  // gw-2's key, gw-1's name
  ASSERT_EQ(impostor.open(), 11u);
  for (std::uint64_t s = 1; s <= 5; ++s) {
    stranger.send(corner_frame(s));
    as_viewer.send(corner_frame(s));
    impostor.send(corner_frame(10 + s));
  }
  // A gateway's key and a subscriber's key try Control.
  EXPECT_THROW(subscriber::send_control(ctx, d->cfg.snapshot_endpoint, c, 5s, curve("gw-1")), proto::RequestRefused);
  EXPECT_THROW(subscriber::send_control(ctx, d->cfg.snapshot_endpoint, c, 5s, curve("viewer")), proto::RequestRefused);
  // A gateway's key asks for a snapshot: not a subscriber.
  subscriber::CloneClient gw_clone(ctx, clone(*d, "gw-1"));
  EXPECT_THROW(gw_clone.sync(), proto::RequestRefused);

  // Each refusal is counted under its socket and reason.
  EXPECT_TRUE(eventually([&] {
    return failures(*d, AuthSocket::Publish, AuthFailure::Handshake) > 0 &&
           failures(*d, AuthSocket::Publish, AuthFailure::UnknownKey) > 0 &&
           failures(*d, AuthSocket::Snapshot, AuthFailure::UnknownKey) > 0 &&
           failures(*d, AuthSocket::Frames, AuthFailure::UnknownKey) > 0 &&
           failures(*d, AuthSocket::Frames, AuthFailure::Role) > 0 &&
           failures(*d, AuthSocket::Frames, AuthFailure::Identity) > 0;
  })) << "handshake " << failures(*d, AuthSocket::Publish, AuthFailure::Handshake) << " unknown "
      << failures(*d, AuthSocket::Frames, AuthFailure::UnknownKey) << " role "
      << failures(*d, AuthSocket::Frames, AuthFailure::Role) << " identity "
      << failures(*d, AuthSocket::Frames, AuthFailure::Identity);
  EXPECT_EQ(failures(*d, AuthSocket::Snapshot, AuthFailure::Role), 3u);  // two Controls, one snapshot
  EXPECT_EQ(d->metrics.controls_applied, 1u);
  EXPECT_FALSE(stranger.flush(1500ms));
  EXPECT_FALSE(as_viewer.flush(100ms));
  EXPECT_FALSE(impostor.flush(100ms));
  // Nothing applied, nothing published, nothing received.
  EXPECT_EQ(d->metrics.frames_accepted, accepted);
  EXPECT_EQ(d->metrics.publish_seq, seq);
  EXPECT_FALSE(test::next_message(plain_sub, 200ms)) << "a subscriber without a key received data";
  EXPECT_FALSE(test::next_message(stranger_sub, 200ms)) << "a subscriber with an unknown key received data";

  // The allowed gateway still works, and its subscriber still follows.
  const std::uint64_t before = viewer.stats().deltas_applied;
  for (std::uint64_t s = 11; s <= 15; ++s) gw1.send(corner_frame(s));
  ASSERT_TRUE(gw1.flush(10s));
  EXPECT_TRUE(eventually([&] {
    viewer.poll(20ms);
    return viewer.stats().deltas_applied > before;
  })) << "the allowed gateway's frames reached no subscriber";
}

TEST_F(Security, WithoutAWorkingZapHandlerTheDaemonDoesNotStart) {
  // Another handler already holds the ZAP endpoint of the context (one that
  // would never answer): libzmq would admit peers without ours, so the
  // daemon must refuse to start rather than run open.
  zmq::context_t ctx;
  zmq::socket_t squatter(ctx, zmq::socket_type::rep);
  squatter.bind("inproc://zeromq.zap.01");
  server::DaemonConfig cfg;
  cfg.frames_endpoint = test::unique_ipc("f");
  cfg.publish_endpoint = test::unique_ipc("p");
  cfg.snapshot_endpoint = test::unique_ipc("s");
  cfg.security = security();
  server::Metrics metrics;
  server::Daemon daemon(ctx, cfg, server::LiveSurface(sample_field(Field::SixPeaks, 16), 0, NormalOptions{}, 8),
                        server::make_json_logger("t", "off"), metrics);
  const int stop = eventfd(0, EFD_CLOEXEC);
  try {
    daemon.run(stop);
    ADD_FAILURE() << "the daemon ran without its ZAP handler";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("ZAP"), std::string::npos) << e.what();
  }
  ::close(stop);
  EXPECT_FALSE(metrics.ready);
}

// ---- the real daemon: start-up refusals and SIGHUP ------------------------

class SecurityProcess : public Security {
 protected:
  std::string frames = test::unique_ipc("f"), pub = test::unique_ipc("p"), snap = test::unique_ipc("s");
  int port = test::free_tcp_port();
  test::Process daemon(const std::string& tag, std::vector<std::string> extra) {
    std::vector<std::string> argv = {test::bin("server/isostreamd"), "--field", "six-peaks", "--n", "24", "--brick",
                                     "8", "--tick-ms", "5", "--frames", frames, "--publish", pub, "--snapshot", snap,
                                     "--metrics", "127.0.0.1:" + std::to_string(port), "--log-level", "info"};
    argv.insert(argv.end(), extra.begin(), extra.end());
    return test::Process::start(argv, (dir / tag).string());
  }
  std::vector<std::string> secure_flags() const {
    return {"--curve-secret", (keys / "server.key_secret").string(), "--allow-gateways", gateways.string(),
            "--allow-subscribers", subscribers.string(), "--allow-operators", operators.string()};
  }
  std::string metrics() const {
    std::string body;
    server::http_get_status("http://127.0.0.1:" + std::to_string(port) + "/metrics", 1000, &body);
    return body;
  }
  std::uint64_t metric(const std::string& series) const {
    const std::string m = metrics();
    const auto at = m.find("\n" + series + " ");
    return at == std::string::npos ? ~0ull : std::stoull(m.substr(at + series.size() + 2));
  }
  bool ready() const {
    return eventually([&] {
      return server::http_get_status("http://127.0.0.1:" + std::to_string(port) + "/readyz", 500) == 200;
    });
  }
  gateway::LinkOptions link(const std::string& key) const {
    gateway::LinkOptions o;
    o.frames_endpoint = frames;
    o.publish_endpoint = pub;
    o.snapshot_endpoint = snap;
    o.connect_timeout = 3000ms;
    o.resend_after = 300ms;
    o.curve = curve(key);
    return o;
  }
};

TEST_F(SecurityProcess, ARevokedKeyIsRefusedAfterSighupAndItsOpenConnectionsAreClosed) {
  test::Process d = daemon("daemon", secure_flags());
  ASSERT_TRUE(ready()) << test::Process::slurp(d.err) << d.read_out();
  zmq::context_t ctx;
  subscriber::CloneClient viewer(ctx, {pub, snap, 3000ms, 100000, 1, false, curve("viewer")});
  viewer.sync();
  gateway::GatewayLink gw(ctx, link("gw-1"), "gw-1", 0);
  ASSERT_EQ(gw.open(), 1u);
  std::uint64_t seq = 0;
  auto send_some = [&] {
    for (int i = 0; i < 5; ++i) gw.send(corner_frame(++seq));
    return gw.flush(15s);
  };
  ASSERT_TRUE(send_some());
  ASSERT_TRUE(eventually([&] {
    viewer.poll(20ms);
    return viewer.stats().deltas_applied > 0;
  }));

  // Revoke the subscriber: its folder entry goes, the daemon is told.
  fs::remove(subscribers / "viewer.key");
  d.signal(SIGHUP);
  ASSERT_TRUE(eventually([&] { return metric("isostream_key_reloads_total") == 1; })) << d.read_out();
  const std::uint64_t unknown_before = metric("isostream_auth_failures_total{socket=\"publish\",reason=\"unknown_key\"}");
  // libzmq closes the connections asynchronously (its I/O thread ends the
  // sessions of the unbound endpoint): what was already on its way may
  // still arrive for a moment.
  for (const auto until = std::chrono::steady_clock::now() + 500ms; std::chrono::steady_clock::now() < until;)
    viewer.poll(50ms);
  // The gateway keeps working across the reload (its link reconnects and
  // resends); the revoked subscriber receives nothing more.
  const std::uint64_t applied = viewer.stats().deltas_applied;
  ASSERT_TRUE(send_some()) << d.read_out();
  ASSERT_TRUE(send_some()) << d.read_out();
  EXPECT_EQ(metric("isostream_frames_accepted_total"), seq);
  const auto until = std::chrono::steady_clock::now() + 1500ms;
  while (std::chrono::steady_clock::now() < until) viewer.poll(50ms);
  EXPECT_EQ(viewer.stats().deltas_applied, applied) << "a revoked subscriber still received deltas";
  EXPECT_TRUE(eventually([&] {
    return metric("isostream_auth_failures_total{socket=\"publish\",reason=\"unknown_key\"}") > unknown_before;
  })) << "the revoked key's reconnection was not refused";
  // A new connection with the revoked key gets no snapshot.
  subscriber::CloneClient again(ctx, {pub, snap, 1500ms, 100000, 1, false, curve("viewer")});
  EXPECT_THROW(again.sync(), proto::SnapshotTimeout);
  d.signal(SIGTERM);
  EXPECT_EQ(d.wait(10s), 0) << d.read_out();
}

TEST_F(SecurityProcess, BadKeyFilesStopTheStartWithTheirName) {
  struct Case {
    std::vector<std::string> flags;
    std::string says;
  };
  const std::vector<Case> cases = {
      {{"--curve-secret", (keys / "server.key").string()}, "secret one"},
      {{"--curve-secret", (dir / "nothing.key_secret").string()}, "nothing.key_secret"},
      {{"--curve-secret", (keys / "server.key_secret").string(), "--allow-gateways", (dir / "no-such-folder").string()},
       "no-such-folder"},
  };
  for (const auto& c : cases) {
    test::Process d = daemon("bad", c.flags);
    EXPECT_EQ(d.wait(10s), 1);
    EXPECT_NE(d.read_err().find(c.says), std::string::npos) << d.read_err();
  }
}

TEST_F(SecurityProcess, WithoutCurveANonLoopbackEndpointIsWarnedAbout) {
  const int tcp = test::free_tcp_port();
  frames = "tcp://0.0.0.0:" + std::to_string(tcp);
  test::Process d = daemon("open", {});
  ASSERT_TRUE(ready()) << d.read_err();
  d.signal(SIGTERM);
  EXPECT_EQ(d.wait(10s), 0);
  EXPECT_NE(d.read_out().find("CURVE is off and an endpoint is reachable from other machines"), std::string::npos)
      << d.read_out();
}

TEST_F(SecurityProcess, TheHttpSideServesLoopbackOnlyUnlessTold) {
  test::Process help = test::Process::start({test::bin("server/isostreamd"), "--help"}, (dir / "help").string());
  ASSERT_EQ(help.wait(10s), 0);
  const std::string text = help.read_out();
  const auto at = text.find("--metrics");
  ASSERT_NE(at, std::string::npos) << text;
  const std::string line = text.substr(at, text.find('\n', at) - at);
  EXPECT_NE(line.find("=127.0.0.1:9100"), std::string::npos) << line;  // CLI11 shows the default as TEXT=...
}

}  // namespace
}  // namespace isostream
