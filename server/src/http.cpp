// http.cpp: cpp-httplib wiring for metrics and health.
#include "isostream/server/http.hpp"

#include <httplib.h>

#include <sys/socket.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <stdexcept>

namespace iso::server {

namespace {
std::int64_t steady_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch()).count();
}
}  // namespace

HttpEndpoint::HttpEndpoint(const Metrics& metrics, const std::string& address)
    : server_(std::make_unique<httplib::Server>()) {
  const auto colon = address.rfind(':');
  const std::string where = "--metrics '" + address + "'";
  if (colon == std::string::npos) throw std::runtime_error(where + ": not HOST:PORT");
  const std::string host = address.substr(0, colon), port_text = address.substr(colon + 1);
  int port = -1;
  if (!port_text.empty() && port_text.size() <= 5 &&
      std::all_of(port_text.begin(), port_text.end(), [](char c) { return c >= '0' && c <= '9'; }))
    port = std::stoi(port_text);
  if (port < 0 || port > 65535) throw std::runtime_error(where + ": the port must be a number from 0 to 65535");
  // httplib sets SO_REUSEPORT, which lets a second daemon share the port
  // silently; a port in use must be a start-up error instead.
  server_->set_socket_options([](int sock) {
    int yes = 1;
    setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
  });
  // An idle keep-alive connection holds a worker: keep that short.
  server_->set_keep_alive_timeout(1);
  server_->set_keep_alive_max_count(100);
  server_->set_read_timeout(1, 0);
  server_->set_write_timeout(1, 0);
  server_->Get("/metrics", [&metrics](const httplib::Request&, httplib::Response& res) {
    res.set_content(metrics.render(), "text/plain; version=0.0.4");
  });
  server_->Get("/healthz", [&metrics](const httplib::Request&, httplib::Response& res) {
    const double age = double(steady_ns() - metrics.loop_heartbeat_ns.load()) * 1e-9;
    const bool ok = metrics.loop_heartbeat_ns.load() != 0 && age < 5.0;
    res.status = ok ? 200 : 503;
    res.set_content(ok ? "ok\n" : "event loop stalled\n", "text/plain");
  });
  server_->Get("/readyz", [&metrics](const httplib::Request&, httplib::Response& res) {
    const bool ok = metrics.ready.load();
    res.status = ok ? 200 : 503;
    res.set_content(ok ? "ready\n" : "starting\n", "text/plain");
  });
  port_ = port == 0 ? server_->bind_to_any_port(host) : (server_->bind_to_port(host, port) ? port : -1);
  if (port_ < 0) throw std::runtime_error(where + ": cannot listen (" + std::string(std::strerror(errno)) +
                                          "; is another daemon on this port?)");
  thread_ = std::thread([this] { server_->listen_after_bind(); });
}

HttpEndpoint::~HttpEndpoint() {
  server_->stop();
  if (thread_.joinable()) thread_.join();
}

int http_get_status(const std::string& url, int timeout_ms, std::string* body) {
  // http://HOST:PORT[/PATH]
  const std::string scheme = "http://";
  if (url.rfind(scheme, 0) != 0) return 0;
  const std::string rest = url.substr(scheme.size());
  const auto slash = rest.find('/');
  const std::string hostport = rest.substr(0, slash);
  const std::string path = slash == std::string::npos ? "/" : rest.substr(slash);
  const auto colon = hostport.rfind(':');
  if (colon == std::string::npos) return 0;
  int port = 0;
  try { port = std::stoi(hostport.substr(colon + 1)); } catch (const std::exception&) { return 0; }
  httplib::Client cli(hostport.substr(0, colon), port);
  const auto t = std::chrono::milliseconds(timeout_ms);
  cli.set_connection_timeout(t);
  cli.set_read_timeout(t);
  auto res = cli.Get(path);
  if (!res) return 0;
  if (body) *body = res->body;
  return res->status;
}

}  // namespace iso::server
