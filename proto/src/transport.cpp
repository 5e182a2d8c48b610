// transport.cpp: topics and framing (see transport.hpp).
#include "isostream/proto/transport.hpp"

#include <zmq_addon.hpp>

#include <iterator>

#include "isostream/proto/codec.hpp"

namespace isostream::proto {

std::string frame_topic(std::string_view gateway) { return std::string(kFramePrefix) + std::string(gateway); }
std::string ack_topic(std::string_view gateway) { return std::string(kAckPrefix) + std::string(gateway); }

std::string brick_topic(const Index3& brick) {
  std::uint64_t code = 0;
  for (int bit = 0; bit < 21; ++bit)
    for (int a = 0; a < 3; ++a) code |= std::uint64_t((unsigned(brick[a]) >> bit) & 1u) << (3 * bit + a);
  std::string digits(21, '0');
  for (int d = 20; d >= 0; --d, code >>= 3) digits[std::size_t(d)] = char('0' + (code & 7));
  return std::string(kBrickPrefix) + digits;
}

namespace {
// Output iterator for zmq::recv_multipart that keeps the first kMaxParts
// parts and counts the rest, so a message of a million parts costs nothing.
struct BoundedParts {
  using iterator_category = std::output_iterator_tag;
  using value_type = void;
  using difference_type = std::ptrdiff_t;
  using pointer = void;
  using reference = void;
  Received* r;
  BoundedParts& operator*() { return *this; }
  BoundedParts& operator++() { return *this; }
  BoundedParts& operator++(int) { return *this; }
  BoundedParts& operator=(zmq::message_t&& m) {
    if (r->parts.size() < Received::kMaxParts) r->parts.push_back(std::move(m));
    ++r->parts_seen;
    return *this;
  }
};
}  // namespace

std::string user_id(const Received& m) {
  // Any part the peer sent carries it; a ROUTER's first part (the routing
  // id) is made by the socket itself and carries nothing.
  for (const auto& p : m.parts)
    if (const char* id = zmq_msg_gets(p.handle(), "User-Id")) return id;
  return {};
}

std::optional<Received> receive(zmq::socket_t& s, bool dontwait) {
  Received r;
  const auto n = zmq::recv_multipart(s, BoundedParts{&r}, dontwait ? zmq::recv_flags::dontwait : zmq::recv_flags::none);
  if (!n) return std::nullopt;
  return r;
}

SendResult send(zmq::socket_t& s, std::string_view topic, std::string_view header, std::string_view payload,
                bool dontwait) {
  const auto first = dontwait ? zmq::send_flags::sndmore | zmq::send_flags::dontwait : zmq::send_flags::sndmore;
  if (!s.send(zmq::buffer(topic.data(), topic.size()), first)) return SendResult::WouldBlock;
  if (!s.send(zmq::buffer(header.data(), header.size()), zmq::send_flags::sndmore | zmq::send_flags::dontwait))
    return SendResult::Dropped;
  if (!s.send(zmq::buffer(payload.data(), payload.size()), zmq::send_flags::dontwait)) return SendResult::Dropped;
  return SendResult::Sent;
}

SendResult send(zmq::socket_t& s, std::string_view topic, const Header& h, std::string_view payload, bool dontwait) {
  return send(s, topic, encode_header(h), payload, dontwait);
}

RouteResult send_to(zmq::socket_t& router, std::string_view identity, std::string_view topic,
                    std::string_view header, std::string_view payload) {
  try {
    if (!router.send(zmq::buffer(identity.data(), identity.size()), zmq::send_flags::sndmore | zmq::send_flags::dontwait))
      return RouteResult::WouldBlock;
  } catch (const zmq::error_t& e) {
    if (e.num() == EHOSTUNREACH) return RouteResult::Unreachable;
    throw;
  }
  send(router, topic, header, payload);
  return RouteResult::Sent;
}

}  // namespace isostream::proto
