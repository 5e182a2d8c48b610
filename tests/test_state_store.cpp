// StateStore on a real LMDB file: what is committed comes back, a failed
// commit leaves the last good state, and damaged, foreign or busy stores are
// refused with the file named: garbage, truncation, a data file lost from a
// folder that held a store, bit flips in stored values. A format 1 store
// (before checksums) opens and loads unchanged.
#include <gtest/gtest.h>
#include <lmdb.h>

#include <filesystem>
#include <fstream>

#include "isostream/server/state_store.hpp"

using namespace isostream::server;
namespace fs = std::filesystem;

namespace {

struct TempDir {
  fs::path path = fs::temp_directory_path() /
                  ("isostream_store_" + std::to_string(::getpid()) + "_" +
                   ::testing::UnitTest::GetInstance()->current_test_info()->name());
  TempDir() { fs::remove_all(path); }
  ~TempDir() { fs::remove_all(path); }
  StoreOptions options() const {
    StoreOptions o;
    o.dir = path.string();
    return o;
  }
};

std::string message_of(const StoreOptions& o) {
  try {
    StateStore s(o);
    (void)s.load();
  } catch (const StoreError& e) {
    return e.what();
  }
  return "no error";
}

StoreCommit sample_commit() {
  StoreCommit c;
  c.info = std::string("settings-v1");
  c.seq = 42;
  c.blocks = {{0, std::string(100, 'a')}, {7, std::string(50, 'b')}};
  c.streams = {{{"gw-1", 0}, {17, 17}}, {{"gw-1", 3}, {5, 4}}, {{"gw-2", 0}, {9, 9}}};
  c.versions = {{3, 11}, {4, 2}};
  return c;
}

}  // namespace

TEST(StateStore, AFreshStoreHoldsNothingAndACommitComesBackWhole) {
  TempDir d;
  {
    StateStore s(d.options());
    EXPECT_FALSE(s.load());
    s.commit(sample_commit());
    StoreCommit next;
    next.seq = 43;
    next.blocks = {{7, "c"}};
    next.streams = {{{"gw-1", 0}, {18, 18}}};
    next.forget_streams = {{"gw-2", 0}};
    next.versions = {{3, 12}};
    s.commit(next);
  }
  StateStore s(d.options());
  const auto st = s.load();
  ASSERT_TRUE(st);
  EXPECT_EQ(st->info, "settings-v1");  // not rewritten by a commit without info
  EXPECT_EQ(st->seq, 43u);
  EXPECT_EQ(st->blocks.size(), 2u);
  EXPECT_EQ(st->blocks.at(0), std::string(100, 'a'));
  EXPECT_EQ(st->blocks.at(7), "c");
  ASSERT_EQ(st->streams.size(), 2u);
  EXPECT_EQ(st->streams.at({"gw-1", 0}).last_seq, 18u);
  EXPECT_EQ(st->streams.at({"gw-1", 3}).applied, 4u);
  EXPECT_FALSE(st->streams.count({"gw-2", 0}));
  EXPECT_EQ(st->versions.at(3), 12u);
  EXPECT_EQ(st->versions.at(4), 2u);
}

TEST(StateStore, ACommitBeyondTheMapSizeFailsAndLeavesTheLastOne) {
  TempDir d;
  StoreOptions o = d.options();
  o.max_bytes = 1 << 20;
  StateStore s(o);
  s.commit(sample_commit());
  StoreCommit big;
  big.seq = 99;
  for (std::uint32_t b = 0; b < 64; ++b) big.blocks.emplace_back(b, std::string(64 << 10, 'x'));  // 4 MiB
  try {
    s.commit(big);
    FAIL() << "a 4 MiB commit fit a 1 MiB map";
  } catch (const StoreError& e) {
    EXPECT_NE(std::string(e.what()).find("data.mdb"), std::string::npos) << e.what();
  }
  const auto st = s.load();
  ASSERT_TRUE(st);
  EXPECT_EQ(st->seq, 42u);
  EXPECT_EQ(st->blocks.size(), 2u);
  StoreCommit small;  // and the store still takes what fits
  small.seq = 44;
  s.commit(small);
  EXPECT_EQ(s.load()->seq, 44u);
}

TEST(StateStore, GarbageTruncatedOrBusyStoresAreRefusedByName) {
  TempDir d;
  fs::create_directories(d.path);
  std::ofstream(d.path / "data.mdb") << std::string(10000, 'G');
  std::string m = message_of(d.options());
  EXPECT_NE(m.find((d.path / "data.mdb").string()), std::string::npos) << m;
  EXPECT_NE(m.find("--state-reset"), std::string::npos) << m;

  // --state-reset starts fresh.
  StoreOptions reset = d.options();
  reset.reset = true;
  {
    StateStore s(reset);
    EXPECT_FALSE(s.load());
    s.commit(sample_commit());
    // A second daemon on the same folder is refused while this one runs.
    EXPECT_NE(message_of(d.options()).find("in use by another isostreamd"), std::string::npos);
  }
  // Truncated to its first page: not a store any more.
  fs::resize_file(d.path / "data.mdb", 4096);
  m = message_of(d.options());
  EXPECT_NE(m.find("data.mdb"), std::string::npos) << m;
  EXPECT_NE(m, "no error");
}

// A store whose data.mdb is later missing or emptied (a failed copy, a
// truncating tool, a restored backup of the folder without it) is an error
// naming the file and --state-reset, never a silent new epoch that forgets
// every acknowledged frame.
TEST(StateStore, AStoreThatHeldDataAndLostItsFileIsAStartUpErrorNotANewStore) {
  TempDir d;
  {
    StateStore s(d.options());
    s.commit(sample_commit());
  }
  EXPECT_TRUE(fs::exists(d.path / "isostream.store"));
  fs::resize_file(d.path / "data.mdb", 0);
  std::string m = message_of(d.options());
  EXPECT_NE(m.find("data.mdb: empty (0 bytes)"), std::string::npos) << m;
  EXPECT_NE(m.find("--state-reset"), std::string::npos) << m;
  EXPECT_EQ(fs::file_size(d.path / "data.mdb"), 0u) << "the evidence is left as it was";
  fs::remove(d.path / "data.mdb");
  m = message_of(d.options());
  EXPECT_NE(m.find("data.mdb: missing"), std::string::npos) << m;
  StoreOptions reset = d.options();
  reset.reset = true;
  {
    StateStore s(reset);
    EXPECT_FALSE(s.load());
  }
  EXPECT_EQ(message_of(d.options()), "no error") << "a reset store is a store again";
}

// Bit flips inside stored values (a bad disk, a bad copy) are found when the
// store is opened, with the record named, instead of a different grid.
TEST(StateStore, ABitFlippedInAnyStoredValueIsFoundOnLoad) {
  TempDir d;
  StoreCommit c = sample_commit();
  const std::string block(3000, 'Q');
  c.blocks.push_back({9, block});
  {
    StateStore s(d.options());
    s.commit(c);
  }
  const fs::path file = d.path / "data.mdb";
  std::string bytes;
  {
    std::ifstream in(file, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  const std::size_t at = bytes.find(block);
  ASSERT_NE(at, std::string::npos);
  for (const std::size_t offset : {std::size_t(0), std::size_t(1), std::size_t(777), block.size() - 1}) {
    for (const int bit : {0, 5}) {
      std::string damaged = bytes;
      damaged[at + offset] = char(damaged[at + offset] ^ (1 << bit));
      std::ofstream(file, std::ios::binary | std::ios::trunc) << damaged;
      const std::string m = message_of(d.options());
      EXPECT_NE(m.find("checksum mismatch in a blocks record"), std::string::npos) << offset << ": " << m;
      EXPECT_NE(m.find("--state-reset"), std::string::npos) << m;
    }
  }
  std::ofstream(file, std::ios::binary | std::ios::trunc) << bytes;
  StateStore s(d.options());
  const auto st = s.load();
  ASSERT_TRUE(st);
  EXPECT_EQ(st->blocks.at(9), block) << "the undamaged file loads whole";
  EXPECT_EQ(st->streams.at({"gw-1", 0}).last_seq, 17u);
}

// A store written by a daemon of format 1 (no checksums) is given them when
// opened, and loads exactly as it was written.
TEST(StateStore, AFormatOneStoreIsSealedOnOpenAndLoadsUnchanged) {
  TempDir d;
  fs::create_directories(d.path);
  {
    MDB_env* env = nullptr;
    ASSERT_EQ(mdb_env_create(&env), 0);
    mdb_env_set_maxdbs(env, 4);
    ASSERT_EQ(mdb_env_open(env, (d.path / "data.mdb").c_str(), MDB_NOSUBDIR, 0600), 0);
    MDB_txn* t = nullptr;
    ASSERT_EQ(mdb_txn_begin(env, nullptr, 0, &t), 0);
    auto put = [&](const char* db, const std::string& k, const std::string& v) {
      MDB_dbi dbi;
      ASSERT_EQ(mdb_dbi_open(t, db, MDB_CREATE, &dbi), 0);
      MDB_val kk{k.size(), const_cast<char*>(k.data())}, vv{v.size(), const_cast<char*>(v.data())};
      ASSERT_EQ(mdb_put(t, dbi, &kk, &vv, 0), 0);
    };
    const std::uint32_t format = 1;
    const std::uint64_t seq = 42, last = 17, applied = 16, version = 11;
    auto bytes = [](const auto& x) { return std::string(reinterpret_cast<const char*>(&x), sizeof x); };
    put("meta", "format", bytes(format));
    put("meta", "info", "settings-v1");
    put("meta", "seq", bytes(seq));
    put("blocks", std::string("\0\0\0\7", 4), std::string(100, 'a'));
    put("streams", std::string("gw-1\0\0\0\0\0", 9), bytes(last) + bytes(applied));
    put("versions", std::string("\0\0\0\3", 4), bytes(version));
    ASSERT_EQ(mdb_txn_commit(t), 0);
    mdb_env_close(env);
  }
  for (int open = 0; open < 2; ++open) {
    StateStore s(d.options());
    const auto st = s.load();
    ASSERT_TRUE(st);
    EXPECT_EQ(st->info, "settings-v1");
    EXPECT_EQ(st->seq, 42u);
    EXPECT_EQ(st->blocks.at(7), std::string(100, 'a'));
    EXPECT_EQ(st->streams.at({"gw-1", 0}).last_seq, 17u);
    EXPECT_EQ(st->streams.at({"gw-1", 0}).applied, 16u);
    EXPECT_EQ(st->versions.at(3), 11u);
  }
}
