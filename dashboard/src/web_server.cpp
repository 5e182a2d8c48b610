// web_server.cpp: see web_server.hpp.
#include "isostream/dashboard/web_server.hpp"

#include <utility>  // before Asio: Boost 1.74's awaitable.hpp uses std::exchange without it

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <nlohmann/json.hpp>

#include <chrono>
#include <cmath>
#include <deque>
#include <fstream>
#include <list>
#include <sstream>
#include <stdexcept>

#include "isostream/dashboard/caller_check.hpp"
#include "isostream/dashboard/prom_text.hpp"
#include "isostream/http/server.hpp"
#include "web_assets.hpp"

namespace isostream::dashboard {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace bhttp = beast::http;
namespace ws = beast::websocket;
using tcp = asio::ip::tcp;
using Clock = std::chrono::steady_clock;

namespace {

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return {};
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

Payload text(std::string s) { return std::make_shared<const std::string>(std::move(s)); }

constexpr std::size_t kMaxRequest = 64 * 1024;  // a page's request (Control); larger: closed with 1009

}  // namespace

struct WebServer::Impl {
  struct WsSession;

  Impl(WebOptions o) : opt(std::move(o)) {}

  WebOptions opt;
  CallerPolicy callers;
  http::Counters http_counters;
  // Owned by the server's loop thread. Declared before `server`: destroying it
  // destroys the pending handlers, with them the sessions, which unlink
  // from `browsers` and update `stats` as they go.
  WebStats stats;
  std::list<WsSession*> browsers;
  std::uint64_t next_id = 1;
  std::string state_json = R"({"type":"state","epoch":0,"seq":0,"bricks":0,"connected":false})";
  std::map<subscriber::BrickKey, Payload> cache;  // the current message of every brick
  Payload last_status, last_daemon;
  prom::Sample previous_scrape;

  // Control mailbox, shared with the subscriber thread.
  std::mutex mailbox_mutex;
  std::optional<ControlAsk> mailbox;

  std::string three_js, orbit_js;
  std::string metrics_host, metrics_port, metrics_target;  // of daemon_metrics_url
  // The HTTP layer and its loop's thread, which owns every session; after
  // everything the sessions touch, so that they go first. The timer runs on
  // that loop and goes before it.
  std::unique_ptr<http::Server> server;
  std::optional<asio::steady_timer> scrape_timer;

  void route(const http::Request& req, http::Response& res);
  bool upgrade(http::Request& req, tcp::socket& socket);
  // Returns the reason a request is refused (counted), or nothing.
  std::optional<std::string> refusal(const http::Request& req, bool websocket, bool count);
  std::string metrics_text() const;
  void send_full_state(WsSession& s);
  void broadcast(const Payload& p, bool binary);
  void scrape();
};

// One browser. Writes one message at a time from its queue; reads the
// page's requests. Unlinks itself from the browser list when destroyed.
struct WebServer::Impl::WsSession : std::enable_shared_from_this<WsSession> {
  struct Out {
    Payload data;
    bool binary = false;
    bool counted = false;  // a delta, counted against max_queue_bytes
  };

  WsSession(Impl& owner, tcp::socket socket) : impl(owner), stream(std::move(socket)) {}
  ~WsSession() {
    if (linked) {
      impl.browsers.erase(pos);
      impl.stats.browsers.store(impl.browsers.size());
    }
  }

  Impl& impl;
  ws::stream<beast::tcp_stream> stream;
  beast::flat_buffer in;
  std::deque<Out> queue;
  std::size_t queued_bytes = 0;
  bool writing = false, closed = false, linked = false;
  std::list<WsSession*>::iterator pos;
  std::uint64_t id = 0;

  void start(bhttp::request<bhttp::string_body> req) {
    beast::get_lowest_layer(stream).expires_never();
    auto t = ws::stream_base::timeout::suggested(beast::role_type::server);
    t.idle_timeout = std::chrono::seconds(30);  // a browser that answers no ping for 30 s is gone
    stream.set_option(t);
    // The page only sends small requests (kMaxRequest); a larger one is read
    // whole up to 1 MiB so the close handshake can answer it with 1009
    // (Beast's own limit tears the connection down with the rest unread,
    // which the peer sees as a reset).
    stream.read_message_max(1u << 20);
    stream.async_accept(req, [self = shared_from_this()](beast::error_code ec) {
      if (ec) return;
      self->id = self->impl.next_id++;
      self->pos = self->impl.browsers.insert(self->impl.browsers.end(), self.get());
      self->linked = true;
      self->impl.stats.browsers.store(self->impl.browsers.size());
      ++self->impl.stats.browsers_total;
      self->impl.send_full_state(*self);
      self->read();
    });
  }

  void enqueue(Payload p, bool binary, bool counted) {
    if (closed) return;
    if (counted) {
      if (queued_bytes + p->size() > impl.opt.max_queue_bytes) {
        // It is not keeping up: what it has not taken is superseded by the
        // current state, sent in place of the queue.
        ++impl.stats.overflows;
        impl.send_full_state(*this);
        return;
      }
      queued_bytes += p->size();
      if (queued_bytes > impl.stats.max_queued_bytes.load()) impl.stats.max_queued_bytes.store(queued_bytes);
    }
    queue.push_back({std::move(p), binary, counted});
    pump();
  }

  // Drops everything not yet being written (the message in flight stays:
  // a WebSocket message cannot be cut off).
  void clear_queue() {
    const std::size_t keep = writing ? 1 : 0;
    while (queue.size() > keep) queue.pop_back();
    queued_bytes = keep && queue.front().counted ? queue.front().data->size() : 0;
  }

  void pump() {
    if (writing || closed || queue.empty()) return;
    writing = true;
    const Out& o = queue.front();
    stream.binary(o.binary);
    stream.async_write(asio::buffer(*o.data), [self = shared_from_this()](beast::error_code ec, std::size_t) {
      self->writing = false;
      if (ec) {
        self->closed = true;
        self->queue.clear();
        return;
      }
      ++self->impl.stats.messages;
      if (!self->queue.empty()) {
        if (self->queue.front().counted) self->queued_bytes -= std::min(self->queued_bytes, self->queue.front().data->size());
        self->queue.pop_front();
      }
      self->pump();
    });
  }

  void read() {
    stream.async_read(in, [self = shared_from_this()](beast::error_code ec, std::size_t) {
      if (ec) {
        // Gone (or sent garbage): cancel a write that may wait on it too.
        self->closed = true;
        beast::error_code ignored;
        beast::get_lowest_layer(self->stream).socket().close(ignored);
        return;
      }
      if (self->in.size() > kMaxRequest) {
        ++self->impl.stats.bad_requests;
        self->closed = true;
        self->queue.clear();
        self->in.consume(self->in.size());
        self->stream.async_close(ws::close_reason(ws::close_code::too_big, "request over 64 KiB"),
                                 [self](beast::error_code) {});
        return;
      }
      const std::string msg = beast::buffers_to_string(self->in.data());
      self->in.consume(self->in.size());
      self->on_message(msg);
      self->read();
    });
  }

  void answer(nlohmann::json j) { enqueue(text(j.dump()), false, true); }

  void on_message(const std::string& msg) {
    nlohmann::json j = nlohmann::json::parse(msg, nullptr, false);
    if (j.is_discarded() || !j.is_object() || !j.contains("type") || !j["type"].is_string()) {
      ++impl.stats.bad_requests;
      return answer({{"type", "control_result"}, {"ok", false}, {"message", "not a JSON object with a type"}});
    }
    if (j["type"] != "control") {
      ++impl.stats.bad_requests;
      return answer({{"type", "control_result"}, {"ok", false}, {"message", "unknown request type"}});
    }
    if (!impl.opt.control)
      return answer({{"type", "control_result"}, {"ok", false}, {"message", "this dashboard is read-only (start it with --control)"}});
    ControlAsk ask;
    ask.session = id;
    if (j.contains("isovalue")) {
      if (!j["isovalue"].is_number() || !std::isfinite(j["isovalue"].get<double>()))
        return answer({{"type", "control_result"}, {"ok", false}, {"message", "isovalue must be a finite number"}});
      ask.isovalue = j["isovalue"].get<float>();
    }
    if (j.contains("estimator")) {
      if (!j["estimator"].is_string() || j["estimator"].get<std::string>().size() > 32)
        return answer({{"type", "control_result"}, {"ok", false}, {"message", "estimator must be a name"}});
      ask.estimator = j["estimator"].get<std::string>();
    }
    std::lock_guard<std::mutex> lock(impl.mailbox_mutex);
    if (impl.mailbox)
      return answer({{"type", "control_result"}, {"ok", false}, {"message", "another change is in progress"}});
    impl.mailbox = std::move(ask);
  }
};

// The WebSocket of a new browser, while there is room for one.
bool WebServer::Impl::upgrade(http::Request& req, tcp::socket& socket) {
  std::string_view target(req.target().data(), req.target().size());
  target = target.substr(0, target.find('?'));
  if (target != "/ws" || !ws::is_upgrade(req) || browsers.size() >= std::size_t(opt.max_browsers)) return false;
  if (refusal(req, true, false)) return false;  // route() answers 403 and counts it
  std::make_shared<WsSession>(*this, std::move(socket))->start(std::move(req));
  return true;
}

std::optional<std::string> WebServer::Impl::refusal(const http::Request& req, bool websocket, bool count) {
  const auto field = [&](bhttp::field f) {
    const auto v = req[f];
    return std::string_view(v.data(), v.size());
  };
  const std::string_view host = field(bhttp::field::host);
  if (!host_allowed(host, callers)) {
    if (count) ++stats.refused_host;
    return "host '" + std::string(host.substr(0, 100)) + "' is not this dashboard's (start it with --allow-host NAME)";
  }
  const std::string_view origin = field(bhttp::field::origin);
  if (websocket && !origin_allowed(origin, host, callers)) {
    if (count) ++stats.refused_origin;
    return "origin '" + std::string(origin.substr(0, 100)) + "' may not connect (start the dashboard with --allow-origin ORIGIN)";
  }
  return std::nullopt;
}

std::string WebServer::Impl::metrics_text() const {
  std::string t;
  auto one = [&](const char* name, const char* type, const char* help, std::uint64_t v, const char* labels = "") {
    if (!*labels) t += std::string("# HELP ") + name + " " + help + "\n# TYPE " + name + " " + type + "\n";
    t += std::string(name) + labels + " " + std::to_string(v) + "\n";
  };
  one("isostream_dashboard_browsers", "gauge", "WebSocket sessions open", stats.browsers.load());
  one("isostream_dashboard_browsers_total", "counter", "WebSocket sessions accepted", stats.browsers_total.load());
  t += "# HELP isostream_dashboard_refused_total Requests refused, by reason\n"
       "# TYPE isostream_dashboard_refused_total counter\n";
  one("isostream_dashboard_refused_total", "", "", stats.browsers_refused.load(), "{reason=\"browsers\"}");
  one("isostream_dashboard_refused_total", "", "", stats.refused_origin.load(), "{reason=\"origin\"}");
  one("isostream_dashboard_refused_total", "", "", stats.refused_host.load(), "{reason=\"host\"}");
  one("isostream_dashboard_bad_requests_total", "counter", "Unreadable page messages and unknown paths",
      stats.bad_requests.load());
  one("isostream_dashboard_http_evictions_total", "counter", "HTTP connections closed to admit newcomers",
      http_counters.evicted.load());
  one("isostream_dashboard_http_connections", "gauge", "Plain HTTP connections open", http_counters.connections.load());
  one("isostream_dashboard_full_states_total", "counter", "Full states sent to browsers", stats.full_states.load());
  one("isostream_dashboard_overflows_total", "counter", "Browser queues replaced by a full state", stats.overflows.load());
  one("isostream_dashboard_messages_total", "counter", "WebSocket messages written", stats.messages.load());
  return t;
}

// Plain HTTP: the page, its scripts, /healthz, /metrics, and a refused upgrade to /ws.
void WebServer::Impl::route(const http::Request& req, http::Response& res) {
  std::string_view target(req.target().data(), req.target().size());
  target = target.substr(0, target.find('?'));
  auto send = [&](bhttp::status status, std::string body, const char* type) {
    res.result(status);
    res.set(bhttp::field::server, "isostream-dashboard");
    res.set(bhttp::field::content_type, type);
    res.set(bhttp::field::cache_control, "no-cache");
    if (status == bhttp::status::method_not_allowed) res.set(bhttp::field::allow, "GET, HEAD");
    res.body() = std::move(body);
  };
  const bool upgrade_asked = target == "/ws" && ws::is_upgrade(req);
  if (auto why = refusal(req, upgrade_asked, true)) return send(bhttp::status::forbidden, *why + "\n", "text/plain");
  if (upgrade_asked) {
    ++stats.browsers_refused;  // upgrade() had no room for it
    return send(bhttp::status::service_unavailable, "too many browsers connected\n", "text/plain");
  }
  if (req.method() != bhttp::verb::get && req.method() != bhttp::verb::head)
    return send(bhttp::status::method_not_allowed, "only GET and HEAD\n", "text/plain");
  if (target == "/" || target == "/index.html")
    return send(bhttp::status::ok, std::string(*web_asset("index.html")), "text/html; charset=utf-8");
  if (target == "/dashboard.js") return send(bhttp::status::ok, std::string(*web_asset("dashboard.js")), "text/javascript");
  if (target == "/three/three.min.js") return send(bhttp::status::ok, three_js, "text/javascript");
  if (target == "/three/OrbitControls.js") return send(bhttp::status::ok, orbit_js, "text/javascript");
  if (target == "/healthz") return send(bhttp::status::ok, "ok\n", "text/plain");
  if (target == "/metrics") return send(bhttp::status::ok, metrics_text(), "text/plain; version=0.0.4");
  if (target == "/favicon.ico") return send(bhttp::status::no_content, "", "image/x-icon");
  ++stats.bad_requests;
  send(bhttp::status::not_found, "not found\n", "text/plain");
}

void WebServer::Impl::send_full_state(WsSession& s) {
  s.clear_queue();
  ++stats.full_states;
  s.queue.push_back({text(state_json), false, false});
  for (const auto& [k, p] : cache) s.queue.push_back({p, true, false});
  s.queue.push_back({text(R"({"type":"ready"})"), false, false});
  if (last_status) s.queue.push_back({last_status, false, false});
  if (last_daemon) s.queue.push_back({last_daemon, false, false});
  s.pump();
}

void WebServer::Impl::broadcast(const Payload& p, bool binary) {
  // Copy the list: an overflowing session may close and unlink meanwhile.
  std::vector<std::shared_ptr<WsSession>> alive;
  for (WsSession* s : browsers) alive.push_back(s->shared_from_this());
  for (auto& s : alive) s->enqueue(p, binary, true);
}

// Reads the daemon's /metrics once a second and passes a summary to every
// page ({"type":"daemon",...}); an unreachable daemon is reported as such.
void WebServer::Impl::scrape() {
  struct Fetch : std::enable_shared_from_this<Fetch> {
    Impl& impl;
    tcp::resolver resolver;
    beast::tcp_stream stream;
    beast::flat_buffer buffer;
    bhttp::request<bhttp::empty_body> req;
    bhttp::response_parser<bhttp::string_body> res;
    std::string host, port;
    Fetch(Impl& i) : impl(i), resolver(i.server->context()), stream(i.server->context()) { res.body_limit(16u << 20); }
    void fail(const std::string& why) {
      nlohmann::json j{{"type", "daemon"}, {"reachable", false}, {"error", why}};
      impl.last_daemon = text(j.dump());
      impl.broadcast(impl.last_daemon, false);
    }
    void run(const std::string& target) {
      req = {bhttp::verb::get, target, 11};
      req.set(bhttp::field::host, host);
      stream.expires_after(std::chrono::milliseconds(900));
      resolver.async_resolve(host, port, [self = shared_from_this()](beast::error_code ec, tcp::resolver::results_type r) {
        if (ec) return self->fail("cannot resolve: " + ec.message());
        self->stream.async_connect(r, [self](beast::error_code ec, const tcp::endpoint&) {
          if (ec) return self->fail("cannot connect: " + ec.message());
          bhttp::async_write(self->stream, self->req, [self](beast::error_code ec, std::size_t) {
            if (ec) return self->fail(ec.message());
            bhttp::async_read(self->stream, self->buffer, self->res, [self](beast::error_code ec, std::size_t) {
              if (ec) return self->fail(ec.message());
              if (self->res.get().result() != bhttp::status::ok) return self->fail("HTTP " + std::to_string(self->res.get().result_int()));
              const prom::Sample now = prom::parse(self->res.get().body(), Clock::now());
              nlohmann::json j = prom::summary(now, self->impl.previous_scrape);
              j["type"] = "daemon";
              j["reachable"] = true;
              self->impl.previous_scrape = now;
              self->impl.last_daemon = text(j.dump());
              self->impl.broadcast(self->impl.last_daemon, false);
            });
          });
        });
      });
    }
  };
  auto f = std::make_shared<Fetch>(*this);
  f->host = metrics_host;
  f->port = metrics_port;
  f->run(metrics_target);
  scrape_timer->expires_after(std::chrono::seconds(1));
  scrape_timer->async_wait([this](beast::error_code e) {
    if (!e) scrape();
  });
}

WebServer::WebServer(WebOptions options) : impl_(std::make_unique<Impl>(std::move(options))) {
  Impl& im = *impl_;
  try {
    check_allow_origins(im.opt.allow_origins);
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error(e.what());
  }
  im.callers.allow_origins = im.opt.allow_origins;
  im.callers.allow_hosts = im.opt.allow_hosts;
  if (const auto hp = http::split_host_port(im.opt.address)) im.callers.bind_host = hp->host;
  im.three_js = read_file(im.opt.three_dir + "/three.min.js");
  im.orbit_js = read_file(im.opt.three_dir + "/examples/js/controls/OrbitControls.js");
  if (im.three_js.empty() || im.orbit_js.empty())
    throw std::runtime_error("--three-dir '" + im.opt.three_dir +
                             "': three.min.js and examples/js/controls/OrbitControls.js not found there "
                             "(install Debian's libjs-three: deploy/install-deps.sh)");
  if (!im.opt.daemon_metrics_url.empty()) {
    const std::string& u = im.opt.daemon_metrics_url;
    const std::string rest = u.rfind("http://", 0) == 0 ? u.substr(7) : "";
    const auto slash = rest.find('/');
    const auto hp = http::split_host_port(rest.substr(0, slash));
    if (!hp || hp->port == 0) throw std::runtime_error("--daemon-metrics '" + u + "': not http://HOST:PORT/PATH");
    im.metrics_host = hp->host;
    im.metrics_port = std::to_string(hp->port);
    im.metrics_target = slash == std::string::npos ? "/metrics" : rest.substr(slash);
  }
  // A page and its scripts are a few requests; a browser keeps its
  // connections, and slow or idle ones are evicted for newcomers.
  http::Limits limits;
  limits.max_connections = im.opt.max_http_connections;
  limits.request_ms = 10000;
  limits.write_ms = 10000;
  limits.max_requests = 1000;
  limits.header_bytes = 16384;
  limits.body_bytes = 4096;
  im.server = std::make_unique<http::Server>(
      "--http", im.opt.address, limits, [&im](const http::Request& req, http::Response& res) { im.route(req, res); },
      [&im](http::Request& req, tcp::socket& socket) { return im.upgrade(req, socket); }, &im.http_counters);
  if (!im.opt.daemon_metrics_url.empty()) {
    im.scrape_timer.emplace(im.server->context());
    asio::post(im.server->context(), [&im] { im.scrape(); });
  }
}

WebServer::~WebServer() {
  // The loop first: nothing runs on it while the timer and the sessions go.
  impl_->server->stop();
  impl_->scrape_timer.reset();
}

int WebServer::port() const { return impl_->server->port(); }
const WebStats& WebServer::stats() const { return impl_->stats; }

void WebServer::full_state(std::string state_json, std::vector<BrickPayload> bricks) {
  asio::post(impl_->server->context(), [im = impl_.get(), state = std::move(state_json), bricks = std::move(bricks)]() mutable {
    im->state_json = std::move(state);
    im->cache.clear();
    for (auto& b : bricks)
      if (!b.removed) im->cache[b.key] = std::move(b.payload);
    std::vector<std::shared_ptr<Impl::WsSession>> alive;
    for (auto* s : im->browsers) alive.push_back(s->shared_from_this());
    for (auto& s : alive) im->send_full_state(*s);
  });
}

void WebServer::deltas(std::vector<BrickPayload> bricks) {
  asio::post(impl_->server->context(), [im = impl_.get(), bricks = std::move(bricks)]() mutable {
    for (auto& b : bricks) {
      if (b.removed) im->cache.erase(b.key);
      else im->cache[b.key] = b.payload;
      im->broadcast(b.payload, true);
    }
  });
}

void WebServer::status(std::string json) {
  asio::post(impl_->server->context(), [im = impl_.get(), p = text(std::move(json))] {
    im->last_status = p;
    im->broadcast(p, false);
  });
}

std::optional<ControlAsk> WebServer::take_control() {
  std::lock_guard<std::mutex> lock(impl_->mailbox_mutex);
  std::optional<ControlAsk> out;
  out.swap(impl_->mailbox);
  return out;
}

void WebServer::reply(std::uint64_t session, std::string json) {
  asio::post(impl_->server->context(), [im = impl_.get(), session, p = text(std::move(json))] {
    for (auto* s : im->browsers)
      if (s->id == session) return s->enqueue(p, false, true);
  });
}

}  // namespace isostream::dashboard
