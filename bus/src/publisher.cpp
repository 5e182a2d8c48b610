// publisher.cpp: js_PublishMsgAsync with an ack handler (publisher.hpp).
#include "isostream/bus/publisher.hpp"

#include <nats/nats.h>

#include <mutex>
#include <thread>

namespace isostream::bus {

struct AsyncPublisher::State {
  jsCtx* js = nullptr;
  std::mutex mutex;
  Results results;
  int in_flight = 0;
  std::int64_t ack_wait = 5000;
};

namespace {
void on_ack(jsCtx*, natsMsg* msg, jsPubAck* pa, jsPubAckErr* pae, void* closure) {
  auto* st = static_cast<AsyncPublisher::State*>(closure);
  const char* id = nullptr;
  natsMsgHeader_Get(msg, "Nats-Msg-Id", &id);
  std::string key = id ? id : "";
  {
    std::lock_guard lock(st->mutex);
    --st->in_flight;
    if (pa) {
      st->results.acked.push_back(std::move(key));
      st->results.duplicates += pa->Duplicate;
    } else {
      st->results.failed.push_back(std::move(key));
      st->results.errors.push_back(pae && pae->ErrText ? pae->ErrText
                                   : pae                 ? natsStatus_GetText(pae->Err)
                                                         : "no ack");
    }
  }
  natsMsg_Destroy(msg);
}
}  // namespace

AsyncPublisher::AsyncPublisher(Connection& c, int max_pending, std::chrono::milliseconds stall)
    : state_(std::make_unique<State>()) {
  jsOptions jo;
  jsOptions_Init(&jo);
  jo.Wait = c.timeout().count();
  state_->ack_wait = c.timeout().count();
  jo.PublishAsync.MaxPending = max_pending;
  jo.PublishAsync.StallWait = stall.count();
  jo.PublishAsync.AckHandler = on_ack;
  jo.PublishAsync.AckHandlerClosure = state_.get();
  if (const natsStatus s = natsConnection_JetStream(&state_->js, c.native(), &jo); s != NATS_OK)
    throw BusError(std::string("jetstream publisher: ") + natsStatus_GetText(s));
}

AsyncPublisher::AsyncPublisher(AsyncPublisher&& o) noexcept = default;

AsyncPublisher::~AsyncPublisher() {
  if (!state_) return;
  // Answers still due would call into freed state: wait for them (bounded
  // by the publish timeout), then destroy the context.
  if (state_->js) {
    jsPubOptions po;
    jsPubOptions_Init(&po);
    po.MaxWait = 2000;
    js_PublishAsyncComplete(state_->js, &po);
    jsCtx_Destroy(state_->js);
  }
}

void AsyncPublisher::publish(const std::string& subject, std::string_view data, const std::string& msg_id) {
  natsMsg* m = nullptr;
  if (const natsStatus s = natsMsg_Create(&m, subject.c_str(), nullptr, data.data(), int(data.size())); s != NATS_OK)
    throw BusError(std::string("message: ") + natsStatus_GetText(s));
  jsPubOptions po;
  jsPubOptions_Init(&po);
  po.MsgId = msg_id.c_str();
  po.MaxWait = state_->ack_wait;  // an ack lost with its server fails the message, to be resent
  {
    std::lock_guard lock(state_->mutex);
    ++state_->in_flight;
  }
  const natsStatus s = js_PublishMsgAsync(state_->js, &m, &po);
  if (s != NATS_OK) {
    {
      std::lock_guard lock(state_->mutex);
      --state_->in_flight;
    }
    if (m) natsMsg_Destroy(m);  // not taken by the library
    const char* last = nats_GetLastError(nullptr);
    throw BusError("publish " + msg_id + " on " + subject + ": " + natsStatus_GetText(s) +
                   (last && *last ? std::string(" (") + last + ")" : std::string()));
  }
}

AsyncPublisher::Results AsyncPublisher::take_results() {
  std::lock_guard lock(state_->mutex);
  Results out = std::move(state_->results);
  state_->results = {};
  return out;
}

int AsyncPublisher::pending() const {
  std::lock_guard lock(state_->mutex);
  return state_->in_flight;
}

bool AsyncPublisher::drain(std::chrono::milliseconds wait) {
  // Polls rather than js_PublishAsyncComplete, which returns at once while
  // the connection is down.
  const auto until = std::chrono::steady_clock::now() + wait;
  while (pending() > 0) {
    if (std::chrono::steady_clock::now() >= until) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  return true;
}

}  // namespace isostream::bus
