// http.cpp: the daemon's three routes (see http.hpp).
#include "isostream/server/http.hpp"

#include <boost/beast/http.hpp>

#include <chrono>

namespace isostream::server {

namespace bhttp = boost::beast::http;

namespace {

std::int64_t steady_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch()).count();
}

// The three routes; anything else is 404, any method but GET and HEAD 405.
void answer(const Metrics& metrics, const http::Request& req, http::Response& res) {
  res.set(bhttp::field::server, "isostreamd");
  std::string_view target(req.target().data(), req.target().size());
  target = target.substr(0, target.find('?'));
  auto text = [&](bhttp::status status, std::string body, const char* type = "text/plain") {
    res.result(status);
    res.set(bhttp::field::content_type, type);
    res.body() = std::move(body);
  };
  if (req.method() != bhttp::verb::get && req.method() != bhttp::verb::head) {
    res.set(bhttp::field::allow, "GET, HEAD");
    text(bhttp::status::method_not_allowed, "only GET and HEAD\n");
  } else if (target == "/metrics") {
    text(bhttp::status::ok, metrics.render(), "text/plain; version=0.0.4");
  } else if (target == "/healthz") {
    const std::int64_t beat = metrics.loop_heartbeat_ns.load();
    const bool ok = beat != 0 && double(steady_ns() - beat) * 1e-9 < 5.0;
    text(ok ? bhttp::status::ok : bhttp::status::service_unavailable, ok ? "ok\n" : "event loop stalled\n");
  } else if (target == "/readyz") {
    const bool bus_down = metrics.bus.shard.load() >= 0 && !metrics.bus.connected.load();
    const bool ok = metrics.ready.load() && metrics.store_ok.load() && !bus_down;
    text(ok ? bhttp::status::ok : bhttp::status::service_unavailable,
         ok                       ? "ready\n"
         : !metrics.ready.load()  ? "starting\n"
         : bus_down               ? "bus unreachable\n"
                                  : "state store failing\n");
  } else {
    text(bhttp::status::not_found, "not found: try /metrics, /healthz or /readyz\n");
  }
}

}  // namespace

HttpEndpoint::HttpEndpoint(Metrics& metrics, const std::string& address, HttpLimits limits)
    : server_("--metrics", address, limits,
              [&metrics](const http::Request& req, http::Response& res) { answer(metrics, req, res); }, {},
              &metrics.http) {}

}  // namespace isostream::server
