// server.cpp: see server.hpp.
//
// The loop's thread owns the acceptor and every session, so nothing here
// needs a lock; other threads only start and stop the loop. Sessions are
// kept in accept order in `sessions`; when the table is full the oldest
// session waiting for the first byte of a request is evicted (else the
// oldest partway through one), which keeps a fresh connection — a health
// probe — served whatever a flood holds open.
#include "isostream/http/server.hpp"

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>

#include <algorithm>
#include <chrono>
#include <list>
#include <stdexcept>
#include <thread>

namespace isostream::http {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace bhttp = beast::http;
using tcp = asio::ip::tcp;
using Clock = std::chrono::steady_clock;

std::optional<HostPort> split_host_port(const std::string& address) {
  const auto colon = address.rfind(':');
  if (colon == std::string::npos) return std::nullopt;
  HostPort hp;
  hp.host = address.substr(0, colon);
  if (hp.host.size() >= 2 && hp.host.front() == '[' && hp.host.back() == ']')
    hp.host = hp.host.substr(1, hp.host.size() - 2);
  const std::string port = address.substr(colon + 1);
  if (port.empty() || port.size() > 5 || !std::all_of(port.begin(), port.end(), [](char c) { return c >= '0' && c <= '9'; }))
    return std::nullopt;
  hp.port = std::stoi(port);
  if (hp.port > 65535) return std::nullopt;
  return hp;
}

struct Server::Impl {
  struct Session;

  Impl(Limits l, Handler h, Upgrade u, Counters* c)
      : limits(l), handler(std::move(h)), upgrade(std::move(u)), counters(c ? *c : own) {}

  Limits limits;
  Handler handler;
  Upgrade upgrade;
  Counters own;
  Counters& counters;
  // Destroyed in reverse order: the io_context (whose pending handlers own
  // the sessions) goes before the session list the sessions unlink from.
  std::list<Session*> sessions;
  asio::io_context ioc{1};
  tcp::acceptor acceptor{ioc};
  asio::steady_timer accept_retry{ioc};
  std::thread thread;
  int port = 0;

  void accept();
  void admit(tcp::socket socket);
  void unlink(Session* s);
};

struct Server::Impl::Session : std::enable_shared_from_this<Session> {
  Session(Impl& owner, tcp::socket socket) : impl(owner), stream(std::move(socket)) {}
  ~Session() { impl.unlink(this); }

  Impl& impl;
  beast::tcp_stream stream;
  beast::flat_buffer buffer{8192};
  std::optional<bhttp::request_parser<bhttp::string_body>> parser;
  Response res;
  std::list<Session*>::iterator pos;
  Clock::time_point admitted = Clock::now();
  bool linked = false;
  int served = 0;

  // Waiting for a request that has not begun: the cheapest one to evict.
  bool idle() const { return parser && !parser->got_some(); }
  // Part of a request read, the rest not come (a slow or stalled sender).
  bool partial() const { return parser && parser->got_some() && !parser->is_done(); }
  std::size_t pending_bytes() {
    beast::error_code ec;
    const std::size_t n = stream.socket().available(ec);
    return ec ? 0 : n;
  }

  void read() {
    parser.emplace();
    parser->header_limit(impl.limits.header_bytes);
    parser->body_limit(impl.limits.body_bytes);
    stream.expires_after(std::chrono::milliseconds(impl.limits.request_ms));
    bhttp::async_read(stream, buffer, *parser, [self = shared_from_this()](beast::error_code ec, std::size_t) {
      if (ec) return self->close();
      self->respond();
    });
  }

  void respond() {
    Request req = parser->release();
    parser.reset();
    if (impl.upgrade) {
      tcp::socket& socket = stream.socket();
      if (impl.upgrade(req, socket)) {
        impl.unlink(this);  // the socket is the upgrade's now
        return;
      }
    }
    res = {};
    res.version(req.version());
    impl.handler(req, res);
    res.keep_alive(req.keep_alive() && ++served < impl.limits.max_requests);
    res.prepare_payload();
    if (req.method() == bhttp::verb::head) {
      // The headers a GET would get (Content-Length included), no body.
      const std::size_t length = res.body().size();
      res.body().clear();
      res.content_length(length);
    }
    stream.expires_after(std::chrono::milliseconds(impl.limits.write_ms));
    bhttp::async_write(stream, res, [self = shared_from_this()](beast::error_code ec, std::size_t) {
      if (ec || !self->res.keep_alive()) return self->close();
      self->read();
    });
  }

  void close() {
    beast::error_code ignored;
    stream.socket().shutdown(tcp::socket::shutdown_both, ignored);
    stream.close();
  }
};

void Server::Impl::unlink(Session* s) {
  if (!s->linked) return;
  sessions.erase(s->pos);
  s->linked = false;
  counters.connections.store(sessions.size());
}

void Server::Impl::admit(tcp::socket socket) {
  if (sessions.size() >= std::size_t(limits.max_connections)) {
    // Sessions younger than the grace are spared: a probe that connected a
    // moment ago may not have written its request yet, and evicting "the
    // oldest that sent nothing" would otherwise pick it over a flood's
    // newer idle connections once the older ones are gone.
    const auto settled = Clock::now() - std::chrono::milliseconds(limits.evict_grace_ms);
    auto past_grace = [&](Session* s) { return s->admitted <= settled; };
    auto victim = std::find_if(sessions.begin(), sessions.end(), [&](Session* s) {
      return past_grace(s) && s->idle() && s->pending_bytes() == 0;
    });
    if (victim == sessions.end())
      victim = std::find_if(sessions.begin(), sessions.end(), [&](Session* s) { return past_grace(s) && s->partial(); });
    // A burst of more than the table within the grace: the oldest of the
    // young ones that sent nothing, else the oldest of all.
    if (victim == sessions.end())
      victim = std::find_if(sessions.begin(), sessions.end(), [](Session* s) { return s->idle() && s->pending_bytes() == 0; });
    if (victim == sessions.end()) victim = sessions.begin();
    Session* v = *victim;
    unlink(v);  // counted out now; it is destroyed once its cancelled operation returns
    v->close();
    counters.evicted.fetch_add(1);
  }
  auto s = std::make_shared<Session>(*this, std::move(socket));
  s->pos = sessions.insert(sessions.end(), s.get());
  s->linked = true;
  counters.connections.store(sessions.size());
  s->read();
}

void Server::Impl::accept() {
  acceptor.async_accept(ioc, [this](beast::error_code ec, tcp::socket socket) {
    if (ec == asio::error::operation_aborted) return;
    if (!ec) {
      admit(std::move(socket));
      return accept();
    }
    // Out of descriptors or a transient network error: back off instead of
    // spinning, then keep accepting.
    accept_retry.expires_after(std::chrono::milliseconds(50));
    accept_retry.async_wait([this](beast::error_code e) {
      if (!e) accept();
    });
  });
}

Server::Server(const std::string& flag, const std::string& address, Limits limits, Handler handler, Upgrade upgrade,
               Counters* counters)
    : impl_(std::make_unique<Impl>(limits, std::move(handler), std::move(upgrade), counters)) {
  const std::string where = flag + " '" + address + "'";
  const auto hp = split_host_port(address);
  if (!hp) throw std::runtime_error(where + ": not HOST:PORT with a port from 0 to 65535");
  if (limits.max_connections < 1) throw std::runtime_error(where + ": at least one connection must be allowed");
  beast::error_code ec;
  tcp::resolver resolver(impl_->ioc);
  const auto found = resolver.resolve(hp->host, std::to_string(hp->port),
                                      tcp::resolver::passive | tcp::resolver::numeric_service, ec);
  if (ec || found.empty()) throw std::runtime_error(where + ": unknown host (" + ec.message() + ")");
  const tcp::endpoint ep = found.begin()->endpoint();
  auto& acc = impl_->acceptor;
  acc.open(ep.protocol(), ec);
  // SO_REUSEADDR only (no SO_REUSEPORT): restarts reuse the port at once,
  // but a second process on the same port is a start-up error.
  if (!ec) acc.set_option(asio::socket_base::reuse_address(true), ec);
  if (!ec) acc.bind(ep, ec);
  if (!ec) acc.listen(asio::socket_base::max_listen_connections, ec);
  if (ec) throw std::runtime_error(where + ": cannot listen (" + ec.message() + "; is another process on this port?)");
  impl_->port = acc.local_endpoint().port();
  impl_->accept();
  impl_->thread = std::thread([impl = impl_.get()] { impl->ioc.run(); });
}

Server::~Server() { stop(); }

void Server::stop() {
  // Stopping the loop abandons every pending operation; destroying the
  // io_context (with the Impl) then destroys their handlers, and with them
  // the sessions and their sockets. No peer can delay this.
  impl_->ioc.stop();
  if (impl_->thread.joinable()) impl_->thread.join();
}

int Server::port() const { return impl_->port; }
const Counters& Server::counters() const { return impl_->counters; }
asio::io_context& Server::context() { return impl_->ioc; }

int get_status(const std::string& url, int timeout_ms, std::string* body) {
  const std::string scheme = "http://";
  if (url.rfind(scheme, 0) != 0) return 0;
  const std::string rest = url.substr(scheme.size());
  const auto slash = rest.find('/');
  const auto hp = split_host_port(rest.substr(0, slash));
  if (!hp || hp->port == 0) return 0;
  const std::string path = slash == std::string::npos ? "/" : rest.substr(slash);

  asio::io_context ioc;
  tcp::resolver resolver(ioc);
  beast::tcp_stream stream(ioc);
  beast::flat_buffer buffer;
  bhttp::request<bhttp::empty_body> req{bhttp::verb::get, path, 11};
  req.set(bhttp::field::host, hp->host);
  req.set(bhttp::field::connection, "close");
  bhttp::response<bhttp::string_body> res;
  int status = 0;
  // One deadline for the whole exchange: each step re-arms the stream's
  // timer with what is left of it.
  const auto deadline = Clock::now() + std::chrono::milliseconds(timeout_ms);
  auto left = [&] { return deadline - Clock::now(); };
  resolver.async_resolve(hp->host, std::to_string(hp->port), [&](beast::error_code ec, tcp::resolver::results_type r) {
    if (ec) return;
    stream.expires_after(left());
    stream.async_connect(r, [&](beast::error_code ec2, const tcp::endpoint&) {
      if (ec2) return;
      stream.expires_after(left());
      bhttp::async_write(stream, req, [&](beast::error_code ec3, std::size_t) {
        if (ec3) return;
        stream.expires_after(left());
        bhttp::async_read(stream, buffer, res, [&](beast::error_code ec4, std::size_t) {
          if (ec4) return;
          status = int(res.result_int());
        });
      });
    });
  });
  ioc.run_for(std::chrono::milliseconds(timeout_ms) + std::chrono::milliseconds(100));
  if (status && body) *body = res.body();
  return status;
}

}  // namespace isostream::http
