// web_server.hpp: the browser side of `isostream dashboard`. One Asio thread
// (Boost.Beast) serves the page, its scripts (three.js from Debian's
// libjs-three, read from disk at start) and a WebSocket per browser that
// carries the surface: a full state on connect, then deltas.
//
// The subscriber thread hands over encoded messages (shared, never copied
// per browser) through the public calls, which post to the Asio thread; that
// thread owns every session and the cache of the current brick messages, so
// no lock guards them. A browser that does not keep up has a bounded queue:
// when the deltas queued for it pass max_queue_bytes they are dropped and
// the browser gets a fresh full state instead (the cache's current messages,
// shared), so memory stays bounded whatever it does.
//
// The page may ask for a Control (isovalue, estimator); the request waits in
// a one-slot mailbox for the subscriber thread, which sends it to the daemon
// and answers through reply(). Without `control` the page is read-only.
//
// Who is calling (caller_check.hpp): every request's Host must be an IP
// literal, localhost, the --http host or an allowed one (403 otherwise:
// DNS rebinding), and a WebSocket upgrade's Origin this dashboard's own or
// an allowed one (403: another site's page); both are counted. /metrics
// serves the dashboard's own counters in Prometheus text.
#pragma once
#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "isostream/subscriber/mesh_store.hpp"

namespace isostream::dashboard {

struct WebOptions {
  std::string address = "127.0.0.1:8080";              // HOST:PORT, port 0 = any free one
  std::string three_dir = "/usr/share/javascript/three";  // Debian's libjs-three
  std::size_t max_queue_bytes = 64u << 20;             // deltas queued per browser before a full state replaces them
  int max_browsers = 32;                               // WebSocket sessions at once
  int max_http_connections = 64;                       // plain HTTP connections at once
  std::string daemon_metrics_url;                      // http://HOST:PORT/metrics of isostreamd, empty = none
  bool control = false;                                // pages may send Control
  std::vector<std::string> allow_origins;              // --allow-origin: more origins whose pages may connect ("*" = any)
  std::vector<std::string> allow_hosts;                // --allow-host: more names the dashboard may be reached by
};

using Payload = std::shared_ptr<const std::string>;

struct BrickPayload {
  subscriber::BrickKey key;
  Payload payload;  // the binary brick message (brick_wire.hpp)
  bool removed = false;
};

struct ControlAsk {
  std::uint64_t session = 0;
  std::optional<float> isovalue;
  std::optional<std::string> estimator;
};

struct WebStats {
  std::atomic<std::uint64_t> browsers{0};        // open WebSocket sessions
  std::atomic<std::uint64_t> browsers_total{0};  // accepted over the run
  std::atomic<std::uint64_t> browsers_refused{0};
  std::atomic<std::uint64_t> full_states{0};     // sent, the first of each browser included
  std::atomic<std::uint64_t> overflows{0};       // queues replaced by a full state
  std::atomic<std::uint64_t> messages{0};        // WebSocket messages written
  std::atomic<std::uint64_t> max_queued_bytes{0};  // the most delta bytes queued for one browser
  std::atomic<std::uint64_t> bad_requests{0};    // unreadable page messages, unknown paths
  std::atomic<std::uint64_t> refused_origin{0};  // WebSocket upgrades from another site's page
  std::atomic<std::uint64_t> refused_host{0};    // requests naming a host not allowed (DNS rebinding)
};

class WebServer {
 public:
  // Binds and starts serving; throws std::runtime_error naming the option
  // when the address is bad, the port is taken, three.js is missing or an
  // --allow-origin is not an origin.
  explicit WebServer(WebOptions options);
  ~WebServer();
  WebServer(const WebServer&) = delete;
  WebServer& operator=(const WebServer&) = delete;
  int port() const;

  // A new surface: every browser drops what it holds and gets this.
  void full_state(std::string state_json, std::vector<BrickPayload> bricks);
  // Bricks changed since the last call, in the order they were applied.
  void deltas(std::vector<BrickPayload> bricks);
  // A JSON text message for every browser (and the next ones to connect).
  void status(std::string json);
  // The page's Control request, if one waits; then reply() to that session.
  std::optional<ControlAsk> take_control();
  void reply(std::uint64_t session, std::string json);

  const WebStats& stats() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace isostream::dashboard
