// shard_transport.hpp: a cluster shard's DaemonTransport. Frames come from
// the shard's JetStream stream through a durable pull consumer; deltas,
// heartbeats, snapshots and Control travel over the single daemon's ZeroMQ
// sockets (ZeroMqTransport, inside), whose endpoints the shard advertises
// in the "<array>-shards" bucket for subscribers to find.
//
// Threads: a fetcher thread pulls messages into a queue bounded in count
// and bytes and wakes the loop through an eventfd; a renewer thread, on its
// own connection, renews the shard's lease every lease_ms / 3 (and takes it
// again if it lapsed with nobody taking it). The loop takes frames from the queue, and after
// each commit (committed()) acknowledges every message it took: a message
// is acknowledged only once its samples are durable in the state store.
//
// Control: `isostream control --bus` writes the new settings and a new
// cluster-wide epoch into the config; the fetcher reads the config every
// 250 ms and hands a newer one to the loop as a Control request (from no
// peer: the reply goes nowhere), so every shard switches to the same epoch.
//
// Applied once: at open() the consumer is created afresh at the first
// sequence after the one the state store holds (or the checkpoint the shard
// was rebuilt from), and a redelivered message at or below the last
// sequence taken is acknowledged and skipped.
//
// Fenced by the lease: the fetcher pulls, and the loop acknowledges, only
// while the last successful renewal (timed from when its request was sent)
// is younger than nine tenths of the lease. A daemon frozen past its lease
// (SIGSTOP, a paused VM, a swap storm) wakes unable to pull from the
// consumer its successor recreated under the same name, and steps down at
// its next renewal instead of taking frames the successor would miss.
#pragma once
#include <atomic>
#include <deque>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include "isostream/bus/bus.hpp"
#include "isostream/bus/kv.hpp"
#include "isostream/cluster/cluster_config.hpp"
#include "isostream/cluster/lease.hpp"
#include "isostream/server/zmq_transport.hpp"

namespace isostream::cluster {

struct ShardTransportOptions {
  bus::BusOptions bus;
  Names names;
  int shard = 0;
  std::uint64_t applied_seq = 0;     // the last stream sequence the state holds
  std::uint64_t control_epoch = 0;   // the config's control epoch the surface was built with
  int lease_ms = 3000;
  std::string advertise_host = "127.0.0.1";  // how subscribers reach this machine
  std::size_t max_queue_messages = 4096;
  std::size_t max_queue_bytes = 256u << 20;
  int fetch_batch = 256;
};

class ShardTransport final : public server::DaemonTransport {
 public:
  // `lease` is held already (the shard was chosen before the surface was
  // built). Connects its own bus connection for the fetcher.
  ShardTransport(zmq::context_t& ctx, const server::DaemonConfig& cfg, std::shared_ptr<spdlog::logger> log,
                 server::Metrics& metrics, ShardTransportOptions options, Lease lease);
  ~ShardTransport() override;

  void open() override;
  server::WaitResult wait(std::chrono::milliseconds timeout, bool frames, int stop_fd, int reload_fd) override;
  std::size_t take_frames(std::size_t budget, std::chrono::steady_clock::time_point until,
                          const OnMessage& on) override;
  std::size_t take_requests(std::size_t budget, const OnMessage& on) override;
  void publish(std::string_view topic, const proto::Header& h, std::string_view payload) override;
  void acknowledge(const proto::Ack& a, const proto::Header& h) override;
  server::ReplyResult reply(const std::string& peer, std::string_view topic, std::string_view header,
                            std::string_view payload) override;
  void committed(std::uint64_t bus_seq) override;
  void close_frames() override;
  void close() override;
  void reload_access() override;
  std::string failure() const override;

 private:
  void fetch_loop();
  void renew_loop();
  void advertise();
  void advertise_if_due();  // a new epoch, once caught up

  server::ZeroMqTransport zmq_;
  server::DaemonConfig cfg_;
  std::shared_ptr<spdlog::logger> log_;
  server::Metrics& metrics_;
  ShardTransportOptions opt_;
  std::optional<bus::Connection> conn_;
  // The fetcher's; they outlive it, until close(), because the messages
  // taken from them are acknowledged after it stops.
  std::optional<bus::Connection> fetch_conn_;
  std::optional<bus::PullConsumer> consumer_;
  std::optional<bus::Bucket> leases_, ads_;
  Lease lease_;             // the renewer thread's (and close()'s once it is joined)
  const std::string owner_;
  int event_fd_ = -1;
  std::uint64_t advertised_epoch_ = 0, last_epoch_ = 0;
  std::uint64_t catch_up_seq_ = 0;  // the stream's last sequence at open(): advertise after it
  bool caught_up_logged_ = false;

  mutable std::mutex mutex_;          // guards queue_, queued_bytes_, failure_
  std::deque<bus::Message> queue_;    // fetched, not yet taken by the loop
  std::deque<std::string> controls_;  // encoded Controls read from the config, not yet taken
  std::size_t queued_bytes_ = 0;
  std::string failure_;
  std::atomic<std::uint64_t> taken_seq_{0};      // last sequence handed to the loop
  std::atomic<std::uint64_t> committed_seq_{0};  // last sequence committed
  std::deque<bus::Message> awaiting_commit_;     // loop thread only
  std::atomic<bool> running_{false};
  // Steady-clock nanoseconds until which the lease is surely ours (0: not
  // renewed yet); written by the renewer, read by the fetcher and the loop.
  std::atomic<std::int64_t> held_until_ns_{0};
  bool lease_held(std::chrono::milliseconds ahead = {}) const;
  std::thread fetcher_, renewer_;
};

}  // namespace isostream::cluster
