// piece_wire.cpp: length-prefixed parts (piece_wire.hpp).
#include "isostream/cluster/piece_wire.hpp"

#include "isostream/proto/codec.hpp"
#include "isostream/proto/transport.hpp"

namespace isostream::cluster {

namespace {
void put_u32(std::string& out, std::size_t n) {
  for (int i = 0; i < 4; ++i) out.push_back(char((n >> (8 * i)) & 0xff));
}
}  // namespace

std::string pack_parts(std::string_view topic, std::string_view header, std::string_view payload) {
  std::string out;
  out.reserve(12 + topic.size() + header.size() + payload.size());
  for (std::string_view p : {topic, header, payload}) {
    put_u32(out, p.size());
    out.append(p);
  }
  return out;
}

std::string pack_frame(const proto::SensorFrame& f) {
  return pack_parts(proto::frame_topic(f.gateway_id), proto::encode_header(proto::make_header(proto::Kind::Frame, 0, 0)),
                    proto::encode_frame(f));
}

bool unpack_parts(std::string_view data, std::array<std::string_view, 3>& parts) {
  std::size_t at = 0;
  for (auto& p : parts) {
    if (data.size() - at < 4) return false;
    std::size_t n = 0;
    for (int i = 0; i < 4; ++i) n |= std::size_t(static_cast<unsigned char>(data[at + std::size_t(i)])) << (8 * i);
    at += 4;
    if (data.size() - at < n) return false;
    p = data.substr(at, n);
    at += n;
  }
  return at == data.size();
}

std::string piece_id(std::string_view gateway, std::uint32_t array, std::uint64_t frame_seq, int shard) {
  return std::string(gateway) + "." + std::to_string(array) + "." + std::to_string(frame_seq) + "." + std::to_string(shard);
}

}  // namespace isostream::cluster
