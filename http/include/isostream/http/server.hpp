// server.hpp: the one HTTP layer of isostream, on Boost.Beast. The daemon
// serves /metrics and its probes with it (server/http.hpp), the dashboard
// its page, scripts and WebSocket upgrade (dashboard/web_server.hpp).
//
// A Server runs one single-threaded Asio loop on a thread of its own, so an
// idle connection costs a socket and a few hundred bytes, never a thread:
// a flood of idle or slow connections cannot starve a probe. Every
// connection is bounded: at most Limits::max_connections at once (when
// full, the oldest connection waiting for a request is closed to admit the
// new one, else the oldest one partway through sending its headers), a
// request must arrive whole within request_ms with headers of at most
// header_bytes and a body of at most body_bytes, an answer be taken within
// write_ms, and a connection serves at most max_requests.
#pragma once
#include <utility>  // before Asio: Boost 1.74's awaitable.hpp uses std::exchange without it

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/http/message.hpp>
#include <boost/beast/http/string_body.hpp>

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include "isostream/http/counters.hpp"

namespace isostream::http {

using Request = boost::beast::http::request<boost::beast::http::string_body>;
using Response = boost::beast::http::response<boost::beast::http::string_body>;

struct Limits {
  int max_connections = 256;     // open connections at once
  int request_ms = 1000;         // idle keep-alive and slow requests are closed after this
  int write_ms = 1000;           // a peer that does not take its answer is closed after this
  int max_requests = 100;        // requests per connection
  int evict_grace_ms = 25;       // a connection this young is never evicted for a newcomer
  std::uint32_t header_bytes = 8192;
  std::uint32_t body_bytes = 4096;
};

struct HostPort {
  std::string host;  // without an IPv6 address's brackets
  int port = -1;     // 0..65535
};
// HOST:PORT with PORT 0..65535 (an IPv6 host may be bracketed: [::1]:9100);
// empty when `address` is not of that form.
std::optional<HostPort> split_host_port(const std::string& address);

class Server {
 public:
  // Fills `res` (status, type, body) for `req`; the server sets the
  // version, keep-alive, Content-Length, and drops the body of a HEAD.
  using Handler = std::function<void(const Request& req, Response& res)>;
  // Offered every request before the handler; returns true when it took
  // the socket (a WebSocket upgrade), which then leaves the server's count.
  using Upgrade = std::function<bool(Request& req, boost::asio::ip::tcp::socket& socket)>;

  // Listens on `address` (HOST:PORT, port 0 = any free port) and starts the
  // loop's thread; counts into `counters` (which must outlive the server)
  // or, when null, its own. Throws std::runtime_error naming `flag` and the
  // address when it is malformed or cannot listen.
  Server(const std::string& flag, const std::string& address, Limits limits, Handler handler, Upgrade upgrade = {},
         Counters* counters = nullptr);
  ~Server();  // stop() and release everything
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  int port() const;
  const Counters& counters() const;
  // The loop: post work to it; objects made on it run on the server's thread.
  boost::asio::io_context& context();
  // Stops the loop and joins its thread (idempotent). Pending operations are
  // abandoned; their connections close when the server is destroyed.
  void stop();

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

// GET url (http://HOST:PORT/PATH); returns the HTTP status, or 0 when the
// server cannot be reached or does not answer within timeout_ms in all.
int get_status(const std::string& url, int timeout_ms, std::string* body = nullptr);

}  // namespace isostream::http
