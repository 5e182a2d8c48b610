// StateStore on a real LMDB file: what is committed comes back, a failed
// commit leaves the last good state, and damaged, foreign or busy stores are
// refused with the file named.
#include <gtest/gtest.h>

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
