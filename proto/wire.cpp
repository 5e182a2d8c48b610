// wire.cpp: topics, framing and the brick codec (see wire.hpp).
#include "isostream/wire.hpp"

#include <chrono>
#include <cmath>
#include <cstring>
#include <stdexcept>

namespace iso::wire {

std::string brick_topic(int bx, int by, int bz) {
  std::uint64_t code = 0;
  for (int bit = 0; bit < 21; ++bit) {
    code |= std::uint64_t((unsigned(bx) >> bit) & 1u) << (3 * bit);
    code |= std::uint64_t((unsigned(by) >> bit) & 1u) << (3 * bit + 1);
    code |= std::uint64_t((unsigned(bz) >> bit) & 1u) << (3 * bit + 2);
  }
  std::string digits(21, '0');
  for (int d = 20; d >= 0; --d, code >>= 3) digits[std::size_t(d)] = char('0' + (code & 7));
  return std::string(kBrickPrefix) + digits;
}

std::uint64_t now_unix_ns() {
  return std::uint64_t(std::chrono::duration_cast<std::chrono::nanoseconds>(
                           std::chrono::system_clock::now().time_since_epoch()).count());
}

v1::Header make_header(v1::Kind kind, std::uint64_t epoch, std::uint64_t seq) {
  v1::Header h;
  h.set_schema(kSchema);
  h.set_epoch(epoch);
  h.set_seq(seq);
  h.set_sent_unix_ns(now_unix_ns());
  h.set_kind(kind);
  return h;
}

bool send3(zmq::socket_t& s, std::string_view topic, const std::string& header, const std::string& payload,
           bool dontwait) {
  const auto first = dontwait ? zmq::send_flags::sndmore | zmq::send_flags::dontwait : zmq::send_flags::sndmore;
  // The first part decides: once it is queued, libzmq accepts the remaining
  // parts of the same message without blocking.
  if (!s.send(zmq::buffer(topic.data(), topic.size()), first)) return false;
  s.send(zmq::buffer(header), zmq::send_flags::sndmore);
  s.send(zmq::buffer(payload), zmq::send_flags::none);
  return true;
}

bool send3(zmq::socket_t& s, std::string_view topic, const v1::Header& h, const std::string& payload,
           bool dontwait) {
  return send3(s, topic, h.SerializeAsString(), payload, dontwait);
}

std::optional<std::vector<zmq::message_t>> recv_all(zmq::socket_t& s, bool dontwait) {
  std::vector<zmq::message_t> parts;
  zmq::message_t m;
  if (!s.recv(m, dontwait ? zmq::recv_flags::dontwait : zmq::recv_flags::none)) return std::nullopt;
  bool more = m.more();
  parts.push_back(std::move(m));
  while (more) {
    zmq::message_t next;
    (void)s.recv(next, zmq::recv_flags::none);  // remaining parts are already here
    more = next.more();
    parts.push_back(std::move(next));
  }
  return parts;
}

namespace {
template <class T> std::string pack(const std::vector<T>& v) {
  return std::string(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
}
template <class T> std::vector<T> unpack(const std::string& s, const char* what) {
  if (s.size() % sizeof(T)) throw std::invalid_argument(std::string("brick: ") + what + " size is not a whole number of elements");
  std::vector<T> v(s.size() / sizeof(T));
  if (!v.empty()) std::memcpy(v.data(), s.data(), s.size());
  return v;
}
}  // namespace

void encode_brick(const Mesh& m, v1::BrickMesh& out) {
  std::vector<Vec3f> unit(m.normals.size());
  for (std::size_t i = 0; i < unit.size(); ++i) unit[i] = to_f(normalized(to_d(m.normals[i])));
  out.set_positions_f32le(pack(m.positions));
  out.set_normals_f32le(pack(unit));
  out.set_indices_u32le(pack(m.triangles));
  out.set_keys_u64le(pack(m.keys));
}

Mesh decode_brick(const v1::BrickMesh& in) {
  Mesh m;
  m.positions = unpack<Vec3f>(in.positions_f32le(), "positions");
  m.normals = unpack<Vec3f>(in.normals_f32le(), "normals");
  m.triangles = unpack<std::uint32_t>(in.indices_u32le(), "indices");
  m.keys = unpack<std::uint64_t>(in.keys_u64le(), "keys");
  const std::size_t n = m.positions.size();
  if (m.normals.size() != n || m.keys.size() != n) throw std::invalid_argument("brick: per-vertex arrays differ in length");
  if (m.triangles.size() % 3) throw std::invalid_argument("brick: index count is not a multiple of 3");
  for (std::uint32_t i : m.triangles)
    if (i >= n) throw std::invalid_argument("brick: triangle index out of range");
  for (const Vec3f& p : m.positions)
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) throw std::invalid_argument("brick: non-finite position");
  return m;
}

v1::Estimator to_wire(Estimator e) {
  switch (e) {
    case Estimator::Central: return v1::ESTIMATOR_CENTRAL;
    case Estimator::Lsn: return v1::ESTIMATOR_LSN;
    case Estimator::Spline: return v1::ESTIMATOR_SPLINE;
    case Estimator::EdgeTrilinear: return v1::ESTIMATOR_EDGE_TRILINEAR;
  }
  return v1::ESTIMATOR_UNSPECIFIED;
}

std::optional<Estimator> from_wire(v1::Estimator e) {
  switch (e) {
    case v1::ESTIMATOR_CENTRAL: return Estimator::Central;
    case v1::ESTIMATOR_LSN: return Estimator::Lsn;
    case v1::ESTIMATOR_SPLINE: return Estimator::Spline;
    case v1::ESTIMATOR_EDGE_TRILINEAR: return Estimator::EdgeTrilinear;
    default: return std::nullopt;
  }
}

}  // namespace iso::wire
