// state_store.hpp: the daemon's durable state in an LMDB environment
// (`--state-dir`): one memory-mapped B+tree file, one writer, atomic commits
// that survive kill -9 (and, with SyncMode::Full, power loss).
//
// It stores bytes under keys and knows nothing of meshes; sample_blocks.hpp
// says what a block of samples looks like. Named databases:
//   meta     "format" u32, "info" the GridInfo (settings + epoch, protobuf),
//            "seq" u64: the last seq published, as of the last commit
//            "bus_seq" u64: a cluster shard's last applied stream sequence
//   blocks   u32 block index -> encoded samples and their states
//   streams  gateway_id '\0' u32 array -> u64 last applied frame_seq, u64 frames applied
//   versions u32 brick index -> u64 version of its last published mesh
// Every value but "format" is followed by a u32 CRC-32 of its key and bytes,
// checked by load(). DIR/isostream.store marks a folder that holds a store.
// One commit per publish tick, before the tick's deltas are sent. A commit
// either lands whole or not at all; a failing one (disk full, I/O error,
// the map's --state-max-bytes reached) throws StoreError and leaves the store
// as it was, so the caller can try the same commit again later.
#pragma once
#include <cstdint>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace isostream::server {

class StoreError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class SyncMode { Full, Periodic };

struct StoreOptions {
  std::string dir;
  SyncMode sync = SyncMode::Full;      // Periodic: flushed every sync_interval_ms by the caller's sync()
  std::uint64_t max_bytes = 64ull << 30;  // LMDB map size: the largest the store may grow
  bool reset = false;                  // discard what is there and start fresh
};

struct StreamRecord {
  std::uint64_t last_seq = 0;
  std::uint64_t applied = 0;  // frames applied over the stream's life
};
using StreamKey = std::pair<std::string, std::uint32_t>;  // (gateway_id, array_id)

struct StoredState {
  std::string info;  // encoded GridInfo
  std::uint64_t seq = 0;
  std::uint64_t bus_seq = 0;  // cluster shard: last stream sequence applied (0 = none)
  std::map<std::uint32_t, std::string> blocks;
  std::map<StreamKey, StreamRecord> streams;
  std::map<std::uint32_t, std::uint64_t> versions;
};

struct StoreCommit {
  std::optional<std::string> info;  // when the settings or the epoch changed
  std::uint64_t seq = 0;
  std::uint64_t bus_seq = 0;
  std::vector<std::pair<std::uint32_t, std::string>> blocks;
  std::vector<std::pair<StreamKey, StreamRecord>> streams;
  std::vector<StreamKey> forget_streams;  // expired from the daemon's table
  std::vector<std::pair<std::uint32_t, std::uint64_t>> versions;
};

class StateStore {
 public:
  // 2: every value carries a CRC-32 of its key and bytes (a format 1 store
  // is given them when it is opened).
  static constexpr std::uint32_t kFormat = 2;
  // Opens (creating if needed) DIR. Throws StoreError naming the file when it
  // cannot be opened, is not an LMDB file, is of another format version,
  // another daemon holds it, or DIR's marker (isostream.store, written when
  // the store was made) says a store was there and data.mdb is now
  // missing, empty or blank.
  explicit StateStore(StoreOptions options);
  ~StateStore();
  StateStore(const StateStore&) = delete;
  StateStore& operator=(const StateStore&) = delete;

  // What a previous run committed; empty for a fresh store. Throws
  // StoreError naming the record when a checksum does not match.
  std::optional<StoredState> load();
  void commit(const StoreCommit& c);
  void sync();  // SyncMode::Periodic: flush to disk now
  std::string data_file() const;
  std::uint64_t bytes() const;  // size of the data file
  const StoreOptions& options() const { return options_; }

 private:
  struct Env;
  int seal_all(void* txn);  // format 1 -> 2: a CRC on every value (an LMDB status)
  std::string space_note() const;  // " (the file system of DIR has N bytes free)", or empty
  StoreOptions options_;
  Env* env_ = nullptr;
  int lock_fd_ = -1;
};

}  // namespace isostream::server
