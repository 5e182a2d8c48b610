// state_store.cpp: LMDB behind StateStore (see the header for the layout).
#include "isostream/server/state_store.hpp"

#include <fcntl.h>
#include <lmdb.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>

namespace isostream::server {

namespace fs = std::filesystem;

struct StateStore::Env {
  MDB_env* env = nullptr;
  MDB_dbi meta = 0, blocks = 0, streams = 0, versions = 0;
};

namespace {

MDB_val val(const void* data, std::size_t size) { return MDB_val{size, const_cast<void*>(data)}; }
MDB_val val(const std::string& s) { return val(s.data(), s.size()); }
std::string str(const MDB_val& v) { return std::string(static_cast<const char*>(v.mv_data), v.mv_size); }

// Keys are big-endian so that LMDB's byte order is numeric order.
std::string u32_key(std::uint32_t v) {
  const char b[4] = {char(v >> 24), char(v >> 16), char(v >> 8), char(v)};
  return std::string(b, 4);
}
std::uint32_t u32_of(const MDB_val& v) {
  const auto* p = static_cast<const unsigned char*>(v.mv_data);
  return std::uint32_t(p[0]) << 24 | std::uint32_t(p[1]) << 16 | std::uint32_t(p[2]) << 8 | p[3];
}
std::string u64_bytes(std::uint64_t v) { return std::string(reinterpret_cast<const char*>(&v), 8); }
std::uint64_t u64_of(const char* p) {
  std::uint64_t v;
  std::memcpy(&v, p, 8);
  return v;
}

std::string stream_key(const StreamKey& k) { return k.first + '\0' + u32_key(k.second); }

struct Txn {
  MDB_txn* t = nullptr;
  ~Txn() {
    if (t) mdb_txn_abort(t);
  }
};

}  // namespace

StateStore::StateStore(StoreOptions options) : options_(std::move(options)) {
  const std::string file = data_file();
  auto fail = [&](const std::string& why) { throw StoreError("state store " + file + ": " + why); };
  std::error_code ec;
  fs::create_directories(options_.dir, ec);
  if (ec) throw StoreError("state store " + options_.dir + ": cannot create (" + ec.message() + ")");
  // One daemon per store: LMDB would let two writers take turns and mix
  // their states.
  const std::string lock = (fs::path(options_.dir) / "isostreamd.lock").string();
  lock_fd_ = ::open(lock.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0600);
  if (lock_fd_ < 0) throw StoreError("state store " + lock + ": " + std::strerror(errno));
  if (flock(lock_fd_, LOCK_EX | LOCK_NB) != 0) {
    ::close(lock_fd_);
    lock_fd_ = -1;
    throw StoreError("state store " + options_.dir + ": in use by another isostreamd");
  }
  if (options_.reset) {
    fs::remove(file, ec);
    fs::remove(fs::path(options_.dir) / "lock.mdb", ec);
  }
  if (fs::exists(file) && !fs::is_regular_file(file)) fail("not a regular file");
  env_ = new Env;
  auto check = [&](int rc, const char* what) {
    if (rc == 0) return;
    const std::string why = std::string(what) + ": " + mdb_strerror(rc) +
                            (rc == MDB_INVALID || rc == MDB_CORRUPTED || rc == MDB_VERSION_MISMATCH
                                 ? " (not an isostream store, or damaged; --state-reset starts fresh)"
                                 : "");
    if (env_->env) mdb_env_close(env_->env);
    delete env_;
    env_ = nullptr;
    ::close(lock_fd_);
    lock_fd_ = -1;
    fail(why);
  };
  check(mdb_env_create(&env_->env), "create");
  check(mdb_env_set_maxdbs(env_->env, 4), "maxdbs");
  check(mdb_env_set_mapsize(env_->env, options_.max_bytes), "map size");
  // MDB_NOSUBDIR: DIR/data.mdb plus DIR/data.mdb-lock, so the folder can
  // hold our own lock file too. MDB_NOTLS: one thread, but not the opener's.
  unsigned flags = MDB_NOSUBDIR | MDB_NOTLS;
  if (options_.sync == SyncMode::Periodic) flags |= MDB_NOSYNC;
  check(mdb_env_open(env_->env, file.c_str(), flags, 0600), "open");
  // A file shorter than the pages its meta page says are in use was
  // truncated: reading those pages through the map would raise SIGBUS.
  MDB_envinfo info;
  MDB_stat st;
  check(mdb_env_info(env_->env, &info), "info");
  check(mdb_env_stat(env_->env, &st), "stat");
  std::error_code size_ec;
  const auto size = fs::file_size(file, size_ec);
  if (!size_ec && size < (std::uint64_t(info.me_last_pgno) + 1) * st.ms_psize)
    check(MDB_CORRUPTED, ("truncated: " + std::to_string(size) + " bytes, its pages need " +
                          std::to_string((std::uint64_t(info.me_last_pgno) + 1) * st.ms_psize)).c_str());
  Txn txn;
  check(mdb_txn_begin(env_->env, nullptr, 0, &txn.t), "begin");
  check(mdb_dbi_open(txn.t, "meta", MDB_CREATE, &env_->meta), "meta");
  check(mdb_dbi_open(txn.t, "blocks", MDB_CREATE, &env_->blocks), "blocks");
  check(mdb_dbi_open(txn.t, "streams", MDB_CREATE, &env_->streams), "streams");
  check(mdb_dbi_open(txn.t, "versions", MDB_CREATE, &env_->versions), "versions");
  MDB_val k = val("format", 6), v;
  const int rc = mdb_get(txn.t, env_->meta, &k, &v);
  if (rc == MDB_NOTFOUND) {
    const std::uint32_t f = kFormat;
    MDB_val fv = val(&f, sizeof f);
    check(mdb_put(txn.t, env_->meta, &k, &fv, 0), "write format");
  } else {
    check(rc, "read format");
    std::uint32_t f = 0;
    if (v.mv_size == sizeof f) std::memcpy(&f, v.mv_data, sizeof f);
    if (f != kFormat)
      check(MDB_INCOMPATIBLE, ("format " + std::to_string(f) + ", this isostreamd reads " +
                               std::to_string(kFormat)).c_str());
  }
  check(mdb_txn_commit(txn.t), "commit");
  txn.t = nullptr;
}

StateStore::~StateStore() {
  if (env_) {
    mdb_env_sync(env_->env, 1);
    mdb_env_close(env_->env);
    delete env_;
  }
  if (lock_fd_ >= 0) ::close(lock_fd_);
}

std::string StateStore::data_file() const { return (fs::path(options_.dir) / "data.mdb").string(); }

std::uint64_t StateStore::bytes() const {
  std::error_code ec;
  const auto n = fs::file_size(data_file(), ec);
  return ec ? 0 : n;
}

std::optional<StoredState> StateStore::load() {
  const std::string file = data_file();
  auto check = [&](int rc, const std::string& what) {
    if (rc != 0) throw StoreError("state store " + file + ": " + what + ": " + mdb_strerror(rc));
  };
  Txn txn;
  check(mdb_txn_begin(env_->env, nullptr, MDB_RDONLY, &txn.t), "begin");
  StoredState s;
  MDB_val k = val("info", 4), v;
  int rc = mdb_get(txn.t, env_->meta, &k, &v);
  if (rc == MDB_NOTFOUND) return std::nullopt;
  check(rc, "read info");
  s.info = str(v);
  k = val("seq", 3);
  check(mdb_get(txn.t, env_->meta, &k, &v), "read seq");
  if (v.mv_size != 8) throw StoreError("state store " + file + ": damaged seq record");
  s.seq = u64_of(static_cast<const char*>(v.mv_data));
  k = val("bus_seq", 7);
  rc = mdb_get(txn.t, env_->meta, &k, &v);
  if (rc != MDB_NOTFOUND) {
    check(rc, "read bus_seq");
    if (v.mv_size != 8) throw StoreError("state store " + file + ": damaged bus_seq record");
    s.bus_seq = u64_of(static_cast<const char*>(v.mv_data));
  }
  auto walk = [&](MDB_dbi dbi, const char* what, auto&& each) {
    MDB_cursor* c = nullptr;
    check(mdb_cursor_open(txn.t, dbi, &c), what);
    for (int r = mdb_cursor_get(c, &k, &v, MDB_FIRST); r != MDB_NOTFOUND; r = mdb_cursor_get(c, &k, &v, MDB_NEXT)) {
      if (r != 0) {
        mdb_cursor_close(c);
        check(r, what);
      }
      if (!each()) {
        mdb_cursor_close(c);
        throw StoreError("state store " + file + ": damaged " + what + " record");
      }
    }
    mdb_cursor_close(c);
  };
  walk(env_->blocks, "blocks", [&] {
    if (k.mv_size != 4) return false;
    s.blocks.emplace(u32_of(k), str(v));
    return true;
  });
  walk(env_->streams, "streams", [&] {
    if (k.mv_size < 5 || v.mv_size != 16) return false;
    const std::string key = str(k);
    const std::size_t z = key.size() - 5;
    if (key[z] != '\0') return false;
    MDB_val tail = val(key.data() + z + 1, 4);
    const auto* p = static_cast<const char*>(v.mv_data);
    s.streams[{key.substr(0, z), u32_of(tail)}] = StreamRecord{u64_of(p), u64_of(p + 8)};
    return true;
  });
  walk(env_->versions, "versions", [&] {
    if (k.mv_size != 4 || v.mv_size != 8) return false;
    s.versions[u32_of(k)] = u64_of(static_cast<const char*>(v.mv_data));
    return true;
  });
  return s;
}

void StateStore::commit(const StoreCommit& c) {
  auto check = [&](int rc, const char* what) {
    if (rc != 0) throw StoreError("state store " + data_file() + ": " + what + ": " + mdb_strerror(rc));
  };
  Txn txn;
  check(mdb_txn_begin(env_->env, nullptr, 0, &txn.t), "begin");
  auto put = [&](MDB_dbi dbi, const std::string& key, const std::string& value, const char* what) {
    MDB_val k = val(key), v = val(value);
    check(mdb_put(txn.t, dbi, &k, &v, 0), what);
  };
  if (c.info) put(env_->meta, "info", *c.info, "write info");
  put(env_->meta, "seq", u64_bytes(c.seq), "write seq");
  if (c.bus_seq) put(env_->meta, "bus_seq", u64_bytes(c.bus_seq), "write bus_seq");
  for (const auto& [index, bytes] : c.blocks) put(env_->blocks, u32_key(index), bytes, "write block");
  for (const auto& [key, rec] : c.streams)
    put(env_->streams, stream_key(key), u64_bytes(rec.last_seq) + u64_bytes(rec.applied), "write stream");
  for (const auto& key : c.forget_streams) {
    const std::string sk = stream_key(key);
    MDB_val k = val(sk);
    const int rc = mdb_del(txn.t, env_->streams, &k, nullptr);
    if (rc != MDB_NOTFOUND) check(rc, "forget stream");
  }
  for (const auto& [index, version] : c.versions)
    put(env_->versions, u32_key(index), u64_bytes(version), "write version");
  const int rc = mdb_txn_commit(txn.t);
  txn.t = nullptr;  // commit frees the transaction, failed or not
  check(rc, "commit");
}

void StateStore::sync() {
  const int rc = mdb_env_sync(env_->env, 1);
  if (rc != 0) throw StoreError("state store " + data_file() + ": sync: " + mdb_strerror(rc));
}

}  // namespace isostream::server
