// codec.cpp: protobuf <-> messages.hpp (see codec.hpp). The only file of the
// project, with transport.cpp, that includes the generated isostream.pb.h.
#include "isostream/proto/codec.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>

#include <google/protobuf/stubs/logging.h>

#include "isostream.pb.h"

namespace isostream::proto {

namespace v1 = ::isostream::v1;

std::string_view fault_name(Fault f) {
  switch (f) {
    case Fault::Header: return "header";
    case Fault::Schema: return "schema";
    case Fault::Kind: return "kind";
    case Fault::Payload: return "payload";
    case Fault::Count: return "count";
    case Fault::Index: return "index";
    case Fault::Range: return "range";
  }
  return "?";
}

namespace {

template <class M> void parse(M& m, std::string_view bytes, const char* what) {
  // libprotobuf writes an ERROR line to stderr for every string field with
  // invalid UTF-8 it parses (found by fuzzing): one per hostile message,
  // past the daemon's rate-limited log. The failure is reported as a
  // DecodeError instead, which callers count and log with a bound.
  google::protobuf::LogSilencer quiet;
  if (bytes.size() > std::size_t(std::numeric_limits<int>::max()) || !m.ParseFromArray(bytes.data(), int(bytes.size())))
    throw DecodeError(Fault::Payload, std::string(what) + " does not parse");
}

template <class T> std::string pack(const std::vector<T>& v) {
  return std::string(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
}
template <class T> std::vector<T> unpack(const std::string& s, const char* what) {
  if (s.size() % sizeof(T))
    throw DecodeError(Fault::Count, std::string("brick: ") + what + " size is not a whole number of elements");
  std::vector<T> v(s.size() / sizeof(T));
  if (!v.empty()) std::memcpy(v.data(), s.data(), s.size());
  return v;
}

v1::Estimator to_wire(Estimator e) {
  switch (e) {
    case Estimator::Central: return v1::ESTIMATOR_CENTRAL;
    case Estimator::Lsn: return v1::ESTIMATOR_LSN;
    case Estimator::Spline: return v1::ESTIMATOR_SPLINE;
    case Estimator::EdgeTrilinear: return v1::ESTIMATOR_EDGE_TRILINEAR;
    case Estimator::Auto: return v1::ESTIMATOR_AUTO;
  }
  return v1::ESTIMATOR_UNSPECIFIED;
}

std::optional<Estimator> from_wire(int e) {
  switch (e) {
    case v1::ESTIMATOR_CENTRAL: return Estimator::Central;
    case v1::ESTIMATOR_LSN: return Estimator::Lsn;
    case v1::ESTIMATOR_SPLINE: return Estimator::Spline;
    case v1::ESTIMATOR_EDGE_TRILINEAR: return Estimator::EdgeTrilinear;
    case v1::ESTIMATOR_AUTO: return Estimator::Auto;
    default: return std::nullopt;
  }
}

v1::MissingPolicy to_wire(MissingPolicy p) {
  switch (p) {
    case MissingPolicy::Hole: return v1::MISSING_HOLE;
    case MissingPolicy::Hold: return v1::MISSING_HOLD;
    case MissingPolicy::Estimate: return v1::MISSING_ESTIMATE;
  }
  return v1::MISSING_UNSPECIFIED;
}

bool valid_bit(const std::string& bits, std::size_t i) { return (std::uint8_t(bits[i >> 3]) >> (i & 7)) & 1u; }

}  // namespace

// ---- Header ----
std::uint64_t now_unix_ns() {
  return std::uint64_t(std::chrono::duration_cast<std::chrono::nanoseconds>(
                           std::chrono::system_clock::now().time_since_epoch()).count());
}

Header make_header(Kind kind, std::uint64_t epoch, std::uint64_t seq) {
  Header h;
  h.kind = kind;
  h.epoch = epoch;
  h.seq = seq;
  h.sent_unix_ns = now_unix_ns();
  return h;
}

std::string encode_header(const Header& h) {
  v1::Header m;
  m.set_schema(h.schema);
  m.set_epoch(h.epoch);
  m.set_seq(h.seq);
  m.set_sent_unix_ns(h.sent_unix_ns);
  m.set_kind(v1::Kind(h.kind));
  return m.SerializeAsString();
}

Header decode_header(std::string_view bytes) {
  v1::Header m;
  if (bytes.size() > 4096 || !m.ParseFromArray(bytes.data(), int(bytes.size())))
    throw DecodeError(Fault::Header, "header does not parse");
  if (m.schema() != kSchema)
    throw DecodeError(Fault::Schema, "schema " + std::to_string(m.schema()) + " is not supported (" +
                                         std::to_string(kSchema) + " is)");
  Header h;
  h.schema = m.schema();
  h.epoch = m.epoch();
  h.seq = m.seq();
  h.sent_unix_ns = m.sent_unix_ns();
  h.kind = Kind(std::uint32_t(m.kind()));
  return h;
}

Header decode_header(std::string_view bytes, Kind expected) {
  Header h = decode_header(bytes);
  if (h.kind != expected)
    throw DecodeError(Fault::Kind, "kind " + std::to_string(std::uint32_t(h.kind)) + " is not " +
                                       std::to_string(std::uint32_t(expected)));
  return h;
}

// ---- SensorFrame ----
std::string encode_frame(const SensorFrame& f, SampleEncoding enc) {
  v1::SensorFrame m;
  m.set_gateway_id(f.gateway_id);
  m.set_array_id(f.array_id);
  m.set_frame_seq(f.frame_seq);
  m.set_capture_unix_ns(f.capture_unix_ns);
  m.set_in_order(f.in_order);
  m.set_sender(f.sender);
  auto* b = m.mutable_box();
  b->set_x0(std::uint64_t(f.box.lo[0])); b->set_y0(std::uint64_t(f.box.lo[1])); b->set_z0(std::uint64_t(f.box.lo[2]));
  b->set_nx(std::uint64_t(f.box.size[0])); b->set_ny(std::uint64_t(f.box.size[1])); b->set_nz(std::uint64_t(f.box.size[2]));
  const std::size_t n = f.samples.size();
  std::size_t valid = 0;
  for (float v : f.samples) valid += std::isfinite(v);
  // Dense costs 4.125 B per sample, sparse about 5 B per valid one.
  const bool sparse = enc == SampleEncoding::Sparse || (enc == SampleEncoding::Auto && valid * 5 < n * 4);
  if (sparse) {
    auto* sp = m.mutable_sparse();
    sp->mutable_index_delta()->Reserve(int(valid));
    sp->mutable_value()->Reserve(int(valid));
    std::size_t prev = 0;
    bool first = true;
    for (std::size_t i = 0; i < n; ++i) {
      if (!std::isfinite(f.samples[i])) continue;
      sp->add_index_delta(std::uint32_t(first ? i : i - prev));
      sp->add_value(f.samples[i]);
      prev = i;
      first = false;
    }
  } else {
    auto* d = m.mutable_dense();
    d->set_values_f32le(pack(f.samples));
    if (valid < n) {
      std::string bits((n + 7) / 8, '\0');
      for (std::size_t i = 0; i < n; ++i)
        if (std::isfinite(f.samples[i])) bits[i >> 3] = char(bits[i >> 3] | (1 << (i & 7)));
      d->set_valid_bits(std::move(bits));
    }
  }
  return m.SerializeAsString();
}

SensorFrame decode_frame(std::string_view bytes) {
  v1::SensorFrame m;
  parse(m, bytes, "SensorFrame");
  SensorFrame f;
  const auto& b = m.box();
  const std::uint64_t lo[3] = {b.x0(), b.y0(), b.z0()}, n[3] = {b.nx(), b.ny(), b.nz()};
  constexpr std::uint64_t kMaxAxis = std::uint64_t(1) << 30;  // far above any grid, far below overflow
  for (int a = 0; a < 3; ++a) {
    if (lo[a] >= kMaxAxis || n[a] > kMaxAxis)
      throw DecodeError(Fault::Range, "box axis " + std::to_string(a) + " origin " + std::to_string(lo[a]) +
                                          " / size " + std::to_string(n[a]) + " exceeds 2^30");
    if (n[a] == 0) throw DecodeError(Fault::Range, "box axis " + std::to_string(a) + " is empty");
    f.box.lo[a] = int(lo[a]);
    f.box.size[a] = int(n[a]);
  }
  const std::uint64_t count = n[0] * n[1] * n[2];
  f.gateway_id = m.gateway_id();
  f.array_id = m.array_id();
  f.frame_seq = m.frame_seq();
  f.capture_unix_ns = m.capture_unix_ns();
  f.in_order = m.in_order();
  f.sender = m.sender();
  if (m.has_dense()) {
    const auto& d = m.dense();
    if (d.values_f32le().size() != count * 4)
      throw DecodeError(Fault::Count, "dense values hold " + std::to_string(d.values_f32le().size() / 4) +
                                          " samples, box has " + std::to_string(count));
    if (!d.valid_bits().empty() && d.valid_bits().size() != (count + 7) / 8)
      throw DecodeError(Fault::Count, "valid_bits has " + std::to_string(d.valid_bits().size()) +
                                          " bytes, expected " + std::to_string((count + 7) / 8));
    f.samples.resize(std::size_t(count));
    std::memcpy(f.samples.data(), d.values_f32le().data(), std::size_t(count) * 4);
    if (!d.valid_bits().empty())
      for (std::size_t i = 0; i < count; ++i)
        if (!valid_bit(d.valid_bits(), i)) f.samples[i] = std::numeric_limits<float>::quiet_NaN();
  } else if (m.has_sparse()) {
    const auto& s = m.sparse();
    if (s.index_delta_size() != s.value_size())
      throw DecodeError(Fault::Count, "sparse has " + std::to_string(s.index_delta_size()) + " indices and " +
                                          std::to_string(s.value_size()) + " values");
    if (std::uint64_t(s.value_size()) > count)
      throw DecodeError(Fault::Count, "sparse lists more samples than the box holds");
    // A sparse frame's size is bounded by its message, but the box it names
    // is not: refuse boxes far larger than what could be meant before allocating.
    if (count > (std::uint64_t(1) << 28))
      throw DecodeError(Fault::Range, "sparse box of " + std::to_string(count) + " samples exceeds 2^28");
    f.samples.assign(std::size_t(count), std::numeric_limits<float>::quiet_NaN());
    std::uint64_t idx = 0;
    for (int i = 0; i < s.index_delta_size(); ++i) {
      const std::uint64_t d = s.index_delta(i);
      if (i > 0 && d == 0) throw DecodeError(Fault::Index, "sparse indices are not strictly increasing");
      idx += d;
      if (idx >= count) throw DecodeError(Fault::Index, "sparse index " + std::to_string(idx) + " outside the box");
      f.samples[std::size_t(idx)] = s.value(i);
    }
  } else {
    throw DecodeError(Fault::Count, "frame has neither dense nor sparse samples");
  }
  return f;
}

// ---- BrickMesh ----
std::string encode_brick(const BrickMessage& b) {
  v1::BrickMesh m;
  m.set_bx(b.coords[0]);
  m.set_by(b.coords[1]);
  m.set_bz(b.coords[2]);
  m.set_version(b.version);
  if (b.removed) {
    m.set_removed(true);
  } else {
    m.set_positions_f32le(pack(b.mesh.positions));
    m.set_normals_f32le(pack(b.mesh.normals));
    m.set_indices_u32le(pack(b.mesh.triangles));
    m.set_keys_u64le(pack(b.mesh.keys));
    if (std::any_of(b.mesh.flags.begin(), b.mesh.flags.end(), [](std::uint8_t f) { return f != 0; }))
      m.set_vertex_flags(pack(b.mesh.flags));
  }
  return m.SerializeAsString();
}

BrickMessage decode_brick(std::string_view bytes) {
  v1::BrickMesh m;
  parse(m, bytes, "BrickMesh");
  BrickMessage b;
  b.coords = {m.bx(), m.by(), m.bz()};
  b.version = m.version();
  b.removed = m.removed();
  Mesh& mesh = b.mesh;
  mesh.positions = unpack<Vec3f>(m.positions_f32le(), "positions");
  mesh.normals = unpack<Vec3f>(m.normals_f32le(), "normals");
  mesh.triangles = unpack<std::uint32_t>(m.indices_u32le(), "indices");
  mesh.keys = unpack<std::uint64_t>(m.keys_u64le(), "keys");
  mesh.flags = unpack<std::uint8_t>(m.vertex_flags(), "vertex_flags");
  const std::size_t n = mesh.positions.size();
  if (mesh.normals.size() != n || mesh.keys.size() != n || (!mesh.flags.empty() && mesh.flags.size() != n))
    throw DecodeError(Fault::Count, "brick: per-vertex arrays differ in length");
  if (mesh.triangles.size() % 3) throw DecodeError(Fault::Count, "brick: index count is not a multiple of 3");
  for (std::uint32_t i : mesh.triangles)
    if (i >= n) throw DecodeError(Fault::Index, "brick: triangle index out of range");
  for (const Vec3f& p : mesh.positions)
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z))
      throw DecodeError(Fault::Range, "brick: non-finite position");
  for (const Vec3f& v : mesh.normals)
    if (!std::isfinite(v.x) || !std::isfinite(v.y) || !std::isfinite(v.z))
      throw DecodeError(Fault::Range, "brick: non-finite normal");
  return b;
}

// ---- the small messages ----
std::string encode_grid_info(const GridInfo& g) {
  v1::GridInfo m;
  for (int a = 0; a < 3; ++a) {
    m.add_dims(std::uint32_t(g.dims[a]));
    m.add_spacing(g.spacing[a]);
    m.add_origin(g.origin[a]);
  }
  m.set_isovalue(g.isovalue);
  m.set_estimator(to_wire(g.estimator));
  m.set_brick_size(std::uint32_t(g.brick_size));
  m.set_epoch(g.epoch);
  m.set_missing(to_wire(g.missing));
  m.set_estimate_radius(std::uint32_t(g.estimate_radius));
  m.set_hold_ms(std::uint32_t(g.hold_ms));
  return m.SerializeAsString();
}

GridInfo decode_grid_info(std::string_view bytes) {
  v1::GridInfo m;
  parse(m, bytes, "GridInfo");
  if (m.dims_size() != 3 || m.spacing_size() != 3 || m.origin_size() != 3)
    throw DecodeError(Fault::Count, "GridInfo needs 3 dims, spacings and origins");
  GridInfo g;
  for (int a = 0; a < 3; ++a) {
    if (m.dims(a) > (1u << 30)) throw DecodeError(Fault::Range, "GridInfo dims exceed 2^30");
    g.dims[a] = int(m.dims(a));
    g.spacing[a] = m.spacing(a);
    g.origin[a] = m.origin(a);
    if (!std::isfinite(g.spacing[a]) || !std::isfinite(g.origin[a]))
      throw DecodeError(Fault::Range, "GridInfo spacing and origin must be finite");
  }
  g.isovalue = m.isovalue();
  if (!std::isfinite(g.isovalue)) throw DecodeError(Fault::Range, "GridInfo isovalue must be finite");
  const auto e = from_wire(m.estimator());
  if (!e) throw DecodeError(Fault::Range, "GridInfo names an unknown estimator " + std::to_string(int(m.estimator())));
  g.estimator = *e;
  g.brick_size = int(m.brick_size());
  g.epoch = m.epoch();
  switch (m.missing()) {
    case v1::MISSING_HOLD: g.missing = MissingPolicy::Hold; break;
    case v1::MISSING_ESTIMATE: g.missing = MissingPolicy::Estimate; break;
    default: g.missing = MissingPolicy::Hole; break;  // unspecified: an older daemon, which made holes
  }
  g.estimate_radius = int(std::min<std::uint32_t>(m.estimate_radius(), 1u << 16));
  g.hold_ms = int(std::min<std::uint32_t>(m.hold_ms(), 1u << 30));
  return g;
}

std::string encode_heartbeat(const Heartbeat& h) {
  v1::Heartbeat m;
  m.set_seq(h.seq);
  m.set_bricks(h.bricks);
  return m.SerializeAsString();
}
Heartbeat decode_heartbeat(std::string_view bytes) {
  v1::Heartbeat m;
  parse(m, bytes, "Heartbeat");
  return {m.seq(), m.bricks()};
}

std::string encode_snapshot_request(const SnapshotRequest& r) {
  v1::SnapshotRequest m;
  m.set_prefix(r.prefix);
  return m.SerializeAsString();
}
SnapshotRequest decode_snapshot_request(std::string_view bytes) {
  v1::SnapshotRequest m;
  parse(m, bytes, "SnapshotRequest");
  return {m.prefix()};
}

std::string encode_snapshot_end(const SnapshotEnd& e) {
  v1::SnapshotEnd m;
  m.set_seq(e.seq);
  m.set_epoch(e.epoch);
  m.set_bricks(e.bricks);
  return m.SerializeAsString();
}
SnapshotEnd decode_snapshot_end(std::string_view bytes) {
  v1::SnapshotEnd m;
  parse(m, bytes, "SnapshotEnd");
  return {m.seq(), m.epoch(), m.bricks()};
}

std::string encode_control(const Control& c) {
  v1::Control m;
  if (c.isovalue) m.set_isovalue(*c.isovalue);
  if (c.estimator) m.set_estimator(to_wire(*c.estimator));
  if (c.epoch) m.set_epoch(*c.epoch);
  return m.SerializeAsString();
}
Control decode_control(std::string_view bytes) {
  v1::Control m;
  parse(m, bytes, "Control");
  Control c;
  if (m.has_isovalue()) {
    // Found by fuzz_wire_decoders: a NaN isovalue parsed as a valid Control
    // (the daemon refused it later; the codec now says so itself).
    if (!std::isfinite(m.isovalue())) throw DecodeError(Fault::Range, "Control isovalue must be finite");
    c.isovalue = m.isovalue();
  }
  if (m.estimator() != v1::ESTIMATOR_UNSPECIFIED) {
    c.estimator = from_wire(m.estimator());
    if (!c.estimator) throw DecodeError(Fault::Range, "unknown estimator " + std::to_string(int(m.estimator())));
  }
  if (m.has_epoch()) c.epoch = m.epoch();
  return c;
}

std::string encode_control_reply(const ControlReply& r) {
  v1::ControlReply m;
  m.set_ok(r.ok);
  m.set_error(r.error);
  m.set_epoch(r.epoch);
  return m.SerializeAsString();
}
ControlReply decode_control_reply(std::string_view bytes) {
  v1::ControlReply m;
  parse(m, bytes, "ControlReply");
  return {m.ok(), m.error(), m.epoch()};
}

std::string encode_request_error(const RequestError& e) {
  v1::RequestError m;
  m.set_error(e.error);
  m.set_retry_after_ms(std::uint32_t(std::max(0, e.retry_after_ms)));
  return m.SerializeAsString();
}
RequestError decode_request_error(std::string_view bytes) {
  v1::RequestError m;
  parse(m, bytes, "RequestError");
  return {m.error(), int(std::min<std::uint32_t>(m.retry_after_ms(), 60000))};
}

std::string encode_ack(const Ack& a) {
  v1::Ack m;
  m.set_gateway_id(a.gateway_id);
  m.set_array_id(a.array_id);
  m.set_durable_frame_seq(a.durable_frame_seq);
  m.set_frames_applied(a.frames_applied);
  m.set_durable(a.durable);
  m.set_gap(a.gap);
  m.set_sender(a.sender);
  m.set_shared(a.shared);
  return m.SerializeAsString();
}
Ack decode_ack(std::string_view bytes) {
  v1::Ack m;
  parse(m, bytes, "Ack");
  return {m.gateway_id(), m.array_id(), m.durable_frame_seq(), m.frames_applied(), m.durable(), m.gap(),
          m.sender(), m.shared()};
}

std::string encode_stream_query(const StreamQuery& q) {
  v1::StreamQuery m;
  m.set_gateway_id(q.gateway_id);
  m.set_array_id(q.array_id);
  return m.SerializeAsString();
}
StreamQuery decode_stream_query(std::string_view bytes) {
  v1::StreamQuery m;
  parse(m, bytes, "StreamQuery");
  return {m.gateway_id(), m.array_id()};
}

}  // namespace isostream::proto
