// state_store.cpp: LMDB behind StateStore (see the header for the layout).
#include "isostream/server/state_store.hpp"

#include <fcntl.h>
#include <lmdb.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <zlib.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string_view>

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

// Every value but "format" ends in a CRC-32 (zlib's) of its key and its
// bytes: LMDB checks its own structure, not the data it holds, so a bit flip
// in a value would otherwise come back as a silently different grid.
std::uint32_t crc_of(std::string_view key, std::string_view value) {
  uLong c = crc32(0L, Z_NULL, 0);
  c = crc32(c, reinterpret_cast<const Bytef*>(key.data()), uInt(key.size()));
  for (std::size_t at = 0; at < value.size();) {  // crc32 takes at most 4 GiB at once
    const std::size_t n = std::min<std::size_t>(value.size() - at, 1u << 30);
    c = crc32(c, reinterpret_cast<const Bytef*>(value.data() + at), uInt(n));
    at += n;
  }
  return std::uint32_t(c);
}
// Writes `value` and its CRC straight into the record's space in the map
// (MDB_RESERVE: no copy of the value is made first). An LMDB status.
int put_sealed(MDB_txn* txn, MDB_dbi dbi, std::string_view key, std::string_view value) {
  MDB_val k = val(key.data(), key.size()), v{value.size() + 4, nullptr};
  if (const int rc = mdb_put(txn, dbi, &k, &v, MDB_RESERVE)) return rc;
  const std::uint32_t c = crc_of(key, value);
  std::memcpy(v.mv_data, value.data(), value.size());
  std::memcpy(static_cast<char*>(v.mv_data) + value.size(), &c, 4);
  return 0;
}
// The value without its CRC; empty when the CRC does not match.
std::optional<std::string_view> unsealed(const MDB_val& k, const MDB_val& v) {
  if (v.mv_size < 4) return std::nullopt;
  const std::string_view value(static_cast<const char*>(v.mv_data), v.mv_size - 4);
  std::uint32_t c;
  std::memcpy(&c, value.data() + value.size(), 4);
  if (c != crc_of(std::string_view(static_cast<const char*>(k.mv_data), k.mv_size), value)) return std::nullopt;
  return value;
}

// Written next to data.mdb once the store exists: a data.mdb that is then
// missing, empty or blank was lost or damaged, not a new store.
constexpr const char* kMarker = "isostream.store";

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
  const fs::path marker = fs::path(options_.dir) / kMarker;
  if (options_.reset) {
    fs::remove(file, ec);
    fs::remove(fs::path(options_.dir) / "lock.mdb", ec);
    fs::remove(marker, ec);
  }
  if (fs::exists(file) && !fs::is_regular_file(file)) fail("not a regular file");
  const bool held_data = fs::exists(marker);
  auto lost = [&](const std::string& what) {
    ::close(lock_fd_);
    lock_fd_ = -1;
    fail(what + ", but " + marker.string() +
         " says it held a store: lost or damaged. Restore it from a backup, or --state-reset to start fresh "
         "(losing what was acknowledged)");
  };
  if (held_data) {
    std::error_code size_ec;
    const auto size = fs::file_size(file, size_ec);
    if (size_ec) lost("missing");
    if (size == 0) lost("empty (0 bytes)");
  }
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
    if (held_data) {
      mdb_txn_abort(txn.t);
      txn.t = nullptr;
      mdb_env_close(env_->env);
      delete env_;
      env_ = nullptr;
      lost("blank (no isostream records)");
    }
    const std::uint32_t f = kFormat;
    MDB_val fv = val(&f, sizeof f);
    check(mdb_put(txn.t, env_->meta, &k, &fv, 0), "write format");
  } else {
    check(rc, "read format");
    std::uint32_t f = 0;
    if (v.mv_size == sizeof f) std::memcpy(&f, v.mv_data, sizeof f);
    if (f == 1) {
      check(seal_all(txn.t), "add checksums");  // format 1 had none: sealed in place, nothing else changes
      f = kFormat;
      MDB_val fv = val(&f, sizeof f);
      check(mdb_put(txn.t, env_->meta, &k, &fv, 0), "write format");
    }
    if (f != kFormat)
      check(MDB_INCOMPATIBLE, ("format " + std::to_string(f) + ", this isostreamd reads " +
                               std::to_string(kFormat)).c_str());
  }
  check(mdb_txn_commit(txn.t), "commit");
  txn.t = nullptr;
  if (!held_data) {
    // After the commit that made the store: from now on its loss is an error.
    std::ofstream(marker) << "isostream state store: data.mdb in this folder holds acknowledged frames\n";
    const int dfd = ::open(options_.dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    const int mfd = ::open(marker.c_str(), O_RDONLY | O_CLOEXEC);
    if (mfd >= 0) ::fsync(mfd), ::close(mfd);
    if (dfd >= 0) ::fsync(dfd), ::close(dfd);
  }
}

int StateStore::seal_all(void* t) {
  auto* txn = static_cast<MDB_txn*>(t);
  for (MDB_dbi dbi : {env_->meta, env_->blocks, env_->streams, env_->versions}) {
    std::vector<std::pair<std::string, std::string>> records;
    MDB_cursor* c = nullptr;
    if (int rc = mdb_cursor_open(txn, dbi, &c)) return rc;
    MDB_val k, v;
    for (int r = mdb_cursor_get(c, &k, &v, MDB_FIRST); r == 0; r = mdb_cursor_get(c, &k, &v, MDB_NEXT))
      if (!(dbi == env_->meta && str(k) == "format")) records.emplace_back(str(k), str(v));
    mdb_cursor_close(c);
    for (const auto& [key, value] : records)
      if (const int rc = put_sealed(txn, dbi, key, value)) return rc;
  }
  return 0;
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
  auto damaged = [&](const std::string& what) {
    return StoreError("state store " + file + ": " + what +
                      " (damaged: restore it from a backup, or --state-reset to start fresh, losing what was "
                      "acknowledged)");
  };
  // The value of a record whose checksum matches; throws naming it otherwise.
  auto checked = [&](const MDB_val& k, const MDB_val& v, const std::string& what) {
    const auto value = unsealed(k, v);
    if (!value) throw damaged("checksum mismatch in the " + what + " record");
    return *value;
  };
  StoredState s;
  MDB_val k = val("info", 4), v;
  int rc = mdb_get(txn.t, env_->meta, &k, &v);
  if (rc == MDB_NOTFOUND) return std::nullopt;
  check(rc, "read info");
  s.info = std::string(checked(k, v, "info"));
  k = val("seq", 3);
  check(mdb_get(txn.t, env_->meta, &k, &v), "read seq");
  std::string_view x = checked(k, v, "seq");
  if (x.size() != 8) throw damaged("a seq record of " + std::to_string(x.size()) + " bytes");
  s.seq = u64_of(x.data());
  k = val("bus_seq", 7);
  rc = mdb_get(txn.t, env_->meta, &k, &v);
  if (rc != MDB_NOTFOUND) {
    check(rc, "read bus_seq");
    x = checked(k, v, "bus_seq");
    if (x.size() != 8) throw damaged("a bus_seq record of " + std::to_string(x.size()) + " bytes");
    s.bus_seq = u64_of(x.data());
  }
  auto walk = [&](MDB_dbi dbi, const char* what, auto&& each) {
    MDB_cursor* c = nullptr;
    check(mdb_cursor_open(txn.t, dbi, &c), what);
    for (int r = mdb_cursor_get(c, &k, &v, MDB_FIRST); r != MDB_NOTFOUND; r = mdb_cursor_get(c, &k, &v, MDB_NEXT)) {
      if (r != 0) {
        mdb_cursor_close(c);
        check(r, what);
      }
      const auto value = unsealed(k, v);
      if (!value || !each(*value)) {
        mdb_cursor_close(c);
        throw damaged(std::string(value ? "a malformed " : "checksum mismatch in a ") + what + " record");
      }
    }
    mdb_cursor_close(c);
  };
  walk(env_->blocks, "blocks", [&](std::string_view value) {
    if (k.mv_size != 4) return false;
    s.blocks.emplace(u32_of(k), std::string(value));
    return true;
  });
  walk(env_->streams, "streams", [&](std::string_view value) {
    if (k.mv_size < 5 || value.size() != 16) return false;
    const std::string key = str(k);
    const std::size_t z = key.size() - 5;
    if (key[z] != '\0') return false;
    MDB_val tail = val(key.data() + z + 1, 4);
    s.streams[{key.substr(0, z), u32_of(tail)}] = StreamRecord{u64_of(value.data()), u64_of(value.data() + 8)};
    return true;
  });
  walk(env_->versions, "versions", [&](std::string_view value) {
    if (k.mv_size != 4 || value.size() != 8) return false;
    s.versions[u32_of(k)] = u64_of(value.data());
    return true;
  });
  return s;
}

// What the file system holding DIR has left, for an error that may be a
// full disk (LMDB reports a failed write as EIO or ENOSPC).
std::string StateStore::space_note() const {
  struct statvfs v {};
  if (::statvfs(options_.dir.c_str(), &v) != 0) return {};
  const std::uint64_t free = std::uint64_t(v.f_bavail) * v.f_frsize;
  return " (the file system of " + options_.dir + " has " + std::to_string(free) + " bytes free" +
         (free < (std::uint64_t(1) << 20) ? ": it is full" : "") + ")";
}

void StateStore::commit(const StoreCommit& c) {
  auto check = [&](int rc, const char* what) {
    if (rc == 0) return;
    const bool io = rc == EIO || rc == ENOSPC || rc == EDQUOT;
    throw StoreError("state store " + data_file() + ": " + what + ": " + mdb_strerror(rc) + (io ? space_note() : ""));
  };
  Txn txn;
  check(mdb_txn_begin(env_->env, nullptr, 0, &txn.t), "begin");
  auto put = [&](MDB_dbi dbi, const std::string& key, const std::string& value, const char* what) {
    check(put_sealed(txn.t, dbi, key, value), what);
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
  if (rc != 0)
    throw StoreError("state store " + data_file() + ": sync: " + mdb_strerror(rc) +
                     (rc == EIO || rc == ENOSPC || rc == EDQUOT ? space_note() : ""));
}

}  // namespace isostream::server
