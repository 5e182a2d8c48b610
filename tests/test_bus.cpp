// The bus layer against real nats-server processes: URLs are checked, an
// unreachable bus is a clear error, JetStream de-duplicates by message id,
// a pulled message not acknowledged comes back, buckets do compare-and-set,
// a lease bucket's entries expire, and a three-node cluster keeps an R3
// stream's messages when one node dies.
#include <gtest/gtest.h>

#include <set>
#include <thread>

#include "isostream/bus/bus.hpp"
#include "isostream/bus/kv.hpp"
#include "isostream/bus/publisher.hpp"
#include "support/nats_server.hpp"

namespace isostream {
namespace {

using namespace std::chrono_literals;

std::string work(const std::string& name) { return std::string(ISOSTREAM_BINARY_DIR) + "/tests/bus_work/" + name; }

bus::Connection connect(const std::string& urls) {
  bus::BusOptions o;
  o.urls = bus::parse_bus_urls(urls);
  o.timeout = 3000ms;
  return bus::Connection::open(o);
}

TEST(Bus, UrlsAreCheckedAndNamed) {
  EXPECT_EQ(bus::parse_bus_urls("nats://a:1, nats://b:2").size(), 2u);
  try {
    bus::parse_bus_urls("nats://a:1,http://b:2");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("'http://b:2'"), std::string::npos) << e.what();
  }
  EXPECT_THROW(bus::parse_bus_urls("nats://a:1,,"), std::invalid_argument);
  EXPECT_THROW(bus::parse_bus_urls(""), std::invalid_argument);
}

TEST(Bus, AnUnreachableBusIsAnErrorNamingIt) {
  const int port = test::free_tcp_port();
  bus::BusOptions o;
  o.urls = {"nats://127.0.0.1:" + std::to_string(port)};
  o.timeout = 500ms;
  try {
    bus::Connection::open(o);
    FAIL();
  } catch (const bus::BusError& e) {
    EXPECT_NE(std::string(e.what()).find("127.0.0.1:" + std::to_string(port)), std::string::npos) << e.what();
  }
}

class SingleNode : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!test::have_nats_server()) GTEST_SKIP() << "nats-server not installed (deploy/install-deps.sh)";
    nats_ = std::make_unique<test::NatsCluster>(work(::testing::UnitTest::GetInstance()->current_test_info()->name()), 1);
  }
  std::unique_ptr<test::NatsCluster> nats_;
};

TEST_F(SingleNode, MessagesWithTheSameIdAreStoredOnce) {
  auto c = connect(nats_->urls());
  c.ensure_stream({"FRAMES", {"f.>"}, 1});
  bus::AsyncPublisher pub(c);
  for (int i = 0; i < 100; ++i) pub.publish("f.0", "frame " + std::to_string(i), "g1.a." + std::to_string(i));
  for (int i = 0; i < 100; i += 10) pub.publish("f.0", "frame " + std::to_string(i), "g1.a." + std::to_string(i));
  ASSERT_TRUE(pub.drain(5000ms));
  const auto r = pub.take_results();
  EXPECT_EQ(r.acked.size(), 110u);
  EXPECT_EQ(r.duplicates, 10u);
  EXPECT_TRUE(r.failed.empty());
  EXPECT_EQ(c.stream_state("FRAMES").messages, 100u);
}

TEST_F(SingleNode, APulledMessageNotAcknowledgedIsRedelivered) {
  auto c = connect(nats_->urls());
  c.ensure_stream({"FRAMES", {"f.>"}, 1});
  bus::AsyncPublisher pub(c);
  for (int i = 0; i < 5; ++i) pub.publish("f.1", std::to_string(i), "m" + std::to_string(i));
  ASSERT_TRUE(pub.drain(5000ms));
  {
    bus::PullConsumer con(c, "FRAMES", "f.1", "shard-1", 500ms);
    auto got = con.fetch(10, 2000ms);
    ASSERT_EQ(got.size(), 5u);
    for (std::size_t i = 0; i < got.size(); ++i) {
      EXPECT_EQ(got[i].stream_seq(), i + 1);
      EXPECT_EQ(got[i].deliveries(), 1u);
      EXPECT_EQ(got[i].data(), std::to_string(i));
    }
    for (std::size_t i = 0; i < 3; ++i) got[i].ack();
  }
  // A new binding of the same durable (a restarted shard) gets the two it
  // did not acknowledge, once the ack wait has passed.
  bus::PullConsumer again(c, "FRAMES", "f.1", "shard-1", 500ms);
  std::vector<bus::Message> got;
  const auto until = std::chrono::steady_clock::now() + 5s;
  while (got.size() < 2 && std::chrono::steady_clock::now() < until)
    for (auto& m : again.fetch(10, 500ms)) got.push_back(std::move(m));
  ASSERT_EQ(got.size(), 2u);
  EXPECT_EQ(got[0].stream_seq(), 4u);
  EXPECT_EQ(got[1].stream_seq(), 5u);
  EXPECT_GE(got[0].deliveries(), 2u);
}

TEST_F(SingleNode, BucketsCompareAndSetAndLeasesExpire) {
  auto c = connect(nats_->urls());
  auto kv = bus::Bucket::open_or_create(c, {"cfg", 1, 1});
  EXPECT_FALSE(kv.get("config"));
  const auto r1 = kv.create("config", "one");
  ASSERT_TRUE(r1);
  EXPECT_FALSE(kv.create("config", "two"));  // exists
  const auto r2 = kv.update("config", "two", *r1);
  ASSERT_TRUE(r2);
  EXPECT_FALSE(kv.update("config", "three", *r1));  // someone else wrote since
  EXPECT_EQ(kv.get("config")->value, "two");
  EXPECT_EQ(kv.keys(), std::vector<std::string>{"config"});
  EXPECT_FALSE(bus::Bucket::open(c, "absent"));

  auto leases = bus::Bucket::open_or_create(c, {"leases", 1, 1, 1500ms});
  ASSERT_TRUE(leases.create("shard.0", "owner-a"));
  EXPECT_FALSE(leases.create("shard.0", "owner-b"));  // held
  std::this_thread::sleep_for(2500ms);                 // not renewed: expires
  EXPECT_FALSE(leases.get("shard.0"));
  EXPECT_TRUE(leases.create("shard.0", "owner-b"));
}

TEST(BusCluster, AnR3StreamLosesNothingWhenOneNodeDies) {
  if (!test::have_nats_server()) GTEST_SKIP() << "nats-server not installed";
  test::NatsCluster nats(work("r3"), 3);
  auto c = connect(nats.urls());
  // The meta leader may still be settling: retry the first API call.
  for (int i = 0;; ++i) {
    try {
      c.ensure_stream({"FRAMES", {"f.>"}, 3});
      break;
    } catch (const bus::BusError&) {
      if (i > 50) throw;
      std::this_thread::sleep_for(200ms);
    }
  }
  std::set<std::string> acked;
  bus::AsyncPublisher pub(c);
  int sent = 0;
  std::vector<std::string> refused;  // publishes the client refused outright (its connection broke under them)
  auto send = [&](const std::string& id) {
    try {
      pub.publish("f.0", std::string(1000, 'r'), id);
    } catch (const bus::BusError&) {
      refused.push_back(id);
    }
  };
  auto publish_until_acked = [&](int upto) {
    for (; sent < upto; ++sent) send("id" + std::to_string(sent));
    // Resend what failed, same id, until all is acknowledged: the stream
    // may have no leader for a few seconds after a node dies.
    const auto until = std::chrono::steady_clock::now() + 30s;
    while (int(acked.size()) < upto && std::chrono::steady_clock::now() < until) {
      pub.drain(1000ms);
      auto r = pub.take_results();
      acked.insert(r.acked.begin(), r.acked.end());
      if (!r.failed.empty() || !refused.empty()) std::this_thread::sleep_for(100ms);
      std::vector<std::string> again;
      again.swap(refused);
      again.insert(again.end(), r.failed.begin(), r.failed.end());
      for (const auto& id : again) send(id);
    }
  };
  publish_until_acked(500);
  // Kill the node this client talks to: it must reconnect to another, and
  // what was in flight is failed and resent under the same ids.
  int victim = 0;
  for (int i = 0; i < nats.size(); ++i)
    if (nats.node(i).url() == c.server()) victim = i;
  nats.kill(victim);
  publish_until_acked(1000);
  EXPECT_EQ(acked.size(), 1000u);
  // Every acknowledged message is in the stream once, with a node gone.
  std::uint64_t messages = 0;
  for (int i = 0; i < 50; ++i) {
    try {
      messages = c.stream_state("FRAMES").messages;
      break;
    } catch (const bus::BusError&) {
      std::this_thread::sleep_for(200ms);
    }
  }
  EXPECT_EQ(messages, 1000u);
}

}  // namespace
}  // namespace isostream
