// http.cpp: cpp-httplib wiring for metrics and health.
#include "isostream/server/http.hpp"

#include <httplib.h>

#include <chrono>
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
  if (colon == std::string::npos) throw std::runtime_error("metrics address '" + address + "' is not HOST:PORT");
  const std::string host = address.substr(0, colon);
  const int port = std::stoi(address.substr(colon + 1));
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
  if (port_ < 0) throw std::runtime_error("cannot listen for metrics on " + address);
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
