// The daemon's HTTP endpoint under floods of idle, slow and stray
// connections: health stays answerable, the connection count stays bounded,
// and shutdown does not wait for peers. Real sockets on loopback.
#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <chrono>
#include <string>
#include <thread>
#include <vector>

#include "isostream/server/http.hpp"

using namespace isostream::server;
using namespace std::chrono_literals;

namespace {

std::int64_t now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

// A raw loopback TCP connection (the test plays a careless or hostile peer).
int connect_to(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(std::uint16_t(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    close(fd);
    return -1;
  }
  return fd;
}

// True when the server closed fd (read returns 0 or an error) within ms.
bool closed_by_server(int fd, int ms) {
  pollfd p{fd, POLLIN, 0};
  const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(ms);
  char buf[4096];
  while (std::chrono::steady_clock::now() < end) {
    if (poll(&p, 1, 20) > 0) {
      const ssize_t n = read(fd, buf, sizeof buf);
      if (n <= 0) return true;
    }
  }
  return false;
}

std::string url(const HttpEndpoint& h, const std::string& path) {
  return "http://127.0.0.1:" + std::to_string(h.port()) + path;
}

struct Served {
  Metrics metrics;
  HttpEndpoint http;
  explicit Served(HttpLimits limits = {}) : http(metrics, "127.0.0.1:0", limits) {
    metrics.loop_heartbeat_ns = now_ns();
  }
};

}  // namespace

TEST(Http, RoutesAnswerWithTheirStatus) {
  Served s;
  std::string body;
  EXPECT_EQ(http_get_status(url(s.http, "/metrics"), 2000, &body), 200);
  EXPECT_NE(body.find("isostream_frames_accepted_total 0"), std::string::npos);
  EXPECT_NE(body.find("isostream_http_connections 1"), std::string::npos);
  EXPECT_EQ(http_get_status(url(s.http, "/healthz"), 2000), 200);
  EXPECT_EQ(http_get_status(url(s.http, "/readyz"), 2000), 503);
  s.metrics.ready = true;
  EXPECT_EQ(http_get_status(url(s.http, "/readyz?verbose=1"), 2000), 200);
  EXPECT_EQ(http_get_status(url(s.http, "/nope"), 2000), 404);
  s.metrics.loop_heartbeat_ns = now_ns() - std::int64_t(10e9);  // the loop stopped beating 10 s ago
  EXPECT_EQ(http_get_status(url(s.http, "/healthz"), 2000, &body), 503);
  EXPECT_EQ(body, "event loop stalled\n");
}

TEST(Http, HeadAnswersWithGetsHeadersAndNoBodyOnAKeptAliveConnection) {
  Served s;
  const int fd = connect_to(s.http.port());
  ASSERT_GE(fd, 0);
  // HEAD then GET on one connection: a body after HEAD would be read as the
  // start of the GET's answer.
  const std::string two = "HEAD /healthz HTTP/1.1\r\nHost: x\r\n\r\nGET /healthz HTTP/1.1\r\nHost: x\r\n\r\n";
  ASSERT_EQ(write(fd, two.data(), two.size()), ssize_t(two.size()));
  std::string got;
  for (int i = 0; i < 100 && got.find("ok\n") == std::string::npos; ++i) {
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, 50) <= 0) continue;
    char buf[1024];
    const ssize_t n = read(fd, buf, sizeof buf);
    if (n <= 0) break;
    got.append(buf, std::size_t(n));
  }
  close(fd);
  const auto second = got.find("HTTP/1.1", 1);
  ASSERT_NE(second, std::string::npos) << got;
  const std::string head = got.substr(0, second), get = got.substr(second);
  EXPECT_EQ(head.rfind("HTTP/1.1 200", 0), 0u) << head;
  EXPECT_NE(head.find("Content-Length: 3\r\n"), std::string::npos) << head;
  EXPECT_EQ(head.substr(head.size() - 4), "\r\n\r\n") << "HEAD carried a body: " << head;
  EXPECT_EQ(get.rfind("HTTP/1.1 200", 0), 0u) << get;
  EXPECT_EQ(get.substr(get.size() - 3), "ok\n") << get;
}

TEST(Http, OtherMethodsAndGarbageAreRefusedWithoutHarm) {
  Served s;
  const int fd = connect_to(s.http.port());
  ASSERT_GE(fd, 0);
  const std::string post = "POST /metrics HTTP/1.1\r\nHost: x\r\nContent-Length: 0\r\n\r\n";
  ASSERT_EQ(write(fd, post.data(), post.size()), ssize_t(post.size()));
  char buf[512] = {};
  pollfd p{fd, POLLIN, 0};
  ASSERT_GT(poll(&p, 1, 2000), 0);
  ASSERT_GT(read(fd, buf, sizeof buf - 1), 0);
  EXPECT_EQ(std::string(buf).rfind("HTTP/1.1 405", 0), 0u) << buf;
  EXPECT_NE(std::string(buf).find("Allow: GET, HEAD\r\n"), std::string::npos) << buf;
  close(fd);

  const int junk = connect_to(s.http.port());
  const std::string garbage(20000, 'G');  // no request line, over the header limit
  (void)!write(junk, garbage.data(), garbage.size());
  EXPECT_TRUE(closed_by_server(junk, 3000));
  close(junk);
  EXPECT_EQ(http_get_status(url(s.http, "/healthz"), 2000), 200);
}

TEST(Http, HealthAnswersWhileThousandsOfIdleConnectionsAreOpen) {
  HttpLimits limits;
  limits.max_connections = 64;
  limits.request_ms = 60000;  // the idle ones would stay for a minute: only eviction makes room
  Served s(limits);
  std::vector<int> idle;
  for (int i = 0; i < 3000; ++i) {
    const int fd = connect_to(s.http.port());
    ASSERT_GE(fd, 0) << "connection " << i;
    idle.push_back(fd);
  }
  // Every probe is answered, each through a fresh connection.
  for (int i = 0; i < 20; ++i) EXPECT_EQ(http_get_status(url(s.http, "/healthz"), 2000), 200) << "probe " << i;
  EXPECT_LE(s.http.open_connections(), 64u);
  EXPECT_GE(s.metrics.http.evicted, 3000u - 64u);
  for (int fd : idle) close(fd);
}

TEST(Http, AFreshConnectionIsNotEvictedBeforeItsRequestCanArrive) {
  // Most of the table is held by half-sent requests, the rest churns with
  // idle connections arriving every millisecond. A probe that connected
  // but has not written yet (a busy client, a slow scheduler) must not be
  // the one evicted just because the older idle ones are already gone.
  HttpLimits limits;
  limits.max_connections = 64;
  limits.request_ms = 60000;
  limits.evict_grace_ms = 300;
  Served s(limits);
  std::vector<int> held;
  for (int i = 0; i < 56; ++i) {
    const int fd = connect_to(s.http.port());
    ASSERT_GE(fd, 0);
    ASSERT_EQ(write(fd, "GET /metr", 9), 9);
    held.push_back(fd);
  }
  std::this_thread::sleep_for(400ms);  // past their grace
  const int probe = connect_to(s.http.port());
  ASSERT_GE(probe, 0);
  for (int i = 0; i < 40; ++i) {  // the churn goes on while the probe has said nothing
    const int fd = connect_to(s.http.port());
    ASSERT_GE(fd, 0);
    held.push_back(fd);
    std::this_thread::sleep_for(1ms);
  }
  const std::string req = "GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n";
  ASSERT_EQ(write(probe, req.data(), req.size()), ssize_t(req.size()));
  pollfd p{probe, POLLIN, 0};
  ASSERT_GT(poll(&p, 1, 2000), 0);
  char buf[512] = {};
  ASSERT_GT(read(probe, buf, sizeof buf - 1), 0) << "the probe was evicted";
  EXPECT_EQ(std::string(buf).rfind("HTTP/1.1 200", 0), 0u) << buf;
  EXPECT_LE(s.http.open_connections(), 64u);
  close(probe);
  for (int fd : held) close(fd);
}

TEST(Http, SlowAndIdlePeersAreClosedAfterTheRequestTimeout) {
  HttpLimits limits;
  limits.request_ms = 300;
  Served s(limits);
  const int idle = connect_to(s.http.port());
  const int slow = connect_to(s.http.port());
  ASSERT_GE(idle, 0);
  ASSERT_GE(slow, 0);
  // The slow one trickles a request a byte at a time, never finishing within the timeout.
  const std::string req = "GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n";
  bool slow_closed = false;
  for (char c : req) {
    if (write(slow, &c, 1) != 1 || closed_by_server(slow, 100)) {
      slow_closed = true;
      break;
    }
  }
  EXPECT_TRUE(slow_closed || closed_by_server(slow, 2000));
  EXPECT_TRUE(closed_by_server(idle, 2000));
  close(idle);
  close(slow);
  EXPECT_EQ(http_get_status(url(s.http, "/healthz"), 2000), 200);
}

TEST(Http, ShutdownDoesNotWaitForOpenConnections) {
  auto s = std::make_unique<Served>();
  std::vector<int> fds;
  for (int i = 0; i < 200; ++i) fds.push_back(connect_to(s->http.port()));
  // Half of them are mid-request.
  for (std::size_t i = 0; i < fds.size(); i += 2) (void)!write(fds[i], "GET /met", 8);
  const auto t0 = std::chrono::steady_clock::now();
  s.reset();
  // A bound on a hang, not a speed figure: the limit is 2 s.
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 2s);
  for (int fd : fds) EXPECT_TRUE(closed_by_server(fd, 1000));
  for (int fd : fds) close(fd);
}

TEST(Http, BadAddressesNameTheFlagAndValue) {
  Metrics m;
  auto message = [&](const std::string& address) {
    try {
      HttpEndpoint h(m, address);
    } catch (const std::exception& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_EQ(message("127.0.0.1:abc").rfind("--metrics '127.0.0.1:abc'", 0), 0u);
  EXPECT_EQ(message("127.0.0.1:70000").rfind("--metrics '127.0.0.1:70000'", 0), 0u);
  EXPECT_EQ(message("no-port").rfind("--metrics 'no-port'", 0), 0u);
  HttpEndpoint first(m, "127.0.0.1:0");
  const std::string busy = "127.0.0.1:" + std::to_string(first.port());
  EXPECT_NE(message(busy).find("cannot listen"), std::string::npos);
  EXPECT_EQ(http_get_status("http://127.0.0.1:1/healthz", 500), 0);  // nothing listens there
}
