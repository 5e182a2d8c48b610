// bus.hpp: the cluster's message bus, NATS JetStream through its C client
// (libnats). Small and explicit, one call per thing the cluster does:
// connect, make sure a stream exists, publish frames asynchronously with
// de-duplication ids, pull them with explicit acks, and read and write
// key-value buckets (config, leases, shard advertisements).
//
// Every call that talks to the servers returns or throws BusError naming
// the operation and NATS's status text; no call blocks longer than the
// connection's timeout. Handles are move-only RAII wrappers of the C
// objects; a Connection outlives every handle made from it.
#pragma once
#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

// libnats types, forward-declared so callers need not include nats.h.
struct __natsConnection;
struct __natsSubscription;
struct __jsCtx;
struct __kvStore;
struct __natsMsg;

namespace isostream::bus {

struct BusError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// --bus URLS: comma-separated nats:// (or tls://) URLs. Throws
// std::invalid_argument naming the bad entry when one is empty or has
// another scheme, or when there is none.
std::vector<std::string> parse_bus_urls(std::string_view urls);

struct BusOptions {
  std::vector<std::string> urls;
  std::string name = "isostream";  // shown in the servers' connection list
  std::string user, password;      // NATS users and permissions (deploy/cluster/nats.conf)
  std::string tls_ca;              // CA file for tls:// servers; empty = system CAs
  std::chrono::milliseconds timeout{5000};  // connect and every JetStream API request
  // Reconnect for ever with backoff after a connection is lost (the
  // client buffers what is published meanwhile, up to 8 MiB).
  bool reconnect_forever = true;
};

class Connection {
 public:
  // Connects to the first reachable server of `options.urls`. Throws
  // BusError ("no NATS server reachable at URLS: <status>").
  static Connection open(const BusOptions& options);
  Connection(Connection&&) noexcept;
  Connection& operator=(Connection&&) noexcept;
  ~Connection();

  // True while the client has a live connection (not reconnecting).
  bool connected() const;
  // The URL of the server it is connected to, or "" between servers.
  std::string server() const;
  std::chrono::milliseconds timeout() const { return timeout_; }
  // The last error the server reported on its own (a permissions
  // violation: the server refuses a publish without failing the call that
  // made it, which then times out), or "".
  std::string last_async_error() const;

  // Creates the stream, or updates its subjects and limits when it exists
  // (same name). Throws BusError.
  struct StreamConfig {
    std::string name;
    std::vector<std::string> subjects;
    int replicas = 1;
    std::int64_t max_bytes = -1;                      // -1 = no limit
    std::chrono::seconds duplicate_window{120};       // de-duplication by message id
    bool memory = false;                              // file storage unless set
  };
  void ensure_stream(const StreamConfig& config);
  // Messages and bytes in a stream and its last sequence. Throws BusError.
  struct StreamState {
    std::uint64_t messages = 0, bytes = 0, first_seq = 0, last_seq = 0;
  };
  StreamState stream_state(const std::string& stream);

  // A durable consumer's standing; nullopt when there is none. Throws BusError.
  struct ConsumerState {
    std::uint64_t pending = 0;       // messages not yet delivered
    std::uint64_t ack_pending = 0;   // delivered, not yet acknowledged
    std::uint64_t redelivered = 0;
    std::uint64_t ack_floor = 0;     // stream sequence below which all is acknowledged
  };
  std::optional<ConsumerState> consumer_state(const std::string& stream, const std::string& durable);
  // The last message on `subject` in `stream` (its data and Nats-Msg-Id);
  // nullopt when there is none. Throws BusError.
  struct StoredMessage {
    std::string data, msg_id;
  };
  std::optional<StoredMessage> last_message(const std::string& stream, const std::string& subject);

  // Deletes a durable consumer; no error when there is none. Throws BusError.
  void delete_consumer(const std::string& stream, const std::string& durable);

  __natsConnection* native() { return nc_; }
  __jsCtx* jetstream() { return js_; }

 private:
  Connection() = default;
  __natsConnection* nc_ = nullptr;
  __jsCtx* js_ = nullptr;
  std::chrono::milliseconds timeout_{5000};
};

// A message taken from the bus. Owns the C message; ack() acknowledges it
// to its JetStream consumer (a no-op for core messages).
class Message {
 public:
  explicit Message(__natsMsg* m);
  Message(Message&&) noexcept;
  Message& operator=(Message&&) noexcept;
  ~Message();
  std::string_view subject() const;
  std::string_view data() const;
  // JetStream metadata: the stream sequence and how often it was delivered
  // (1 = first time). Zero for core messages.
  std::uint64_t stream_seq() const { return stream_seq_; }
  std::uint64_t deliveries() const { return deliveries_; }
  // Throws BusError.
  void ack();

 private:
  __natsMsg* m_ = nullptr;
  std::uint64_t stream_seq_ = 0, deliveries_ = 0;
};

// A durable pull consumer with explicit acks on one stream.
class PullConsumer {
 public:
  // Binds to (creating if needed) durable `durable` on `stream`, filtered
  // to `subject`. `ack_wait` is how long JetStream waits for an ack before
  // redelivering. A consumer created here starts at stream sequence
  // `start_seq` (0 = the stream's first message); an existing one goes on
  // where it was. Throws BusError.
  PullConsumer(Connection& c, const std::string& stream, const std::string& subject, const std::string& durable,
               std::chrono::milliseconds ack_wait = std::chrono::milliseconds(30000), int max_ack_pending = 4096,
               std::uint64_t start_seq = 0);
  PullConsumer(PullConsumer&&) noexcept;
  ~PullConsumer();
  // Up to `batch` messages, waiting up to `wait` for the first. Returns an
  // empty vector on timeout. Throws BusError on anything else.
  std::vector<Message> fetch(int batch, std::chrono::milliseconds wait);

 private:
  __natsSubscription* sub_ = nullptr;
};

}  // namespace isostream::bus
