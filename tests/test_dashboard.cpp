// The dashboard's server side without a browser: the binary brick layout
// the page reads, the /metrics summary, and the WebSocket server under a
// browser that does not read (bounded queue, then a fresh full state that
// ends where a reading browser ends), Control permissions and the browser
// limit. Real sockets on loopback, Boost.Beast's WebSocket client.
#include <sys/socket.h>

#include <gtest/gtest.h>

#include <utility>  // before Asio (Boost 1.74)

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <nlohmann/json.hpp>

#include <atomic>
#include <cstring>
#include <filesystem>
#include <map>
#include <thread>

#include "isostream/dashboard/brick_wire.hpp"
#include "isostream/dashboard/caller_check.hpp"
#include "isostream/dashboard/prom_text.hpp"
#include "isostream/http/server.hpp"
#include "isostream/dashboard/web_server.hpp"

namespace isostream::dashboard {
namespace {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace ws = beast::websocket;
using tcp = asio::ip::tcp;
using namespace std::chrono_literals;

template <class T>
T at(const std::string& s, std::size_t off) {
  T v;
  std::memcpy(&v, s.data() + off, sizeof v);
  return v;
}

TEST(BrickWire, TheLayoutIsWhatThePageReads) {
  Mesh m;
  m.keys = {1, 2, 3};
  m.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  m.normals = {{0, 0, 1}, {0, 0, 1}, {0, 0, 0}};
  m.triangles = {0, 1, 2};
  m.flags = {0, kVertexInferred, 0};
  const std::string b = encode_brick({2, 3, 4, 17, 1.5e12, 99, 1234}, &m);
  ASSERT_EQ(b.size(), kBrickHeaderBytes + 3 * 24 + 12 + 4);  // flags padded to 4
  EXPECT_EQ(at<std::uint32_t>(b, 0), kBrickMagic);
  EXPECT_EQ(std::string(b.data(), 4), "BRIK");
  EXPECT_EQ(at<std::uint16_t>(b, 4), 1);
  EXPECT_EQ(at<std::uint16_t>(b, 6), kBrickHasFlags);
  EXPECT_EQ(at<std::int32_t>(b, 8), 2);
  EXPECT_EQ(at<std::int32_t>(b, 12), 3);
  EXPECT_EQ(at<std::int32_t>(b, 16), 4);
  EXPECT_EQ(at<std::uint32_t>(b, 20), 3u);
  EXPECT_EQ(at<std::uint32_t>(b, 24), 1u);
  EXPECT_EQ(at<std::uint64_t>(b, 32), 17u);
  EXPECT_EQ(at<double>(b, 40), 1.5e12);
  EXPECT_EQ(at<std::uint64_t>(b, 48), 99u);
  EXPECT_EQ(at<std::uint64_t>(b, 56), 1234u);
  EXPECT_EQ(at<float>(b, 64 + 12), 1.0f);            // positions[1].x
  EXPECT_EQ(at<float>(b, 64 + 36 + 8), 1.0f);        // normals[0].z
  EXPECT_EQ(at<std::uint32_t>(b, 64 + 72 + 8), 2u);  // indices[2]
  EXPECT_EQ(std::uint8_t(b[64 + 72 + 12 + 1]), kVertexInferred);
  // No flags set: no flag section. Removed: the header alone.
  m.flags.clear();
  EXPECT_EQ(encode_brick({}, &m).size(), kBrickHeaderBytes + 3 * 24 + 12);
  const std::string gone = encode_brick({1, 1, 1, 5, 0, 1, 0}, nullptr);
  EXPECT_EQ(gone.size(), kBrickHeaderBytes);
  EXPECT_EQ(at<std::uint16_t>(gone, 6), kBrickRemoved);
}

TEST(PromText, SummarisesTheDaemonsSeriesAndRates) {
  const auto t0 = std::chrono::steady_clock::now();
  const std::string a =
      "# HELP isostream_frames_accepted_total x\nisostream_frames_accepted_total 100\n"
      "isostream_frames_rejected_total{reason=\"box\"} 4\nisostream_frames_rejected_total{reason=\"stale\"} 0\n"
      "isostream_triangles 5000\nisostream_estimated_samples 12\nother_metric 7\nisostream_bogus NaN\n";
  const std::string b =
      "isostream_frames_accepted_total 300\nisostream_frames_rejected_total{reason=\"box\"} 10\n"
      "isostream_frames_rejected_total{reason=\"stale\"} 2\nisostream_triangles 5100\nisostream_ready 1\n";
  const prom::Sample s0 = prom::parse(a, t0), s1 = prom::parse(b, t0 + 2s);
  EXPECT_TRUE(s0.valid);
  EXPECT_EQ(s0.values.count("other_metric"), 0u);
  EXPECT_EQ(s0.values.count("isostream_bogus"), 0u);
  const auto j = prom::summary(s1, s0);
  EXPECT_DOUBLE_EQ(j["frames_per_s"].get<double>(), 100.0);
  EXPECT_DOUBLE_EQ(j["rejected_per_s"].get<double>(), 4.0);
  EXPECT_EQ(j["rejected"]["box"].get<double>(), 10);
  EXPECT_EQ(j["triangles"].get<double>(), 5100);
  EXPECT_TRUE(j["ready"].get<bool>());
  EXPECT_DOUBLE_EQ(prom::summary(s0, prom::Sample{})["frames_per_s"].get<double>(), 0.0);  // no rate from one reading
  EXPECT_FALSE(prom::parse("garbage\n\n{}\n", t0).valid);
}

bool have_three() { return std::filesystem::exists("/usr/share/javascript/three/three.min.js"); }

tcp::endpoint loopback(int port) { return {asio::ip::make_address("127.0.0.1"), std::uint16_t(port)}; }

struct Browser {
  asio::io_context ioc;
  ws::stream<tcp::socket> s{ioc};
  // `host` is the Host header; `origin`, when set, the page's Origin.
  explicit Browser(int port, int rcvbuf = 0, const std::string& host = "127.0.0.1", const std::string& origin = "") {
    tcp::socket& sock = s.next_layer();
    sock.open(tcp::v4());
    if (rcvbuf) sock.set_option(asio::socket_base::receive_buffer_size(rcvbuf));
    sock.connect(loopback(port));
    s.read_message_max(64u << 20);
    if (!origin.empty())
      s.set_option(ws::stream_base::decorator([origin](ws::request_type& r) { r.set(beast::http::field::origin, origin); }));
    s.handshake(host, "/ws");
  }
  // One message: text (JSON) or binary.
  std::pair<bool, std::string> read() {
    beast::flat_buffer b;
    s.read(b);
    return {s.got_text(), beast::buffers_to_string(b.data())};
  }
  void send(const std::string& text) {
    s.text(true);
    s.write(asio::buffer(text));
  }
};

// What a page holds: the last message of every brick since its last full state.
struct PageModel {
  std::map<std::string, std::string> bricks;
  int full_states = 0;
  bool ready = false;
  void take(const std::pair<bool, std::string>& m) {
    if (m.first) {
      const auto j = nlohmann::json::parse(m.second);
      if (j["type"] == "state") {
        bricks.clear();
        ++full_states;
        ready = false;
      } else if (j["type"] == "ready") {
        ready = true;
      }
      return;
    }
    const std::string key = m.second.substr(8, 12);
    if (at<std::uint16_t>(m.second, 6) & kBrickRemoved) bricks.erase(key);
    else bricks[key] = m.second;
  }
};

Payload brick(int x, std::uint64_t version, std::size_t triangles) {
  Mesh m;
  for (std::size_t i = 0; i < 3 * triangles; ++i) {
    m.keys.push_back(i);
    m.positions.push_back({float(i), float(version), 0});
    m.normals.push_back({0, 0, 1});
    m.triangles.push_back(std::uint32_t(i));
  }
  return std::make_shared<const std::string>(encode_brick({x, 0, 0, version, 1, 1, version}, &m));
}

TEST(DashboardServer, ABrowserThatDoesNotReadGetsABoundedQueueThenAFreshFullState) {
  if (!have_three()) GTEST_SKIP() << "Debian's libjs-three is not installed";
  WebOptions o;
  o.address = "127.0.0.1:0";
  o.max_queue_bytes = 1u << 20;
  WebServer web(o);
  std::vector<BrickPayload> initial;
  for (int x = 0; x < 8; ++x) initial.push_back({{x, 0, 0}, brick(x, 1, 100), false});
  web.full_state(R"({"type":"state","epoch":"1","seq":0})", initial);

  Browser fast(web.port()), slow(web.port(), 4096);
  PageModel fast_page, slow_page;
  while (!fast_page.ready) fast_page.take(fast.read());
  // 300 deltas of ~110 KB each (33 MB) while `slow` reads nothing. Each delta
  // waits until `fast` has read the one before, so `fast` never has more than
  // one delta queued and must never be reset, however slowly this machine runs
  // its reader; `slow` must be.
  constexpr int kDeltas = 300;
  std::atomic<int> fast_seen{0};
  std::thread reader([&] {
    try {
      while (fast_seen < kDeltas) {
        const auto m = fast.read();
        fast_page.take(m);
        if (!m.first) ++fast_seen;
      }
    } catch (const std::exception&) {  // shut down below after a timeout
    }
  });
  bool lockstep = true;
  for (int i = 0; i < kDeltas && lockstep; ++i) {
    const auto deadline = std::chrono::steady_clock::now() + 30s;
    while (fast_seen < i && std::chrono::steady_clock::now() < deadline) std::this_thread::sleep_for(100us);
    lockstep = fast_seen >= i;
    if (lockstep) web.deltas({{{i % 8, 0, 0}, brick(i % 8, 2 + i, 1500), false}});
  }
  const auto deadline = std::chrono::steady_clock::now() + 30s;
  while (fast_seen < kDeltas && std::chrono::steady_clock::now() < deadline) std::this_thread::sleep_for(1ms);
  if (fast_seen < kDeltas) ::shutdown(fast.s.next_layer().native_handle(), SHUT_RDWR);
  reader.join();
  ASSERT_EQ(fast_seen, kDeltas) << "the reading browser stopped receiving deltas";
  for (int i = 0; i < 100 && web.stats().overflows == 0; ++i) std::this_thread::sleep_for(10ms);
  EXPECT_GE(web.stats().overflows, 1u) << "the slow browser's queue never overflowed";
  EXPECT_LE(web.stats().max_queued_bytes, o.max_queue_bytes) << "queued past the bound";
  // Now it reads: a fresh full state, then the deltas after it, ending where
  // the fast browser ended.
  while (!(slow_page.ready && slow_page.bricks == fast_page.bricks)) slow_page.take(slow.read());
  EXPECT_GE(slow_page.full_states, 2);
  EXPECT_EQ(fast_page.full_states, 1);
  EXPECT_EQ(slow_page.bricks.size(), 8u);
}

TEST(DashboardServer, ControlNeedsTheFlagAndReachesTheMailbox) {
  if (!have_three()) GTEST_SKIP() << "Debian's libjs-three is not installed";
  for (bool control : {false, true}) {
    WebOptions o;
    o.address = "127.0.0.1:0";
    o.control = control;
    WebServer web(o);
    Browser b(web.port());
    PageModel page;
    while (!page.ready) page.take(b.read());
    b.send(R"({"type":"control","isovalue":0.75,"estimator":"lsn"})");
    if (!control) {
      auto m = b.read();
      while (!m.first || nlohmann::json::parse(m.second)["type"] != "control_result") m = b.read();
      const auto j = nlohmann::json::parse(m.second);
      EXPECT_FALSE(j["ok"].get<bool>());
      EXPECT_NE(j["message"].get<std::string>().find("read-only"), std::string::npos);
      EXPECT_FALSE(web.take_control());
      continue;
    }
    std::optional<ControlAsk> ask;
    for (int i = 0; i < 200 && !ask; ++i, std::this_thread::sleep_for(5ms)) ask = web.take_control();
    ASSERT_TRUE(ask);
    EXPECT_EQ(*ask->isovalue, 0.75f);
    EXPECT_EQ(*ask->estimator, "lsn");
    web.reply(ask->session, R"({"type":"control_result","ok":true,"message":"new epoch 2"})");
    auto m = b.read();
    while (!m.first || nlohmann::json::parse(m.second)["type"] != "control_result") m = b.read();
    EXPECT_TRUE(nlohmann::json::parse(m.second)["ok"].get<bool>());
    // Garbage and non-finite values are refused, not forwarded.
    b.send("{not json");
    b.send(R"({"type":"control","isovalue":"1e999"})");
    int refused = 0;
    while (refused < 2) {
      m = b.read();
      if (m.first && nlohmann::json::parse(m.second)["type"] == "control_result") ++refused;
    }
    EXPECT_FALSE(web.take_control());
    EXPECT_GE(web.stats().bad_requests, 1u);
  }
}

TEST(DashboardServer, BrowsersBeyondTheLimitAreRefusedWith503) {
  if (!have_three()) GTEST_SKIP() << "Debian's libjs-three is not installed";
  WebOptions o;
  o.address = "127.0.0.1:0";
  o.max_browsers = 2;
  WebServer web(o);
  Browser a(web.port()), b(web.port());
  for (int i = 0; i < 200 && web.stats().browsers < 2; ++i) std::this_thread::sleep_for(5ms);
  EXPECT_EQ(web.stats().browsers, 2u);
  EXPECT_THROW(Browser(web.port()), beast::system_error);
  EXPECT_EQ(web.stats().browsers_refused, 1u);
  // The page itself and its scripts are still served.
  asio::io_context ioc;
  beast::tcp_stream s(ioc);
  s.connect(loopback(web.port()));
  for (const char* target : {"/", "/dashboard.js", "/three/three.min.js", "/three/OrbitControls.js", "/nope"}) {
    beast::http::request<beast::http::empty_body> req{beast::http::verb::get, target, 11};
    req.set(beast::http::field::host, "127.0.0.1");
    beast::http::write(s, req);
    beast::flat_buffer buf;
    beast::http::response<beast::http::string_body> res;
    beast::http::read(s, buf, res);
    EXPECT_EQ(res.result_int(), std::string(target) == "/nope" ? 404 : 200) << target;
    if (std::string(target) != "/nope") {
      EXPECT_GT(res.body().size(), 100u) << target;
    }
    // HEAD: the same status and Content-Length, no body (the connection stays usable).
    req.method(beast::http::verb::head);
    beast::http::write(s, req);
    beast::http::response_parser<beast::http::string_body> head;
    head.skip(true);
    beast::http::read(s, buf, head);
    EXPECT_EQ(head.get().result_int(), res.result_int()) << target;
    EXPECT_EQ(head.get()[beast::http::field::content_length], std::to_string(res.body().size())) << target;
    EXPECT_TRUE(head.get().body().empty()) << target;
  }
  beast::http::request<beast::http::empty_body> del{beast::http::verb::delete_, "/", 11};
  del.set(beast::http::field::host, "127.0.0.1");
  beast::http::write(s, del);
  beast::flat_buffer buf;
  beast::http::response<beast::http::string_body> refused;
  beast::http::read(s, buf, refused);
  EXPECT_EQ(refused.result_int(), 405);
  EXPECT_EQ(refused[beast::http::field::allow], "GET, HEAD");
}

// Slowloris: connections that hold partial headers cannot keep the page or
// /healthz from a newcomer (the shared HTTP layer evicts the oldest).
TEST(DashboardServer, ConnectionsHoldingPartialHeadersDoNotLockOutAProbe) {
  if (!have_three()) GTEST_SKIP() << "Debian's libjs-three is not installed";
  WebOptions o;
  o.address = "127.0.0.1:0";
  o.max_http_connections = 16;
  WebServer web(o);
  asio::io_context ioc;
  std::vector<std::unique_ptr<tcp::socket>> held;
  for (int i = 0; i < 100; ++i) {
    auto s = std::make_unique<tcp::socket>(ioc);
    s->connect(loopback(web.port()));
    asio::write(*s, asio::buffer(std::string("GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")));
    held.push_back(std::move(s));
  }
  std::this_thread::sleep_for(50ms);  // past the eviction grace
  int answered = 0;
  for (int i = 0; i < 10; ++i)
    answered += http::get_status("http://127.0.0.1:" + std::to_string(web.port()) + "/healthz", 2000) == 200;
  EXPECT_EQ(answered, 10);
}

TEST(CallerCheck, HostsAreIpLiteralsLocalhostTheBindHostOrAllowed) {
  EXPECT_EQ(host_of("127.0.0.1:8080"), "127.0.0.1");
  EXPECT_EQ(host_of("[::1]:8080"), "::1");
  EXPECT_EQ(host_of("Dash.Example"), "dash.example");
  EXPECT_EQ(host_of("[::1"), "");
  EXPECT_EQ(host_of("a b:80"), "");
  CallerPolicy p;
  p.bind_host = "dash.internal";
  for (const char* ok : {"127.0.0.1:8080", "10.1.2.3", "[::1]:8080", "localhost:8080", "LOCALHOST", "dash.internal:8080", ""})
    EXPECT_TRUE(host_allowed(ok, p)) << ok;
  for (const char* bad : {"evil.example:8080", "127.0.0.1.evil.example", "localhost.evil.example", "[::1", "x y"})
    EXPECT_FALSE(host_allowed(bad, p)) << bad;
  p.allow_hosts = {"Ops.Example"};
  p.allow_origins = {"https://view.example:8443"};
  EXPECT_TRUE(host_allowed("ops.example:8080", p));
  EXPECT_TRUE(host_allowed("view.example:8443", p));
  EXPECT_FALSE(host_allowed("evil.example", p));
}

TEST(CallerCheck, OriginsAreTheDashboardsOwnOrAllowed) {
  CallerPolicy p;
  EXPECT_TRUE(origin_allowed("", "127.0.0.1:8080", p)) << "no Origin: not a browser page";
  EXPECT_TRUE(origin_allowed("http://127.0.0.1:8080", "127.0.0.1:8080", p));
  EXPECT_TRUE(origin_allowed("https://127.0.0.1:8080", "127.0.0.1:8080", p)) << "behind a TLS proxy";
  EXPECT_FALSE(origin_allowed("http://127.0.0.1:9999", "127.0.0.1:8080", p)) << "another port is another origin";
  EXPECT_FALSE(origin_allowed("http://evil.example", "127.0.0.1:8080", p));
  EXPECT_FALSE(origin_allowed("null", "127.0.0.1:8080", p));
  p.allow_origins = {"https://ops.example"};
  EXPECT_TRUE(origin_allowed("https://OPS.example", "127.0.0.1:8080", p));
  EXPECT_FALSE(origin_allowed("http://ops.example", "127.0.0.1:8080", p));
  p.allow_origins = {"*"};
  EXPECT_TRUE(origin_allowed("http://anything.example", "127.0.0.1:8080", p));
  EXPECT_NO_THROW(check_allow_origins({"*", "http://a.example", "https://b.example:8443", "http://[::1]:80"}));
  for (const char* bad : {"a.example", "ftp://a.example", "https://a.example/path", "https://"})
    EXPECT_THROW(check_allow_origins({bad}), std::invalid_argument) << bad;
}

// An HTTP GET with these headers; returns the status and fills `body`.
int get(int port, const std::string& target, const std::string& host, std::string* body = nullptr) {
  asio::io_context ioc;
  beast::tcp_stream s(ioc);
  s.connect(loopback(port));
  beast::http::request<beast::http::empty_body> req{beast::http::verb::get, target, 11};
  req.set(beast::http::field::host, host);
  beast::http::write(s, req);
  beast::flat_buffer buf;
  beast::http::response<beast::http::string_body> res;
  beast::http::read(s, buf, res);
  if (body) *body = res.body();
  return res.result_int();
}

// A page of another site (or one reached by DNS rebinding) cannot open the
// WebSocket, so it cannot send a Control; both are refused with 403 and
// counted, and the dashboard's own page, a client without Origin and an
// allowed origin still can. The counters are on the dashboard's /metrics.
TEST(DashboardServer, AnotherSitesPageAndARebindingHostAreRefusedAndCounted) {
  if (!have_three()) GTEST_SKIP() << "Debian's libjs-three is not installed";
  WebOptions o;
  o.address = "127.0.0.1:0";
  o.control = true;
  o.allow_origins = {"https://ops.example"};
  WebServer web(o);
  const std::string self = "127.0.0.1:" + std::to_string(web.port());
  auto refused_with_403 = [&](const std::string& host, const std::string& origin) {
    try {
      Browser b(web.port(), 0, host, origin);
      return false;
    } catch (const beast::system_error& e) {
      return e.code() == ws::error::upgrade_declined;
    }
  };
  EXPECT_TRUE(refused_with_403(self, "http://evil.example"));
  EXPECT_EQ(web.stats().refused_origin, 1u);
  const std::string rebound = "evil.example:" + std::to_string(web.port());
  EXPECT_TRUE(refused_with_403(rebound, "http://" + rebound)) << "same origin by name, but a rebinding host";
  EXPECT_EQ(web.stats().refused_host, 1u);
  EXPECT_EQ(get(web.port(), "/", rebound), 403);
  EXPECT_EQ(web.stats().refused_host, 2u);
  EXPECT_EQ(web.stats().browsers_total, 0u);
  EXPECT_FALSE(web.take_control());

  for (const auto& [host, origin] : std::vector<std::pair<std::string, std::string>>{
           {self, "http://" + self}, {self, ""}, {"ops.example", "https://ops.example"}}) {
    Browser b(web.port(), 0, host, origin);
    PageModel page;
    while (!page.ready) page.take(b.read());
    b.send(R"({"type":"control","isovalue":0.5})");
    std::optional<ControlAsk> ask;
    for (int i = 0; i < 200 && !ask; ++i, std::this_thread::sleep_for(5ms)) ask = web.take_control();
    EXPECT_TRUE(ask) << host << " " << origin;
  }
  std::string metrics;
  ASSERT_EQ(get(web.port(), "/metrics", self, &metrics), 200);
  EXPECT_NE(metrics.find("isostream_dashboard_refused_total{reason=\"origin\"} 1\n"), std::string::npos) << metrics;
  EXPECT_NE(metrics.find("isostream_dashboard_refused_total{reason=\"host\"} 2\n"), std::string::npos) << metrics;
  EXPECT_NE(metrics.find("isostream_dashboard_browsers_total 3\n"), std::string::npos) << metrics;
  EXPECT_NE(metrics.find("isostream_dashboard_http_evictions_total 0\n"), std::string::npos) << metrics;
  o.allow_origins = {"ops.example"};
  EXPECT_THROW(WebServer{o}, std::runtime_error) << "an --allow-origin that is not an origin";
}

// A page's request over 64 KiB is answered with close code 1009 (message
// too big) and counted, not a TCP reset.
TEST(DashboardServer, AnOversizedRequestClosesWith1009) {
  if (!have_three()) GTEST_SKIP() << "Debian's libjs-three is not installed";
  WebOptions o;
  o.address = "127.0.0.1:0";
  WebServer web(o);
  Browser b(web.port());
  PageModel page;
  while (!page.ready) page.take(b.read());
  b.send(std::string(100 * 1024, 'x'));
  beast::error_code ec;
  for (int i = 0; i < 100 && !ec; ++i) {
    beast::flat_buffer buf;
    b.s.read(buf, ec);
  }
  EXPECT_EQ(ec, ws::error::closed) << ec.message();
  EXPECT_EQ(b.s.reason().code, ws::close_code::too_big);
  for (int i = 0; i < 200 && web.stats().bad_requests == 0; ++i) std::this_thread::sleep_for(5ms);
  EXPECT_GE(web.stats().bad_requests, 1u);
}

TEST(DashboardServer, AMissingThreeJsOrBadAddressIsAClearStartUpError) {
  WebOptions o;
  o.address = "127.0.0.1:0";
  o.three_dir = "/nonexistent";
  try {
    WebServer web(o);
    FAIL() << "started without three.js";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("libjs-three"), std::string::npos) << e.what();
  }
  if (!have_three()) return;
  o = WebOptions{};
  o.address = "localhost";
  EXPECT_THROW(WebServer{o}, std::runtime_error);
  o.address = "127.0.0.1:0";
  o.daemon_metrics_url = "ftp://x";
  EXPECT_THROW(WebServer{o}, std::runtime_error);
}

}  // namespace
}  // namespace isostream::dashboard
