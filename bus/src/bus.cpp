// bus.cpp: libnats connection, streams, consumers and subscriptions (bus.hpp).
#include "isostream/bus/bus.hpp"

#include <nats/nats.h>

#include "status.hpp"

#include <cstring>
#include <mutex>
#include <utility>

namespace isostream::bus {

namespace {
using detail::check;
using detail::fail;

std::string join(const std::vector<std::string>& v) {
  std::string out;
  for (const auto& s : v) out += (out.empty() ? "" : ",") + s;
  return out;
}
}  // namespace

std::vector<std::string> parse_bus_urls(std::string_view urls) {
  std::vector<std::string> out;
  std::size_t at = 0;
  while (at <= urls.size()) {
    const std::size_t comma = std::min(urls.find(',', at), urls.size());
    std::string u(urls.substr(at, comma - at));
    while (!u.empty() && u.front() == ' ') u.erase(u.begin());
    while (!u.empty() && u.back() == ' ') u.pop_back();
    if (u.empty()) throw std::invalid_argument("--bus: an empty entry in '" + std::string(urls) + "'");
    if (u.rfind("nats://", 0) != 0 && u.rfind("tls://", 0) != 0)
      throw std::invalid_argument("--bus: '" + u + "' is not a nats:// or tls:// URL");
    out.push_back(u);
    at = comma + 1;
  }
  if (out.empty()) throw std::invalid_argument("--bus needs at least one nats:// URL");
  return out;
}

std::string Connection::last_async_error() const {
  const char* text = nullptr;
  if (!nc_ || natsConnection_GetLastError(nc_, &text) == NATS_OK || !text) return {};
  return text;
}

Connection Connection::open(const BusOptions& o) {
  if (o.urls.empty()) throw std::invalid_argument("no bus URLs");
  natsOptions* opts = nullptr;
  check(natsOptions_Create(&opts), "nats options");
  std::unique_ptr<natsOptions, void (*)(natsOptions*)> guard(opts, natsOptions_Destroy);
  std::vector<const char*> servers;
  for (const auto& u : o.urls) servers.push_back(u.c_str());
  check(natsOptions_SetServers(opts, servers.data(), int(servers.size())), "bus URLs");
  check(natsOptions_SetName(opts, o.name.c_str()), "client name");
  check(natsOptions_SetTimeout(opts, o.timeout.count()), "timeout");
  if (!o.user.empty()) check(natsOptions_SetUserInfo(opts, o.user.c_str(), o.password.c_str()), "user");
  if (!o.tls_ca.empty()) check(natsOptions_LoadCATrustedCertificates(opts, o.tls_ca.c_str()), "TLS CA " + o.tls_ca);
  if (o.reconnect_forever) {
    check(natsOptions_SetMaxReconnect(opts, -1), "reconnect");
    check(natsOptions_SetReconnectWait(opts, 250), "reconnect wait");
    check(natsOptions_SetReconnectBufSize(opts, 8 << 20), "reconnect buffer");
  }
  Connection c;
  c.timeout_ = o.timeout;
  if (const natsStatus s = natsConnection_Connect(&c.nc_, opts); s != NATS_OK)
    fail("no NATS server reachable at " + join(o.urls), s);
  jsOptions jo;
  check(jsOptions_Init(&jo), "jetstream options");
  jo.Wait = o.timeout.count();
  jo.PublishAsync.MaxPending = 4096;
  check(natsConnection_JetStream(&c.js_, c.nc_, &jo), "jetstream context");
  return c;
}

Connection::Connection(Connection&& o) noexcept
    : nc_(std::exchange(o.nc_, nullptr)), js_(std::exchange(o.js_, nullptr)), timeout_(o.timeout_) {}
Connection& Connection::operator=(Connection&& o) noexcept {
  std::swap(nc_, o.nc_);
  std::swap(js_, o.js_);
  timeout_ = o.timeout_;
  return *this;
}
Connection::~Connection() {
  if (js_) jsCtx_Destroy(js_);
  if (nc_) {
    natsConnection_Close(nc_);
    natsConnection_Destroy(nc_);
  }
}

bool Connection::connected() const { return nc_ && natsConnection_Status(nc_) == NATS_CONN_STATUS_CONNECTED; }

std::string Connection::server() const {
  char buf[256] = {0};
  if (!nc_ || natsConnection_GetConnectedUrl(nc_, buf, sizeof buf) != NATS_OK) return {};
  return buf;
}

void Connection::ensure_stream(const StreamConfig& config) {
  jsStreamConfig sc;
  check(jsStreamConfig_Init(&sc), "stream config");
  std::vector<const char*> subjects;
  for (const auto& s : config.subjects) subjects.push_back(s.c_str());
  sc.Name = config.name.c_str();
  sc.Subjects = subjects.data();
  sc.SubjectsLen = int(subjects.size());
  sc.Storage = config.memory ? js_MemoryStorage : js_FileStorage;
  sc.Replicas = config.replicas;
  sc.MaxBytes = config.max_bytes;
  sc.Duplicates = std::chrono::duration_cast<std::chrono::nanoseconds>(config.duplicate_window).count();
  jsStreamInfo* si = nullptr;
  jsErrCode err = jsErrCode(0);
  natsStatus s = js_AddStream(&si, js_, &sc, nullptr, &err);
  if (s != NATS_OK && err == JSStreamNameExistErr) s = js_UpdateStream(&si, js_, &sc, nullptr, &err);
  if (si) jsStreamInfo_Destroy(si);
  if (s != NATS_OK) fail("stream " + config.name, s);
}

Connection::StreamState Connection::stream_state(const std::string& stream) {
  jsStreamInfo* si = nullptr;
  jsErrCode err = jsErrCode(0);
  check(js_GetStreamInfo(&si, js_, stream.c_str(), nullptr, &err), "stream " + stream);
  StreamState st{si->State.Msgs, si->State.Bytes, si->State.FirstSeq, si->State.LastSeq};
  jsStreamInfo_Destroy(si);
  return st;
}

std::optional<Connection::ConsumerState> Connection::consumer_state(const std::string& stream,
                                                                    const std::string& durable) {
  jsConsumerInfo* ci = nullptr;
  jsErrCode err = jsErrCode(0);
  const natsStatus s = js_GetConsumerInfo(&ci, js_, stream.c_str(), durable.c_str(), nullptr, &err);
  if (s == NATS_NOT_FOUND || err == JSConsumerNotFoundErr) return std::nullopt;
  if (s != NATS_OK) fail("consumer " + durable + " of " + stream, s);
  ConsumerState st{ci->NumPending, std::uint64_t(ci->NumAckPending), std::uint64_t(ci->NumRedelivered),
                   ci->AckFloor.Stream};
  jsConsumerInfo_Destroy(ci);
  return st;
}

std::optional<Connection::StoredMessage> Connection::last_message(const std::string& stream, const std::string& subject) {
  natsMsg* m = nullptr;
  jsErrCode err = jsErrCode(0);
  const natsStatus s = js_GetLastMsg(&m, js_, stream.c_str(), subject.c_str(), nullptr, &err);
  if (s == NATS_NOT_FOUND || err == JSNoMessageFoundErr) return std::nullopt;
  if (s != NATS_OK) fail("last message of " + subject + " in " + stream, s);
  StoredMessage out{std::string(natsMsg_GetData(m), std::size_t(natsMsg_GetDataLength(m))), {}};
  const char* id = nullptr;
  if (natsMsgHeader_Get(m, "Nats-Msg-Id", &id) == NATS_OK && id) out.msg_id = id;
  natsMsg_Destroy(m);
  return out;
}

void Connection::delete_consumer(const std::string& stream, const std::string& durable) {
  jsErrCode err = jsErrCode(0);
  const natsStatus s = js_DeleteConsumer(js_, stream.c_str(), durable.c_str(), nullptr, &err);
  if (s == NATS_OK || s == NATS_NOT_FOUND || err == JSConsumerNotFoundErr) return;
  fail("delete consumer " + durable + " of " + stream, s);
}

Message::Message(natsMsg* m) : m_(m) {
  jsMsgMetaData* meta = nullptr;
  if (m_ && natsMsg_GetMetaData(&meta, m_) == NATS_OK && meta) {
    stream_seq_ = meta->Sequence.Stream;
    deliveries_ = meta->NumDelivered;
    jsMsgMetaData_Destroy(meta);
  }
}
Message::Message(Message&& o) noexcept
    : m_(std::exchange(o.m_, nullptr)), stream_seq_(o.stream_seq_), deliveries_(o.deliveries_) {}
Message& Message::operator=(Message&& o) noexcept {
  std::swap(m_, o.m_);
  stream_seq_ = o.stream_seq_;
  deliveries_ = o.deliveries_;
  return *this;
}
Message::~Message() {
  if (m_) natsMsg_Destroy(m_);
}
std::string_view Message::subject() const { return natsMsg_GetSubject(m_); }
std::string_view Message::data() const {
  return {natsMsg_GetData(m_), std::size_t(natsMsg_GetDataLength(m_))};
}
void Message::ack() {
  if (stream_seq_ == 0) return;
  check(natsMsg_Ack(m_, nullptr), "ack");
}

PullConsumer::PullConsumer(Connection& c, const std::string& stream, const std::string& subject,
                           const std::string& durable, std::chrono::milliseconds ack_wait, int max_ack_pending,
                           std::uint64_t start_seq) {
  jsSubOptions so;
  check(jsSubOptions_Init(&so), "subscribe options");
  so.Stream = stream.c_str();
  so.Config.AckPolicy = js_AckExplicit;
  so.Config.AckWait = std::chrono::duration_cast<std::chrono::nanoseconds>(ack_wait).count();
  so.Config.MaxAckPending = max_ack_pending;
  if (start_seq > 0) {
    so.Config.DeliverPolicy = js_DeliverByStartSequence;
    so.Config.OptStartSeq = start_seq;
  }
  jsErrCode err = jsErrCode(0);
  check(js_PullSubscribe(&sub_, c.jetstream(), subject.c_str(), durable.c_str(), nullptr, &so, &err),
        "consumer " + durable + " on " + stream);
}
PullConsumer::PullConsumer(PullConsumer&& o) noexcept : sub_(std::exchange(o.sub_, nullptr)) {}
PullConsumer::~PullConsumer() {
  if (sub_) natsSubscription_Destroy(sub_);  // unsubscribe would delete the durable
}

std::vector<Message> PullConsumer::fetch(int batch, std::chrono::milliseconds wait) {
  natsMsgList list{nullptr, 0};
  jsErrCode err = jsErrCode(0);
  const natsStatus s = natsSubscription_Fetch(&list, sub_, batch, wait.count(), &err);
  std::vector<Message> out;
  // A timeout may come with the messages that arrived before it.
  if (s == NATS_TIMEOUT && list.Count == 0) {
    natsMsgList_Destroy(&list);
    return out;
  }
  if (s != NATS_OK && s != NATS_TIMEOUT) {
    natsMsgList_Destroy(&list);
    fail("fetch", s);
  }
  out.reserve(std::size_t(list.Count));
  for (int i = 0; i < list.Count; ++i) {
    out.emplace_back(list.Msgs[i]);
    list.Msgs[i] = nullptr;  // owned by the Message now
  }
  natsMsgList_Destroy(&list);
  return out;
}

}  // namespace isostream::bus
