// shard_transport.cpp: frames from JetStream, everything else over ZeroMQ
// (shard_transport.hpp).
#include "isostream/cluster/shard_transport.hpp"

#include <sys/eventfd.h>
#include <unistd.h>

#include "isostream/cluster/cluster_client.hpp"
#include "isostream/cluster/piece_wire.hpp"
#include "isostream/proto/codec.hpp"
#include "isostream/proto/transport.hpp"
#include "isostream/server/key_ring.hpp"

namespace isostream::cluster {

using Clock = std::chrono::steady_clock;

ShardTransport::ShardTransport(zmq::context_t& ctx, const server::DaemonConfig& cfg,
                               std::shared_ptr<spdlog::logger> log, server::Metrics& metrics,
                               ShardTransportOptions options, Lease lease)
    : zmq_(ctx, cfg, log, metrics), cfg_(cfg), log_(std::move(log)), metrics_(metrics), opt_(std::move(options)),
      lease_(std::move(lease)), owner_(lease_.owner()) {
  event_fd_ = eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (event_fd_ < 0) throw std::runtime_error("eventfd failed");
  zmq_.also_wait_for(event_fd_);
  taken_seq_ = committed_seq_ = opt_.applied_seq;
  metrics_.bus.shard = opt_.shard;
  metrics_.bus.applied_seq = opt_.applied_seq;
}

ShardTransport::~ShardTransport() {
  close();
  if (event_fd_ >= 0) ::close(event_fd_);
}

void ShardTransport::open() {
  zmq_.open();
  conn_.emplace(bus::Connection::open(opt_.bus));
  leases_.emplace(bus::Bucket::open_or_create(*conn_, {opt_.names.lease_bucket(), 1, 1}));
  ads_.emplace(bus::Bucket::open_or_create(*conn_, {opt_.names.shard_bucket(), 1, 1}));
  metrics_.bus.connected = true;
  // A fresh consumer at the first sequence the state lacks: whatever a
  // previous owner had fetched or acknowledged does not matter here.
  const std::string stream = opt_.names.stream(opt_.shard), durable = opt_.names.durable(opt_.shard);
  conn_->delete_consumer(stream, durable);
  const auto st = conn_->stream_state(stream);
  catch_up_seq_ = st.last_seq;
  if (st.messages > 0 && st.first_seq > opt_.applied_seq + 1)
    log_->error("stream {} starts at sequence {}: the frames after {} that its size limit dropped are missing from "
                "this shard (raise `cluster init --stream-max-bytes`, or keep a state directory)",
                stream, st.first_seq, opt_.applied_seq);
  log_->info("shard {} takes stream {} from sequence {}", opt_.shard, stream, opt_.applied_seq + 1);
  running_ = true;
  fetcher_ = std::thread([this] { fetch_loop(); });
  renewer_ = std::thread([this] { renew_loop(); });
}

void ShardTransport::advertise_if_due() {
  // Not before the shard has caught up with its stream as it stood at
  // open(): a subscriber would otherwise see a rebuilt shard replay.
  if (!ads_ || last_epoch_ == advertised_epoch_ || committed_seq_.load() < catch_up_seq_) return;
  if (!caught_up_logged_) {
    log_->info("shard {} caught up with its stream at sequence {}: advertising", opt_.shard, committed_seq_.load());
    caught_up_logged_ = true;
  }
  advertised_epoch_ = last_epoch_;
  advertise();
}

void ShardTransport::advertise() {
  // How subscribers reach this shard's Clone sockets: the bound endpoints
  // with the wildcard host replaced by the advertised one.
  auto reachable = [&](std::string ep) {
    const auto any = ep.find("://0.0.0.0");
    if (any != std::string::npos) ep.replace(any + 3, 7, opt_.advertise_host);
    const auto star = ep.find("://*");
    if (star != std::string::npos) ep.replace(star + 3, 1, opt_.advertise_host);
    return ep;
  };
  ShardAd ad;
  ad.shard = opt_.shard;
  ad.owner = owner_;
  ad.publish = reachable(zmq_.bound_publish());
  ad.snapshot = reachable(zmq_.bound_snapshot());
  ad.epoch = advertised_epoch_;
  ad.since_unix_ms = std::chrono::duration_cast<std::chrono::milliseconds>(
                         std::chrono::system_clock::now().time_since_epoch()).count();
  try {
    ads_->put(opt_.names.lease_key(opt_.shard), encode_ad(ad));
  } catch (const bus::BusError& e) {
    log_->warn("advertising shard {}: {}", opt_.shard, e.what());
    advertised_epoch_ = 0;  // try again with the next publish
  }
}

void ShardTransport::renew_loop() {
  // Its own connection and requests bounded by a third of the lease, so a
  // stream or consumer leader election (which stalls the fetcher's calls)
  // cannot make the lease lapse.
  bus::BusOptions o = opt_.bus;
  o.timeout = std::chrono::milliseconds(std::max(100, opt_.lease_ms / 3));
  o.name += "-lease";
  std::optional<bus::Connection> conn;
  std::optional<bus::Bucket> leases;
  const auto period = std::chrono::milliseconds(std::max(50, opt_.lease_ms / 3));
  while (running_) {
    const auto next = Clock::now() + period;
    try {
      if (!conn) conn.emplace(bus::Connection::open(o));
      if (!leases) leases.emplace(bus::Bucket::open_or_create(*conn, {opt_.names.lease_bucket(), 1, 1}));
      const auto sent = Clock::now();
      const auto held_until = [&] {
        held_until_ns_ = (sent + std::chrono::milliseconds(opt_.lease_ms * 9 / 10)).time_since_epoch().count();
      };
      if (lease_.renew(*leases)) {
        held_until();
        ++metrics_.bus.lease_renewals;
      } else if (auto again = Lease::try_take(*leases, opt_.names.lease_key(opt_.shard), lease_.owner())) {
        // It lapsed (renewals failed for a lease time) and nobody took it:
        // ours again, with the state we kept.
        lease_ = *again;
        held_until();
        log_->warn("lease {} lapsed and was taken again by its owner", opt_.names.lease_key(opt_.shard));
      } else {
        held_until_ns_ = 0;
        std::lock_guard lock(mutex_);
        failure_ = "lease " + opt_.names.lease_key(opt_.shard) + " lost to another owner";
        return;
      }
    } catch (const bus::BusError& e) {
      log_->warn("lease {} not renewed: {}", opt_.names.lease_key(opt_.shard), e.what());
    }
    while (running_ && Clock::now() < next) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

void ShardTransport::fetch_loop() {
  // The connection and the consumer are made once and kept: libnats
  // reconnects by itself, and the messages in the queue belong to them.
  // Its requests time out within 2 s, so a stop never waits long for it.
  // They are members, not locals: the messages taken from them are
  // acknowledged by the loop until close(), after this thread has ended.
  bus::BusOptions bo = opt_.bus;
  bo.timeout = std::min(bo.timeout, std::chrono::milliseconds(2000));
  std::optional<bus::Connection>& conn = fetch_conn_;
  std::optional<bus::PullConsumer>& consumer = consumer_;
  auto next_state = Clock::now();
  auto next_config = Clock::now();
  std::optional<bus::Bucket> config_bucket;
  std::uint64_t control_epoch = opt_.control_epoch;
  auto backoff = std::chrono::milliseconds(100);
  while (running_) {
    try {
      if (!conn) conn.emplace(bus::Connection::open(bo));
      if (!consumer)
        consumer.emplace(*conn, opt_.names.stream(opt_.shard), opt_.names.frames_filter(opt_.shard),
                         opt_.names.durable(opt_.shard), std::chrono::milliseconds(30000),
                         int(opt_.max_queue_messages), taken_seq_.load() + 1);
      metrics_.bus.connected = conn->connected();
      if (Clock::now() >= next_config) {
        next_config = Clock::now() + std::chrono::milliseconds(250);
        if (!config_bucket) config_bucket = bus::Bucket::open(*conn, opt_.names.config_bucket());
        if (config_bucket)
          if (auto e = config_bucket->get("config")) {
            const ClusterConfig c = decode_config(e->value);
            if (c.control_epoch > control_epoch) {
              control_epoch = c.control_epoch;
              proto::Control ctl;
              ctl.isovalue = c.iso;
              ctl.estimator = c.estimator;
              ctl.epoch = c.control_epoch;
              {
                std::lock_guard lock(mutex_);
                if (controls_.size() < 16) controls_.push_back(proto::encode_control(ctl));
              }
              const std::uint64_t one = 1;
              (void)!::write(event_fd_, &one, sizeof one);
            }
          }
      }
      if (Clock::now() >= next_state) {
        metrics_.bus.stream_last_seq = conn->stream_state(opt_.names.stream(opt_.shard)).last_seq;
        next_state = Clock::now() + std::chrono::seconds(1);
      }
      std::size_t count, bytes;
      {
        std::lock_guard lock(mutex_);
        count = queue_.size();
        bytes = queued_bytes_;
      }
      // Room for a whole batch, or wait (the loop is behind: backpressure).
      // Always the same batch: libnats 3.4.1 overran its message array
      // (AddressSanitizer, heap-buffer-overflow in PullConsumer::fetch) when
      // pull requests of different sizes followed each other under load.
      if (count + std::size_t(opt_.fetch_batch) > opt_.max_queue_messages || bytes >= opt_.max_queue_bytes) {
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
        continue;
      }
      // Only while the lease is surely ours for the whole pull (see the
      // header: a daemon woken after its lease lapsed must not pull).
      const auto pull_wait = std::chrono::milliseconds(std::min(200, opt_.lease_ms / 3));
      if (!lease_held(pull_wait)) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
        continue;
      }
      auto got = consumer->fetch(opt_.fetch_batch, pull_wait);
      backoff = std::chrono::milliseconds(100);
      if (got.empty()) continue;
      std::size_t added = 0;
      {
        std::lock_guard lock(mutex_);
        for (auto& m : got) {
          if (m.stream_seq() <= taken_seq_.load()) {
            // Delivered again (an ack lost or late): applied already.
            ++metrics_.bus.redeliveries;
            if (m.stream_seq() <= committed_seq_.load()) m.ack();
            continue;
          }
          taken_seq_ = m.stream_seq();
          queued_bytes_ += m.data().size();
          queue_.push_back(std::move(m));
          ++added;
        }
        metrics_.bus.queue_bytes = queued_bytes_;
      }
      if (added) {
        const std::uint64_t one = 1;
        (void)!::write(event_fd_, &one, sizeof one);
      }
    } catch (const bus::BusError& e) {
      ++metrics_.bus.fetch_errors;
      metrics_.bus.connected = conn && conn->connected();
      log_->warn("bus: {}; retrying in {} ms", e.what(), backoff.count());
      for (const auto until = Clock::now() + backoff; running_ && Clock::now() < until;)
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      backoff = std::min(backoff * 2, std::chrono::milliseconds(5000));
    }
  }
}

server::WaitResult ShardTransport::wait(std::chrono::milliseconds timeout, bool frames, int stop_fd, int reload_fd) {
  bool ready;
  {
    std::lock_guard lock(mutex_);
    ready = (frames && !queue_.empty()) || !controls_.empty();
  }
  // The eventfd is polled only while frames are wanted; a Control waiting
  // is caught by the next wait at most 250 ms later (the config poll).
  const auto r = zmq_.wait(ready ? std::chrono::milliseconds(0) : std::min(timeout, std::chrono::milliseconds(250)),
                           frames, stop_fd, reload_fd);
  std::uint64_t drain;
  while (::read(event_fd_, &drain, sizeof drain) > 0) {
  }
  return r;
}

std::size_t ShardTransport::take_frames(std::size_t budget, Clock::time_point until, const OnMessage& on) {
  std::size_t n = 0;
  while (n < budget && Clock::now() < until) {
    std::optional<bus::Message> m;
    {
      std::lock_guard lock(mutex_);
      if (queue_.empty()) break;
      m.emplace(std::move(queue_.front()));
      queue_.pop_front();
      queued_bytes_ -= m->data().size();
      metrics_.bus.queue_bytes = queued_bytes_;
    }
    std::array<std::string_view, 3> parts;
    server::InboundMessage in;
    in.bus_seq = m->stream_seq();
    in.roles = server::kGateway;  // the bus's permissions admitted the publisher as a gateway
    if (unpack_parts(m->data(), parts)) {
      in.parts.assign(parts.begin(), parts.end());
      in.parts_seen = 3;
    } else {
      in.parts = {m->data()};  // malformed: the decoder names it (wrong part count)
      in.parts_seen = 1;
    }
    on(in);
    awaiting_commit_.push_back(std::move(*m));
    ++n;
  }
  return n;
}

bool ShardTransport::lease_held(std::chrono::milliseconds ahead) const {
  return (Clock::now() + ahead).time_since_epoch().count() < held_until_ns_.load();
}

void ShardTransport::committed(std::uint64_t bus_seq) {
  committed_seq_ = std::max(committed_seq_.load(), bus_seq);
  metrics_.bus.applied_seq = committed_seq_.load();
  // Past the lease, the consumer may be a successor's: its messages are not
  // this daemon's to acknowledge (the renewer is about to fail the loop).
  if (!lease_held()) return;
  while (!awaiting_commit_.empty() && awaiting_commit_.front().stream_seq() <= bus_seq) {
    try {
      awaiting_commit_.front().ack();
    } catch (const bus::BusError& e) {
      // Not acknowledged: it comes again after the ack wait, and is skipped.
      log_->warn("ack of stream sequence {}: {}", awaiting_commit_.front().stream_seq(), e.what());
    }
    awaiting_commit_.pop_front();
  }
  advertise_if_due();
}

std::size_t ShardTransport::take_requests(std::size_t budget, const OnMessage& on) {
  std::size_t n = 0;
  while (n < budget) {
    std::string payload;
    {
      std::lock_guard lock(mutex_);
      if (controls_.empty()) break;
      payload = std::move(controls_.front());
      controls_.pop_front();
    }
    const std::string header = proto::encode_header(proto::make_header(proto::Kind::Control, 0, 0));
    server::InboundMessage in;
    in.parts = {proto::kControlTopic, header, payload};
    in.parts_seen = 3;
    in.roles = server::kOperator;  // only an operator's credentials may write the config
    log_->info("control from the cluster config: epoch {}", proto::decode_control(payload).epoch.value_or(0));
    on(in);
    ++n;
  }
  return n + zmq_.take_requests(budget - n, on);
}
void ShardTransport::publish(std::string_view topic, const proto::Header& h, std::string_view payload) {
  zmq_.publish(topic, h, payload);
  // A new epoch (start, Control, takeover) is advertised, for `cluster
  // status` and for subscribers waiting for every shard to switch.
  last_epoch_ = h.epoch;
  advertise_if_due();
}
void ShardTransport::acknowledge(const proto::Ack&, const proto::Header&) {
  // Gateways on the bus learn of delivery from JetStream's acks.
}
server::ReplyResult ShardTransport::reply(const std::string& peer, std::string_view topic, std::string_view header,
                                          std::string_view payload) {
  if (peer.empty()) return server::ReplyResult::Sent;  // a Control from the config: nobody waits for the reply
  return zmq_.reply(peer, topic, header, payload);
}
void ShardTransport::close_frames() {
  running_ = false;
  if (fetcher_.joinable()) fetcher_.join();
  if (renewer_.joinable()) renewer_.join();
}
void ShardTransport::close() {
  close_frames();
  // Released only while the bus is there: a release would otherwise wait
  // out the request timeout at every stop, and the lease lapses anyway.
  if (leases_ && conn_ && conn_->connected()) {
    try {
      lease_.release(*leases_);  // a standby need not wait for it to lapse
      log_->info("lease {} released", opt_.names.lease_key(opt_.shard));
    } catch (const bus::BusError& e) {
      log_->warn("lease release: {}", e.what());
    }
  }
  // Every message before its subscription and connection.
  {
    std::lock_guard lock(mutex_);
    queue_.clear();
    queued_bytes_ = 0;
  }
  awaiting_commit_.clear();
  consumer_.reset();
  fetch_conn_.reset();
  ads_.reset();
  leases_.reset();
  conn_.reset();
  zmq_.close();
}
void ShardTransport::reload_access() { zmq_.reload_access(); }
std::string ShardTransport::failure() const {
  if (std::string z = zmq_.failure(); !z.empty()) return z;
  std::lock_guard lock(mutex_);
  return failure_;
}

}  // namespace isostream::cluster
