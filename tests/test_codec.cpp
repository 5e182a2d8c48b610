// proto/'s codec both ways: every field of every message survives
// encode -> decode, dense and sparse frames decode to the same samples, and
// malformed bytes give the documented fault (checked against independently
// forged protobuf messages, so the codec is not only tested against itself).
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "isostream.pb.h"
#include "isostream/proto/codec.hpp"
#include "isostream/proto/transport.hpp"

namespace isostream {
namespace {

namespace v1 = ::isostream::v1;
using proto::Fault;

template <class F> Fault fault_of(F&& f) {
  try {
    f();
  } catch (const proto::DecodeError& e) {
    return e.fault;
  }
  ADD_FAILURE() << "no DecodeError";
  return Fault::Header;
}

bool same_bits(float a, float b) { return std::memcmp(&a, &b, 4) == 0; }

proto::SensorFrame sample_frame(double dropout) {
  proto::SensorFrame f;
  f.gateway_id = "gw-7";
  f.array_id = 3;
  f.frame_seq = 123456789012ull;
  f.capture_unix_ns = 1'700'000'000'000'000'123ull;
  f.box = {{5, 6, 7}, {4, 3, 2}};
  for (std::size_t i = 0; i < f.box.count(); ++i)
    f.samples.push_back(std::fmod(double(i) * 0.618, 1.0) < dropout ? std::numeric_limits<float>::quiet_NaN()
                                                                    : float(i) * 1.25f - 3.0f);
  return f;
}

TEST(Codec, HeaderRoundTripsAndChecksSchemaAndKind) {
  proto::Header h{proto::kSchema, 0xFEDCBA9876543210ull, 42, 99, proto::Kind::Brick};
  const proto::Header d = proto::decode_header(proto::encode_header(h));
  EXPECT_EQ(d.epoch, h.epoch);
  EXPECT_EQ(d.seq, h.seq);
  EXPECT_EQ(d.sent_unix_ns, h.sent_unix_ns);
  EXPECT_EQ(d.kind, h.kind);
  EXPECT_EQ(fault_of([&] { proto::decode_header(proto::encode_header(h), proto::Kind::Frame); }), Fault::Kind);
  h.schema = 2;
  EXPECT_EQ(fault_of([&] { proto::decode_header(proto::encode_header(h)); }), Fault::Schema);
  EXPECT_EQ(fault_of([] { proto::decode_header(std::string("\xff\xff\xff", 3)); }), Fault::Header);
  // A header without a schema field is schema 0: refused.
  EXPECT_EQ(fault_of([] { proto::decode_header(""); }), Fault::Schema);
}

TEST(Codec, FramesRoundTripDenseAndSparseWithEveryField) {
  for (double dropout : {0.0, 0.3, 0.9}) {
    for (auto enc : {proto::SampleEncoding::Dense, proto::SampleEncoding::Sparse, proto::SampleEncoding::Auto}) {
      const proto::SensorFrame f = sample_frame(dropout);
      const proto::SensorFrame d = proto::decode_frame(proto::encode_frame(f, enc));
      EXPECT_EQ(d.gateway_id, f.gateway_id);
      EXPECT_EQ(d.array_id, f.array_id);
      EXPECT_EQ(d.frame_seq, f.frame_seq);
      EXPECT_EQ(d.capture_unix_ns, f.capture_unix_ns);
      EXPECT_EQ(d.box.lo, f.box.lo);
      EXPECT_EQ(d.box.size, f.box.size);
      ASSERT_EQ(d.samples.size(), f.samples.size());
      for (std::size_t i = 0; i < f.samples.size(); ++i) {
        if (std::isnan(f.samples[i])) EXPECT_TRUE(std::isnan(d.samples[i])) << i;
        else EXPECT_TRUE(same_bits(d.samples[i], f.samples[i])) << i;
      }
    }
  }
  // Auto picks the smaller encoding.
  const auto mostly_gone = sample_frame(0.9), full = sample_frame(0);
  v1::SensorFrame m;
  ASSERT_TRUE(m.ParseFromString(proto::encode_frame(mostly_gone)));
  EXPECT_TRUE(m.has_sparse());
  ASSERT_TRUE(m.ParseFromString(proto::encode_frame(full)));
  EXPECT_TRUE(m.has_dense());
  EXPECT_TRUE(m.dense().valid_bits().empty());  // all valid: no bits sent
}

TEST(Codec, InfinitiesAreSentAsDropouts) {
  proto::SensorFrame f = sample_frame(0);
  f.samples[1] = std::numeric_limits<float>::infinity();
  for (auto enc : {proto::SampleEncoding::Dense, proto::SampleEncoding::Sparse}) {
    const auto d = proto::decode_frame(proto::encode_frame(f, enc));
    EXPECT_FALSE(std::isfinite(d.samples[1]));
    v1::SensorFrame m;
    ASSERT_TRUE(m.ParseFromString(proto::encode_frame(f, enc)));
    if (m.has_dense()) EXPECT_FALSE((std::uint8_t(m.dense().valid_bits()[0]) >> 1) & 1);
    else EXPECT_EQ(m.sparse().value_size(), int(f.samples.size()) - 1);
  }
}

v1::SensorFrame forged_frame() {
  v1::SensorFrame m;
  m.set_gateway_id("g");
  m.set_frame_seq(1);
  auto* b = m.mutable_box();
  b->set_nx(2); b->set_ny(2); b->set_nz(2);
  m.mutable_dense()->set_values_f32le(std::string(32, '\0'));
  return m;
}

TEST(Codec, MalformedFramesGiveTheirFault) {
  EXPECT_EQ(fault_of([] { proto::decode_frame(std::string("\x0a\xff\x01", 3)); }), Fault::Payload);
  auto m = forged_frame();
  m.mutable_dense()->set_values_f32le(std::string(28, '\0'));
  EXPECT_EQ(fault_of([&] { proto::decode_frame(m.SerializeAsString()); }), Fault::Count);
  m = forged_frame();
  m.mutable_dense()->set_valid_bits(std::string(2, '\xff'));
  EXPECT_EQ(fault_of([&] { proto::decode_frame(m.SerializeAsString()); }), Fault::Count);
  m = forged_frame();
  m.clear_dense();
  EXPECT_EQ(fault_of([&] { proto::decode_frame(m.SerializeAsString()); }), Fault::Count);  // no samples at all
  m.mutable_sparse()->add_index_delta(3);
  m.mutable_sparse()->add_value(1);
  m.mutable_sparse()->add_index_delta(0);
  m.mutable_sparse()->add_value(1);
  EXPECT_EQ(fault_of([&] { proto::decode_frame(m.SerializeAsString()); }), Fault::Index);  // not increasing
  m.mutable_sparse()->set_index_delta(1, 5);
  EXPECT_EQ(fault_of([&] { proto::decode_frame(m.SerializeAsString()); }), Fault::Index);  // 8 is outside
  m.mutable_sparse()->add_value(2);
  EXPECT_EQ(fault_of([&] { proto::decode_frame(m.SerializeAsString()); }), Fault::Count);  // 2 indices, 3 values
  // A box coordinate beyond 32 bits is refused, not truncated.
  m = forged_frame();
  m.mutable_box()->set_x0(std::uint64_t(1) << 32);
  EXPECT_EQ(fault_of([&] { proto::decode_frame(m.SerializeAsString()); }), Fault::Range);
  m = forged_frame();
  m.mutable_box()->set_nz(0);
  EXPECT_EQ(fault_of([&] { proto::decode_frame(m.SerializeAsString()); }), Fault::Range);
  // A tiny sparse message naming a huge box is refused before allocating it.
  m = forged_frame();
  m.clear_dense();
  m.mutable_box()->set_nx(1 << 20); m.mutable_box()->set_ny(1 << 20); m.mutable_box()->set_nz(1 << 20);
  m.mutable_sparse()->add_index_delta(0);
  m.mutable_sparse()->add_value(1);
  EXPECT_EQ(fault_of([&] { proto::decode_frame(m.SerializeAsString()); }), Fault::Range);
}

proto::BrickMessage sample_brick() {
  proto::BrickMessage b;
  b.coords = {3, -1, 7};
  b.version = 9;
  b.mesh.keys = {10, 11, 12, 13};
  b.mesh.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1.5f}};
  b.mesh.normals = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {0, 0, 0}};
  b.mesh.triangles = {0, 1, 2, 1, 2, 3};
  b.mesh.flags = {0, kVertexInferred, 0, kVertexInferred};
  return b;
}

TEST(Codec, BricksRoundTripAndMatchAnIndependentDecode) {
  const proto::BrickMessage b = sample_brick();
  const std::string bytes = proto::encode_brick(b);
  const proto::BrickMessage d = proto::decode_brick(bytes);
  EXPECT_EQ(d.coords, b.coords);
  EXPECT_EQ(d.version, b.version);
  EXPECT_FALSE(d.removed);
  EXPECT_EQ(d.mesh.keys, b.mesh.keys);
  EXPECT_EQ(d.mesh.triangles, b.mesh.triangles);
  EXPECT_EQ(d.mesh.flags, b.mesh.flags);
  ASSERT_EQ(d.mesh.positions.size(), 4u);
  for (std::size_t i = 0; i < 4; ++i) {
    EXPECT_EQ(d.mesh.positions[i].z, b.mesh.positions[i].z);
    EXPECT_EQ(d.mesh.normals[i].y, b.mesh.normals[i].y);
  }
  // The documented layout: little-endian arrays in the named fields.
  v1::BrickMesh m;
  ASSERT_TRUE(m.ParseFromString(bytes));
  EXPECT_EQ(m.bx(), 3);
  EXPECT_EQ(m.by(), -1);
  EXPECT_EQ(m.positions_f32le().size(), 4u * 12);
  EXPECT_EQ(m.keys_u64le().size(), 4u * 8);
  std::uint64_t k3;
  std::memcpy(&k3, m.keys_u64le().data() + 24, 8);
  EXPECT_EQ(k3, 13u);
  EXPECT_EQ(m.vertex_flags(), std::string("\0\1\0\1", 4));
  // No vertex flagged: the field is left empty (and decodes as no flags).
  proto::BrickMessage plain = b;
  plain.mesh.flags.assign(4, 0);
  ASSERT_TRUE(m.ParseFromString(proto::encode_brick(plain)));
  EXPECT_TRUE(m.vertex_flags().empty());
  EXPECT_TRUE(proto::decode_brick(proto::encode_brick(plain)).mesh.flags.empty());
  proto::BrickMessage r;
  r.coords = {1, 2, 3};
  r.version = 4;
  r.removed = true;
  const auto dr = proto::decode_brick(proto::encode_brick(r));
  EXPECT_TRUE(dr.removed);
  EXPECT_EQ(dr.mesh.vertex_count(), 0u);
}

TEST(Codec, MalformedBricksGiveTheirFault) {
  auto forge = [](auto&& edit) {
    v1::BrickMesh m;
    ASSERT_TRUE(m.ParseFromString(proto::encode_brick(sample_brick())));
    edit(m);
    return m.SerializeAsString();
  };
  std::string s;
  auto check = [&](Fault f, auto&& edit) {
    v1::BrickMesh m;
    ASSERT_TRUE(m.ParseFromString(proto::encode_brick(sample_brick())));
    edit(m);
    s = m.SerializeAsString();
    EXPECT_EQ(fault_of([&] { proto::decode_brick(s); }), f);
  };
  (void)forge;
  check(Fault::Count, [](v1::BrickMesh& m) { m.mutable_positions_f32le()->pop_back(); });
  check(Fault::Count, [](v1::BrickMesh& m) { m.mutable_keys_u64le()->resize(24); });
  check(Fault::Count, [](v1::BrickMesh& m) { m.mutable_indices_u32le()->resize(20); });
  check(Fault::Count, [](v1::BrickMesh& m) { m.mutable_vertex_flags()->resize(3); });
  check(Fault::Index, [](v1::BrickMesh& m) { (*m.mutable_indices_u32le())[0] = 9; });
  check(Fault::Range, [](v1::BrickMesh& m) {
    const float inf = std::numeric_limits<float>::infinity();
    std::memcpy(m.mutable_positions_f32le()->data() + 4, &inf, 4);
  });
  check(Fault::Range, [](v1::BrickMesh& m) {
    const float nan = std::numeric_limits<float>::quiet_NaN();
    std::memcpy(m.mutable_normals_f32le()->data(), &nan, 4);
  });
  EXPECT_EQ(fault_of([] { proto::decode_brick(std::string("\x32\xff", 2)); }), Fault::Payload);
}

TEST(Codec, SmallMessagesRoundTrip) {
  proto::GridInfo g;
  g.dims = {10, 20, 30};
  g.spacing = {0.5, 1, 2};
  g.origin = {-1, 0, 3.25};
  g.isovalue = 0.75f;
  g.estimator = Estimator::Lsn;
  g.brick_size = 16;
  g.epoch = 77;
  g.missing = MissingPolicy::Hold;
  g.estimate_radius = 3;
  g.hold_ms = 2500;
  const auto dg = proto::decode_grid_info(proto::encode_grid_info(g));
  EXPECT_EQ(dg.dims, g.dims);
  EXPECT_EQ(dg.spacing, g.spacing);
  EXPECT_EQ(dg.origin, g.origin);
  EXPECT_EQ(dg.isovalue, g.isovalue);
  EXPECT_EQ(dg.estimator, g.estimator);
  EXPECT_EQ(dg.brick_size, 16);
  EXPECT_EQ(dg.epoch, 77u);
  EXPECT_EQ(dg.missing, MissingPolicy::Hold);
  EXPECT_EQ(dg.estimate_radius, 3);
  EXPECT_EQ(dg.hold_ms, 2500);
  v1::GridInfo bad;
  bad.add_dims(3);
  EXPECT_EQ(fault_of([&] { proto::decode_grid_info(bad.SerializeAsString()); }), Fault::Count);

  const auto hb = proto::decode_heartbeat(proto::encode_heartbeat({5, 6}));
  EXPECT_EQ(hb.seq, 5u);
  EXPECT_EQ(hb.bricks, 6u);
  EXPECT_EQ(proto::decode_snapshot_request(proto::encode_snapshot_request({"M/00/0"})).prefix, "M/00/0");
  const auto end = proto::decode_snapshot_end(proto::encode_snapshot_end({8, 9, 10}));
  EXPECT_EQ(end.seq, 8u);
  EXPECT_EQ(end.epoch, 9u);
  EXPECT_EQ(end.bricks, 10u);

  proto::Control c;
  EXPECT_FALSE(proto::decode_control(proto::encode_control(c)).isovalue);
  EXPECT_FALSE(proto::decode_control(proto::encode_control(c)).estimator);
  c.isovalue = 0.0f;  // present even when zero
  c.estimator = Estimator::EdgeTrilinear;
  const auto dc = proto::decode_control(proto::encode_control(c));
  ASSERT_TRUE(dc.isovalue);
  EXPECT_EQ(*dc.isovalue, 0.0f);
  EXPECT_EQ(dc.estimator, Estimator::EdgeTrilinear);
  v1::Control unknown;
  unknown.set_estimator(v1::Estimator(42));
  EXPECT_EQ(fault_of([&] { proto::decode_control(unknown.SerializeAsString()); }), Fault::Range);
  // Also found by fuzzing: libprotobuf logged an ERROR line to stderr for
  // each string with invalid UTF-8 it parsed, one per hostile message.
  v1::StreamQuery q;
  q.set_gateway_id("ok");
  std::string bad_utf8 = q.SerializeAsString();
  bad_utf8.back() = '\xff';
  testing::internal::CaptureStderr();
  EXPECT_EQ(fault_of([&] { proto::decode_stream_query(bad_utf8); }), Fault::Payload);
  EXPECT_EQ(testing::internal::GetCapturedStderr(), "");
  // What fuzz_wire_decoders found: Control{isovalue = NaN, estimator = 2}
  // decoded as valid. Non-finite floats are refused by the codec.
  const std::string found("\x0d\x00\x00\xc0\x7f\x30\x02", 7);
  EXPECT_EQ(fault_of([&] { proto::decode_control(found); }), Fault::Range);
  c.isovalue = std::numeric_limits<float>::infinity();
  EXPECT_EQ(fault_of([&] { proto::decode_control(proto::encode_control(c)); }), Fault::Range);
  proto::GridInfo nonfinite;
  nonfinite.dims = {8, 8, 8};
  nonfinite.isovalue = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(fault_of([&] { proto::decode_grid_info(proto::encode_grid_info(nonfinite)); }), Fault::Range);
  nonfinite.isovalue = 0;
  nonfinite.spacing[1] = std::numeric_limits<double>::infinity();
  EXPECT_EQ(fault_of([&] { proto::decode_grid_info(proto::encode_grid_info(nonfinite)); }), Fault::Range);

  const auto r = proto::decode_control_reply(proto::encode_control_reply({true, "x", 11}));
  EXPECT_TRUE(r.ok);
  EXPECT_EQ(r.error, "x");
  EXPECT_EQ(r.epoch, 11u);
  EXPECT_EQ(proto::decode_request_error(proto::encode_request_error({"why"})).error, "why");
}

TEST(Transport, BrickTopicsAreMortonOctalMostSignificantLevelFirst) {
  EXPECT_EQ(proto::brick_topic({0, 0, 0}), "M/00/000000000000000000000");
  EXPECT_EQ(proto::brick_topic({1, 0, 0}), "M/00/000000000000000000001");  // bit 0 of a digit: x
  EXPECT_EQ(proto::brick_topic({0, 1, 0}), "M/00/000000000000000000002");  // bit 1: y
  EXPECT_EQ(proto::brick_topic({0, 0, 1}), "M/00/000000000000000000004");  // bit 2: z
  EXPECT_EQ(proto::brick_topic({2, 0, 3}), "M/00/000000000000000000054");  // level 1 (x,z) then level 0 (z)
  EXPECT_EQ(proto::frame_topic("gw"), "F/gw");
}

}  // namespace
}  // namespace isostream
