// The daemon's frame path without sockets: decode_frame on message parts,
// the FrameSequencer's order policy, and the PublishPacer's token bucket.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>

#include "isostream.pb.h"
#include "isostream/proto/codec.hpp"
#include "isostream/proto/transport.hpp"
#include "isostream/server/frame_decoder.hpp"
#include "isostream/server/frame_sequencer.hpp"
#include "isostream/server/publish_pacer.hpp"

namespace isostream {
namespace {

using server::Reject;
namespace v1 = ::isostream::v1;
using namespace std::chrono_literals;

struct Msg {
  std::vector<std::string> parts;
  std::vector<std::string_view> views() const { return {parts.begin(), parts.end()}; }
};

Msg frame_msg(const std::string& gateway, PointBox box, float value = 1) {
  proto::SensorFrame f;
  f.gateway_id = gateway;
  f.frame_seq = 1;
  f.box = box;
  f.samples.assign(box.count(), value);
  return {{proto::frame_topic(gateway), proto::encode_header(proto::make_header(proto::Kind::Frame, 0, 0)),
           proto::encode_frame(f)}};
}

Reject reason(const Msg& m, std::size_t seen = 0) {
  auto r = server::decode_frame(m.views(), seen ? seen : m.parts.size(), {10, 10, 10}, 1 << 16);
  if (auto* rej = std::get_if<server::Rejection>(&r)) return rej->reason;
  ADD_FAILURE() << "accepted";
  return Reject::Frames;
}

TEST(FrameDecoder, AcceptsAValidFrameAndReportsItsSamples) {
  const Msg m = frame_msg("gw", {{1, 2, 3}, {2, 2, 2}}, 4.5f);
  auto r = server::decode_frame(m.views(), 3, {10, 10, 10}, 1 << 16);
  ASSERT_TRUE(std::holds_alternative<server::DecodedFrame>(r));
  const auto& d = std::get<server::DecodedFrame>(r);
  EXPECT_EQ(d.frame.box.lo, (Index3{1, 2, 3}));
  EXPECT_EQ(d.frame.samples.size(), 8u);
  EXPECT_EQ(d.frame.samples[7], 4.5f);
  EXPECT_GT(d.sent_unix_ns, 0u);
}

// The decoder's promise to the grid: every sample it passes on is finite
// within the bound or NaN. Infinities (a dropout by the protocol) and
// samples beyond the bound (also counted) become NaN; the rest are kept bit
// for bit. Our own encoder never sends an infinity (dense frames mark it
// invalid, sparse ones leave it out), so the frames here are forged as a
// hostile gateway would: dense without valid bits, sparse listing every value.
TEST(FrameDecoder, InfinitiesAndHugeSamplesArriveAsDropouts) {
  const float inf = std::numeric_limits<float>::infinity();
  const std::vector<float> sent = {1.5f, inf, -inf, 2e30f, -1e30f, -0.0f, 1e-45f, std::nanf("")};
  for (bool dense : {true, false}) {
    v1::SensorFrame m;
    m.set_gateway_id("gw");
    m.set_frame_seq(1);
    auto* b = m.mutable_box();
    b->set_nx(2);
    b->set_ny(2);
    b->set_nz(2);
    if (dense) {
      std::string raw(sent.size() * 4, '\0');
      std::memcpy(raw.data(), sent.data(), raw.size());
      m.mutable_dense()->set_values_f32le(raw);
    } else {
      for (std::size_t i = 0; i < sent.size(); ++i) {
        m.mutable_sparse()->add_index_delta(i == 0 ? 0 : 1);
        m.mutable_sparse()->add_value(sent[i]);
      }
    }
    const Msg msg{{proto::frame_topic("gw"), proto::encode_header(proto::make_header(proto::Kind::Frame, 0, 0)),
                   m.SerializeAsString()}};
    auto r = server::decode_frame(msg.views(), 3, {10, 10, 10}, 1 << 16);
    ASSERT_TRUE(std::holds_alternative<server::DecodedFrame>(r)) << dense;
    const auto& d = std::get<server::DecodedFrame>(r);
    ASSERT_EQ(d.frame.samples.size(), sent.size());
    for (std::size_t i = 0; i < sent.size(); ++i) {
      const float got = d.frame.samples[i], want = sent[i];
      if (std::isfinite(want) && std::fabs(want) <= server::kMaxSampleMagnitude)
        EXPECT_EQ(std::memcmp(&got, &want, sizeof got), 0) << dense << " sample " << i;
      else
        EXPECT_TRUE(std::isnan(got)) << dense << " sample " << i << " = " << got;
    }
    EXPECT_EQ(d.out_of_range, 1u) << dense;  // 2e30 only: infinities are dropouts, not readings out of range
  }
}

TEST(FrameDecoder, EveryMessageFaultHasItsReason) {
  Msg m = frame_msg("gw", {{0, 0, 0}, {2, 2, 2}});
  EXPECT_EQ(reason(m, 9), Reject::Frames);  // more parts than kept
  Msg two{{m.parts[0], m.parts[1]}};
  EXPECT_EQ(reason(two), Reject::Frames);
  Msg big = m;
  big.parts[2] = std::string(1 << 17, 'x');
  EXPECT_EQ(reason(big), Reject::Oversize);
  Msg hdr = m;
  hdr.parts[1] = "\xff\xff";
  EXPECT_EQ(reason(hdr), Reject::Header);
  Msg kind = m;
  kind.parts[1] = proto::encode_header(proto::make_header(proto::Kind::Control, 0, 0));
  EXPECT_EQ(reason(kind), Reject::Kind);
  Msg pay = m;
  pay.parts[2] = "\x0a\xff\x01";
  EXPECT_EQ(reason(pay), Reject::Payload);
  EXPECT_EQ(reason(frame_msg("gw", {{9, 0, 0}, {2, 1, 1}})), Reject::Box);  // 9 + 2 > 10
  Msg topic = m;
  topic.parts[0] = "F/other";
  EXPECT_EQ(reason(topic), Reject::Topic);
  EXPECT_EQ(reason(frame_msg(std::string(65, 'a'), {{0, 0, 0}, {1, 1, 1}})), Reject::Identity);
  EXPECT_EQ(reason(frame_msg("tab\there", {{0, 0, 0}, {1, 1, 1}})), Reject::Identity);
  const Msg longest = frame_msg(std::string(64, 'a'), {{0, 0, 0}, {1, 1, 1}});
  EXPECT_TRUE(std::holds_alternative<server::DecodedFrame>(server::decode_frame(longest.views(), 3, {10, 10, 10}, 1 << 16)));
}

TEST(FrameDecoder, PrintablePrefixBoundsPeerBytes) {
  const std::string s = server::printable_prefix(std::string(4 << 20, '\x01'));
  EXPECT_LT(s.size(), 100u);
  EXPECT_EQ(s.find('\x01'), std::string::npos);
}

TEST(FrameSequencer, AcceptsForwardRejectsRepeatsOldZeroAndHugeJumps) {
  server::FrameSequencer s({16, 100, 600s});
  const auto t = server::FrameSequencer::Clock::now();
  EXPECT_EQ(s.admit("a", 0, 0, t).reject, Reject::Seq);
  auto v = s.admit("a", 0, 5, t);  // a stream may start anywhere
  EXPECT_FALSE(v.reject);
  EXPECT_TRUE(v.new_stream);
  EXPECT_EQ(s.admit("a", 0, 5, t).reject, Reject::Duplicate);
  EXPECT_EQ(s.admit("a", 0, 4, t).reject, Reject::Stale);
  v = s.admit("a", 0, 9, t);
  EXPECT_FALSE(v.reject);
  EXPECT_EQ(v.lost, 3u);
  EXPECT_EQ(s.admit("a", 0, 9 + 101, t).reject, Reject::SeqJump);
  EXPECT_FALSE(s.admit("a", 0, 9 + 100, t).reject);  // the jump did not lock the stream out
  EXPECT_FALSE(s.admit("a", 1, 1, t).reject);        // another array is another stream
  EXPECT_EQ(s.streams(), 2u);
  EXPECT_EQ(s.admit("a", 0, std::numeric_limits<std::uint64_t>::max(), t).reject, Reject::SeqJump);
}

TEST(FrameSequencer, TableIsBoundedAndIdleStreamsExpire) {
  server::FrameSequencer s({4, 1000, 60s});
  const auto t = server::FrameSequencer::Clock::now();
  for (int i = 0; i < 4; ++i) EXPECT_FALSE(s.admit("g" + std::to_string(i), 0, 1, t).reject);
  EXPECT_EQ(s.admit("late", 0, 1, t + 1s).reject, Reject::Gateways);
  EXPECT_FALSE(s.admit("g0", 0, 2, t + 30s).reject);  // g0 stays active
  // A minute later the three idle ones are gone and new streams fit.
  EXPECT_FALSE(s.admit("late", 0, 1, t + 61s).reject);
  EXPECT_EQ(s.expired(), 3u);
  EXPECT_EQ(s.streams(), 2u);
  EXPECT_FALSE(s.admit("g0", 0, 3, t + 62s).reject);  // g0 kept its seq
  EXPECT_EQ(s.admit("g0", 0, 3, t + 62s).reject, Reject::Duplicate);
}

TEST(FrameSequencer, InOrderStreamsTakeOnlyTheNextFrameAndCountWhatTheyApplied) {
  server::FrameSequencer s({16, 100, 600s});
  const auto t = server::FrameSequencer::Clock::now();
  EXPECT_FALSE(s.admit("a", 0, 1, t, true).reject);
  EXPECT_FALSE(s.admit("a", 0, 2, t, true).reject);
  EXPECT_EQ(s.admit("a", 0, 4, t, true).reject, Reject::Gap);  // 3 was lost: 4 waits for its resend
  EXPECT_EQ(s.admit("a", 0, 2, t, true).reject, Reject::Duplicate);
  EXPECT_FALSE(s.admit("a", 0, 3, t, true).reject);
  EXPECT_FALSE(s.admit("a", 0, 4, t, true).reject);
  EXPECT_EQ(s.record("a", 0).last_seq, 4u);
  EXPECT_EQ(s.record("a", 0).applied, 4u);  // each once
  // The same stream without the flag may jump (fire and forget).
  EXPECT_FALSE(s.admit("a", 0, 10, t).reject);
  EXPECT_EQ(s.record("a", 0).applied, 5u);
  EXPECT_EQ(s.record("nobody", 0).last_seq, 0u);
  // A restored stream continues where it stood.
  s.restore("b", 2, {500, 480}, t);
  EXPECT_EQ(s.admit("b", 2, 500, t, true).reject, Reject::Duplicate);
  EXPECT_FALSE(s.admit("b", 2, 501, t, true).reject);
  EXPECT_EQ(s.record("b", 2).applied, 481u);
}

// Two live senders of one stream (one gateway id run twice): the second's
// frames are refused as shared while the first keeps sending; a sender that
// fell silent for the window is succeeded (a restarted gateway); frames
// without a sender id are not checked.
TEST(FrameSequencer, ASecondLiveSenderIsRefusedAndASilentOneIsSucceeded) {
  server::FrameSequencer s({16, 100, 600s, 3000ms});
  const auto t = server::FrameSequencer::Clock::now();
  const std::uint64_t a = 0xA, b = 0xB;
  EXPECT_FALSE(s.admit("g", 0, 1, t, true, a).reject);
  auto v = s.admit("g", 0, 1, t + 10ms, true, b);
  EXPECT_EQ(v.reject, Reject::Shared);
  EXPECT_EQ(v.owner, a);
  EXPECT_EQ(s.admit("g", 0, 2, t + 20ms, true, b).reject, Reject::Shared) << "not even the next seq";
  EXPECT_FALSE(s.admit("g", 0, 2, t + 2s, true, a).reject);
  EXPECT_EQ(s.admit("g", 0, 3, t + 4s, true, b).reject, Reject::Shared) << "a seen 2 s ago: still live";
  EXPECT_EQ(s.record("g", 0).sender, a);
  EXPECT_EQ(s.record("g", 0).applied, 2u);
  // a falls silent (a duplicate resend still counts as a sign of life).
  EXPECT_EQ(s.admit("g", 0, 2, t + 3s, true, a).reject, Reject::Duplicate);
  EXPECT_EQ(s.admit("g", 0, 3, t + 5500ms, true, b).reject, Reject::Shared);
  EXPECT_FALSE(s.admit("g", 0, 3, t + 6500ms, true, b).reject) << "a silent for the window: b takes over";
  EXPECT_EQ(s.record("g", 0).sender, b);
  EXPECT_EQ(s.admit("g", 0, 4, t + 6600ms, true, a).reject, Reject::Shared) << "now a is the second";
  EXPECT_EQ(s.admit("g", 0, 4, t + 6600ms, true, 0).reject, Reject::Shared) << "no sender id: another sender";
  EXPECT_FALSE(s.admit("h", 0, 1, t, true, 0).reject);
  EXPECT_FALSE(s.admit("h", 0, 2, t, true, 0).reject) << "a stream without sender ids is not checked";
  EXPECT_FALSE(s.admit("g", 0, 4, t + 6600ms, true, b).reject);
  // A third sender after b's silence whose seqs the stream has passed is not
  // a restart: refused as shared, and b keeps the stream.
  EXPECT_EQ(s.admit("g", 0, 2, t + 20s, true, 0xC).reject, Reject::Shared);
  EXPECT_EQ(s.record("g", 0).sender, b);
  EXPECT_FALSE(s.admit("g", 0, 5, t + 20s, true, 0xC).reject) << "the next seq: a restart, taken over";
  EXPECT_EQ(s.record("g", 0).sender, 0xCu);
}

TEST(FrameSequencer, AnInOrderStreamWithNoRecordStartsAtOne) {
  // A daemon that died before committing frames 1..700 leaves no record;
  // the gateway's next frame, 701, must wait for 1..700 to be resent
  // instead of starting the stream there and losing them.
  server::FrameSequencer s({16, 100, 600s});
  const auto t = server::FrameSequencer::Clock::now();
  const auto v = s.admit("g", 0, 701, t, true);
  EXPECT_EQ(v.reject, Reject::Gap);
  EXPECT_EQ(v.last, 0u);
  EXPECT_EQ(s.streams(), 0u);  // refused frames make no record
  EXPECT_FALSE(s.admit("g", 0, 1, t, true).reject);
  EXPECT_EQ(s.record("g", 0).applied, 1u);
  // A sender that knows it was forgotten re-opens at its own seq without the flag.
  EXPECT_FALSE(s.admit("h", 0, 5001, t, false).reject);
  EXPECT_FALSE(s.admit("h", 0, 5002, t, true).reject);
  EXPECT_EQ(s.record("h", 0).applied, 2u);
}

TEST(PublishPacer, BurstsOfTwoThenAboutOnePerTick) {
  using C = server::PublishPacer::Clock;
  const auto t = C::now();
  server::PublishPacer p(10ms, 2, t);
  EXPECT_TRUE(p.try_take(t));
  EXPECT_TRUE(p.try_take(t));
  EXPECT_FALSE(p.try_take(t));
  EXPECT_EQ(p.wait(t), std::chrono::duration_cast<C::duration>(8ms));  // a tick / kHeadroom
  EXPECT_FALSE(p.try_take(t + 5ms));
  EXPECT_TRUE(p.try_take(t + p.wait(t + 5ms) + 5ms));
  EXPECT_FALSE(p.try_take(t + 8ms));
  // A long pause refills to the burst, not beyond.
  EXPECT_TRUE(p.try_take(t + 1s));
  EXPECT_TRUE(p.try_take(t + 1s));
  EXPECT_FALSE(p.try_take(t + 1s));
  // A flood gets at most kHeadroom publishes per tick.
  int taken = 0;
  for (auto now = t + 1s; now < t + 2s; now += 100us) taken += p.try_take(now);
  EXPECT_LE(taken, int(100 * server::PublishPacer::kHeadroom) + 1);
  EXPECT_GE(taken, 100);
  server::PublishPacer unpaced(0ms, 2, t);
  for (int i = 0; i < 10; ++i) EXPECT_TRUE(unpaced.try_take(t));
}

// A stream of exactly one frame per tick whose bucket was emptied at the
// start (the bench saw three publishes in 3 ms before its first frame) is
// published late at first, then on arrival: it catches up. A bucket
// refilled at exactly one per tick kept it a whole tick late for ever (the
// 10 ms median of `isostream-bench --sections e2e` at --tick-ms 10).
TEST(PublishPacer, AStreamAtOneFramePerTickCatchesUpAfterABurst) {
  using C = server::PublishPacer::Clock;
  const auto t = C::now();
  server::PublishPacer p(10ms, 2, t);
  while (p.try_take(t)) {
  }
  std::vector<C::duration> late;
  for (int k = 0; k < 20; ++k) {
    const auto arrival = t + k * 10ms + 100us;
    const auto published = arrival + p.wait(arrival);
    ASSERT_TRUE(p.try_take(published));
    late.push_back(published - arrival);
  }
  EXPECT_GT(late[0], 5ms) << "the empty bucket makes the first frame wait";
  for (int k = 6; k < 20; ++k) EXPECT_EQ(late[std::size_t(k)], C::duration::zero()) << "frame " << k;
}

}  // namespace
}  // namespace isostream
