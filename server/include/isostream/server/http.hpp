// http.hpp: the daemon's HTTP side — /metrics (Prometheus text), /healthz
// (event loop alive), /readyz (sockets bound and first mesh built) — on its
// own thread, plus the small client `isostreamd probe` uses.
//
// Built on Boost.Beast over one single-threaded Asio loop, so an idle
// connection costs a socket and a few hundred bytes, never a thread: a flood
// of idle or slow connections cannot starve /healthz. Every connection is
// bounded: at most HttpLimits::max_connections at once (when full, the
// oldest connection that is waiting for a request is closed to admit the new
// one), a request must arrive whole within request_ms, an answer be taken
// within write_ms, and a connection serves at most max_requests.
#pragma once
#include <cstddef>
#include <memory>
#include <string>

#include "isostream/server/metrics.hpp"

namespace isostream::server {

struct HttpLimits {
  int max_connections = 256;   // open connections at once (--http-max-connections)
  int request_ms = 1000;       // idle keep-alive and slow requests are closed after this
  int write_ms = 1000;         // a peer that does not take its answer is closed after this
  int max_requests = 100;      // requests per connection
  int evict_grace_ms = 25;     // a connection this young is never evicted for a newcomer
};

class HttpEndpoint {
 public:
  // address is HOST:PORT (port 0 = any free port); throws std::runtime_error
  // naming --metrics and the value if it is malformed or cannot listen.
  HttpEndpoint(Metrics& metrics, const std::string& address, HttpLimits limits = {});
  ~HttpEndpoint();  // closes every connection and returns promptly
  HttpEndpoint(const HttpEndpoint&) = delete;
  HttpEndpoint& operator=(const HttpEndpoint&) = delete;
  int port() const;
  std::size_t open_connections() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

// GET url (http://HOST:PORT/PATH); returns the HTTP status, or 0 when the
// server cannot be reached or does not answer within timeout_ms in all.
int http_get_status(const std::string& url, int timeout_ms, std::string* body = nullptr);

}  // namespace isostream::server
