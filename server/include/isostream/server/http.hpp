// http.hpp: the daemon's HTTP side on the shared HTTP layer (http/server.hpp):
// /metrics (Prometheus text), /healthz (event loop alive), /readyz (sockets
// bound, first mesh built, state store writable); GET and HEAD only. Its
// connections are bounded and evicted as server.hpp says (--http-max-
// connections, --http-timeout-ms).
#pragma once
#include <cstddef>
#include <memory>
#include <string>

#include "isostream/http/server.hpp"
#include "isostream/server/metrics.hpp"

namespace isostream::server {

using HttpLimits = http::Limits;

class HttpEndpoint {
 public:
  // address is HOST:PORT (port 0 = any free port); throws std::runtime_error
  // naming --metrics and the value if it is malformed or cannot listen.
  HttpEndpoint(Metrics& metrics, const std::string& address, HttpLimits limits = {});
  int port() const { return server_.port(); }
  std::size_t open_connections() const { return server_.counters().connections.load(); }

 private:
  http::Server server_;
};

// GET url (http://HOST:PORT/PATH); returns the HTTP status, or 0 when the
// server cannot be reached or does not answer within timeout_ms in all.
inline int http_get_status(const std::string& url, int timeout_ms, std::string* body = nullptr) {
  return http::get_status(url, timeout_ms, body);
}

}  // namespace isostream::server
