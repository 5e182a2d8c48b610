// test_daemon_units.cpp: the daemon's units on their own, without the loop:
// FrameAdmission (decode, identity, sequence), AckLedger (what is owed and
// what is committed), SnapshotService (chunks, stalls, busy), against real
// encoded messages.
#include <gtest/gtest.h>

#include <deque>

#include "isostream/proto/codec.hpp"
#include "isostream/proto/transport.hpp"
#include "isostream/server/ack_ledger.hpp"
#include "isostream/server/frame_admission.hpp"
#include "isostream/server/key_ring.hpp"
#include "isostream/server/snapshot_service.hpp"

namespace isostream::server {
namespace {

using Clock = std::chrono::steady_clock;

// A frame as a gateway sends it: [topic][header][payload], real protobuf.
struct WireFrame {
  std::string topic, header, payload;
  InboundMessage message(std::string user = {}, bool authenticated = false) const {
    InboundMessage m;
    m.parts = {topic, header, payload};
    m.parts_seen = 3;
    m.user = std::move(user);
    m.authenticated = authenticated;
    m.roles = kGateway;
    return m;
  }
};

WireFrame frame(const std::string& gateway, std::uint64_t seq, bool in_order = false) {
  proto::SensorFrame f;
  f.gateway_id = gateway;
  f.frame_seq = seq;
  f.in_order = in_order;
  f.box = {{0, 0, 0}, {2, 2, 2}};
  f.samples.assign(8, 1.5f);
  return {proto::frame_topic(gateway), proto::encode_header(proto::make_header(proto::Kind::Frame, 0, 0)),
          proto::encode_frame(f, proto::SampleEncoding::Dense)};
}

struct AdmissionTest : ::testing::Test {
  Metrics metrics;
  FrameAdmission admission{SequencerLimits{}, 1 << 20, metrics, make_json_logger("test", "off")};
  AckLedger acks{16};
  const Index3 dims{4, 4, 4};
  std::uint64_t rejected(Reject r) const { return metrics.frames_rejected[std::size_t(r)]; }
};

TEST_F(AdmissionTest, AnInOrderFrameIsAdmittedAndItsStreamMarkedForAnAck) {
  const auto d = admission.admit(frame("gw", 1).message(), dims, acks, Clock::now());
  ASSERT_TRUE(d.has_value());
  EXPECT_EQ(d->frame.samples.size(), 8u);
  EXPECT_TRUE(acks.due());
  const auto acked = acks.settle(admission.sequencer(), false);
  ASSERT_EQ(acked.size(), 1u);
  EXPECT_EQ(acked[0].gateway_id, "gw");
  EXPECT_EQ(acked[0].durable_frame_seq, 1u);
  EXPECT_FALSE(acks.due());
}

TEST_F(AdmissionTest, ADuplicateIsRefusedByNameButStillAcknowledged) {
  ASSERT_TRUE(admission.admit(frame("gw", 1).message(), dims, acks, Clock::now()));
  (void)acks.settle(admission.sequencer(), false);
  EXPECT_FALSE(admission.admit(frame("gw", 1).message(), dims, acks, Clock::now()));
  EXPECT_EQ(rejected(Reject::Duplicate), 1u);
  // Its gateway learns it was applied already.
  const auto acked = acks.settle(admission.sequencer(), false);
  ASSERT_EQ(acked.size(), 1u);
  EXPECT_EQ(acked[0].frames_applied, 1u);
}

TEST_F(AdmissionTest, AnAuthenticatedSenderWritesOnlyUnderItsOwnName) {
  EXPECT_FALSE(admission.admit(frame("gw-2", 1).message("gw-1", true), dims, acks, Clock::now()));
  EXPECT_EQ(rejected(Reject::Identity), 1u);
  EXPECT_EQ(metrics.auth_failures[std::size_t(AuthSocket::Frames)][std::size_t(AuthFailure::Identity)], 1u);
  EXPECT_TRUE(admission.admit(frame("gw-1", 1).message("gw-1", true), dims, acks, Clock::now()));
  // Without authentication the name is not checked.
  EXPECT_TRUE(admission.admit(frame("gw-3", 1).message("someone", false), dims, acks, Clock::now()));
}

TEST_F(AdmissionTest, AGapOnAnInOrderStreamIsRefusedAndAcknowledgedAsAGap) {
  ASSERT_TRUE(admission.admit(frame("gw", 1, true).message(), dims, acks, Clock::now()));
  (void)acks.settle(admission.sequencer(), false);
  EXPECT_FALSE(admission.admit(frame("gw", 3, true).message(), dims, acks, Clock::now()));
  EXPECT_EQ(rejected(Reject::Gap), 1u);
  const auto acked = acks.settle(admission.sequencer(), false);
  ASSERT_EQ(acked.size(), 1u);
  EXPECT_TRUE(acked[0].gap);
  EXPECT_EQ(acked[0].durable_frame_seq, 1u);
}

TEST_F(AdmissionTest, AFrameOfTheWrongShapeIsRefusedAndMarksNothing) {
  EXPECT_FALSE(admission.admit(frame("gw", 1).message(), Index3{1, 1, 1}, acks, Clock::now()));
  EXPECT_EQ(rejected(Reject::Box), 1u);
  EXPECT_FALSE(acks.due());
}

TEST(AckLedger, AQueryAnswersWhatWasCommittedNotWhatWasApplied) {
  FrameSequencer seq;
  AckLedger acks(16);
  seq.admit("gw", 0, 1, Clock::now());
  acks.mark({"gw", 0});
  EXPECT_EQ(acks.query("gw", 0, true).durable_frame_seq, 0u);  // applied, not settled
  (void)acks.settle(seq, true);
  EXPECT_EQ(acks.query("gw", 0, true).durable_frame_seq, 1u);
  EXPECT_TRUE(acks.query("gw", 0, true).durable);
  acks.forget({"gw", 0});
  EXPECT_TRUE(acks.due());
  (void)acks.settle(seq, true);
  EXPECT_EQ(acks.query("gw", 0, true).durable_frame_seq, 0u);
}

TEST(AckLedger, ResendMarksAreBoundedByTheStreamTable) {
  AckLedger acks(2);
  acks.mark_resend({"a", 0}, false);
  acks.mark_resend({"b", 0}, true);
  acks.mark_resend({"c", 0}, true);  // no room
  FrameSequencer seq;
  const auto acked = acks.settle(seq, false);
  // a and c have no record and no gap; only b, a gap on an unknown stream, is acknowledged as "0".
  ASSERT_EQ(acked.size(), 1u);
  EXPECT_EQ(acked[0].gateway_id, "b");
  EXPECT_EQ(acked[0].durable_frame_seq, 0u);
}

// A transport whose reply queue holds `room` messages per pass (the test
// plays the peer by emptying it), or says the peer is gone.
class ReplyRecorder final : public DaemonTransport {
 public:
  std::size_t room = 1000;
  bool gone = false;
  std::vector<std::string> topics;
  void open() override {}
  WaitResult wait(std::chrono::milliseconds, bool, int, int) override { return {}; }
  std::size_t take_frames(std::size_t, Clock::time_point, const OnMessage&) override { return 0; }
  std::size_t take_requests(std::size_t, const OnMessage&) override { return 0; }
  void publish(std::string_view, const proto::Header&, std::string_view) override {}
  void acknowledge(const proto::Ack&, const proto::Header&) override {}
  ReplyResult reply(const std::string&, std::string_view topic, std::string_view, std::string_view) override {
    if (gone) return ReplyResult::Gone;
    if (room == 0) return ReplyResult::WouldBlock;
    --room;
    topics.emplace_back(topic);
    return ReplyResult::Sent;
  }
  void close_frames() override {}
  void close() override {}
  void reload_access() override {}
  std::string failure() const override { return {}; }
};

BrickCache cache_of(int bricks) {
  BrickCache cache;
  for (int b = 0; b < bricks; ++b) {
    BrickChange c;
    c.brick = b;
    c.coords = {b, 0, 0};
    c.version = 1;
    cache.apply(std::move(c));
  }
  return cache;
}

TEST(SnapshotService, StreamsInfoBricksAndEndInChunks) {
  Metrics metrics;
  SnapshotService s({16, 4, 10000, 30000, 8}, metrics, make_json_logger("test", "off"));
  const BrickCache cache = cache_of(10);
  ReplyRecorder t;
  ASSERT_FALSE(s.open("peer", "", cache, 7, 42, Clock::now()).has_value());
  int passes = 0;
  while (s.busy() && passes < 100) {
    s.pump(t, [] { return std::string("info"); });
    ++passes;
  }
  ASSERT_GE(t.topics.size(), 2u);
  EXPECT_EQ(t.topics.front(), proto::kInfoTopic);
  EXPECT_EQ(t.topics.back(), proto::kSnapshotEndTopic);
  EXPECT_EQ(t.topics.size(), 12u);  // GridInfo, 10 bricks, SnapshotEnd
  EXPECT_GE(passes, 3);             // 4 messages a pass
  EXPECT_EQ(metrics.snapshots_served, 1u);
}

TEST(SnapshotService, APeerThatTakesNothingLosesItsSnapshotAndIsToldBusy) {
  Metrics metrics;
  SnapshotService s({16, 64, 0, 30000, 8}, metrics, make_json_logger("test", "off"));
  const BrickCache cache = cache_of(3);
  ReplyRecorder t;
  t.room = 0;
  ASSERT_FALSE(s.open("slow", "", cache, 1, 1, Clock::now()).has_value());
  s.pump(t, [] { return std::string("info"); });
  EXPECT_FALSE(s.busy());
  EXPECT_EQ(metrics.snapshots_dropped, 1u);
  const auto again = s.open("slow", "", cache, 1, 1, Clock::now());
  ASSERT_TRUE(again.has_value());
  EXPECT_GE(again->retry_after_ms, 200);
  EXPECT_FALSE(s.open("other", "", cache, 1, 1, Clock::now()).has_value());  // others are served
}

TEST(SnapshotService, MoreThanTheLimitAtOnceIsBusy) {
  Metrics metrics;
  SnapshotService s({2, 64, 10000, 30000, 8}, metrics, make_json_logger("test", "off"));
  const BrickCache cache = cache_of(1);
  EXPECT_FALSE(s.open("a", "", cache, 1, 1, Clock::now()).has_value());
  EXPECT_FALSE(s.open("b", "", cache, 1, 1, Clock::now()).has_value());
  EXPECT_TRUE(s.open("c", "", cache, 1, 1, Clock::now()).has_value());
  EXPECT_FALSE(s.open("a", "", cache, 1, 1, Clock::now()).has_value());  // its own restarts
  EXPECT_EQ(metrics.snapshots_busy, 1u);
}

}  // namespace
}  // namespace isostream::server
