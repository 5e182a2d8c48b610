// http.hpp: the daemon's HTTP side (cpp-httplib, its own thread):
// /metrics (Prometheus text), /healthz (event loop alive), /readyz (sockets
// bound and first mesh built). Also the client used by `isostreamd probe`.
#pragma once
#include <memory>
#include <string>
#include <thread>

#include "isostream/server/metrics.hpp"

namespace httplib { class Server; }

namespace iso::server {

class HttpEndpoint {
 public:
  // address is HOST:PORT; throws std::runtime_error if it cannot listen.
  HttpEndpoint(const Metrics& metrics, const std::string& address);
  ~HttpEndpoint();
  HttpEndpoint(const HttpEndpoint&) = delete;
  HttpEndpoint& operator=(const HttpEndpoint&) = delete;
  int port() const { return port_; }

 private:
  std::unique_ptr<httplib::Server> server_;
  std::thread thread_;
  int port_ = 0;
};

// GET url (http://HOST:PORT/PATH); returns the HTTP status, or 0 when the
// server cannot be reached within timeout_ms.
int http_get_status(const std::string& url, int timeout_ms, std::string* body = nullptr);

}  // namespace iso::server
