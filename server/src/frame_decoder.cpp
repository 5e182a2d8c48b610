// frame_decoder.cpp: validation order follows the message structure, so the
// first problem found is the one reported.
#include "isostream/server/frame_decoder.hpp"

#include <cmath>
#include <cstring>
#include <limits>

#include "isostream/wire.hpp"

namespace iso::server {

std::string_view reject_name(Reject r) {
  switch (r) {
    case Reject::Frames: return "frames";
    case Reject::Oversize: return "oversize";
    case Reject::Header: return "header";
    case Reject::Schema: return "schema";
    case Reject::Kind: return "kind";
    case Reject::Payload: return "payload";
    case Reject::Box: return "box";
    case Reject::Count: return "count";
    case Reject::Index: return "index";
    case Reject::Stale: return "stale";
    case Reject::Duplicate: return "duplicate";
    case Reject::Gateways: return "gateways";
  }
  return "?";
}

std::variant<DecodedFrame, Rejection> decode_frame(const std::vector<zmq::message_t>& parts,
                                                   const Index3& dims, std::size_t max_part_bytes) {
  namespace v1 = wire::v1;
  if (parts.size() != 3)
    return Rejection{Reject::Frames, "expected 3 parts, got " + std::to_string(parts.size())};
  std::size_t bytes = 0;
  for (const auto& p : parts) {
    if (p.size() > max_part_bytes)
      return Rejection{Reject::Oversize, "part of " + std::to_string(p.size()) + " bytes exceeds " +
                                             std::to_string(max_part_bytes)};
    bytes += p.size();
  }
  v1::Header h;
  if (!h.ParseFromArray(parts[1].data(), int(parts[1].size())))
    return Rejection{Reject::Header, "header does not parse"};
  if (h.schema() != wire::kSchema)
    return Rejection{Reject::Schema, "schema " + std::to_string(h.schema()) + " is not supported (1 is)"};
  if (h.kind() != v1::KIND_FRAME)
    return Rejection{Reject::Kind, "kind " + std::to_string(int(h.kind())) + " is not KIND_FRAME"};
  v1::SensorFrame f;
  if (!f.ParseFromArray(parts[2].data(), int(parts[2].size())))
    return Rejection{Reject::Payload, "SensorFrame does not parse"};

  const auto& b = f.box();
  const std::uint64_t lo[3] = {b.x0(), b.y0(), b.z0()}, n[3] = {b.nx(), b.ny(), b.nz()};
  DecodedFrame out;
  for (int a = 0; a < 3; ++a) {
    if (n[a] == 0 || lo[a] + n[a] > std::uint64_t(dims[a]))
      return Rejection{Reject::Box, "box axis " + std::to_string(a) + " [" + std::to_string(lo[a]) + ", " +
                                        std::to_string(lo[a] + n[a]) + ") is empty or outside 0.." +
                                        std::to_string(dims[a])};
    out.box.lo[a] = int(lo[a]);
    out.box.size[a] = int(n[a]);
  }
  const std::size_t count = std::size_t(n[0] * n[1] * n[2]);
  out.samples.assign(count, std::numeric_limits<float>::quiet_NaN());
  if (f.has_dense()) {
    const auto& d = f.dense();
    if (d.values_f32le().size() != count * 4)
      return Rejection{Reject::Count, "dense values hold " + std::to_string(d.values_f32le().size() / 4) +
                                          " samples, box has " + std::to_string(count)};
    if (!d.valid_bits().empty() && d.valid_bits().size() != (count + 7) / 8)
      return Rejection{Reject::Count, "valid_bits has " + std::to_string(d.valid_bits().size()) +
                                          " bytes, expected " + std::to_string((count + 7) / 8)};
    std::memcpy(out.samples.data(), d.values_f32le().data(), count * 4);
    if (!d.valid_bits().empty()) {
      const auto* bits = reinterpret_cast<const unsigned char*>(d.valid_bits().data());
      for (std::size_t i = 0; i < count; ++i)
        if (!((bits[i >> 3] >> (i & 7)) & 1)) out.samples[i] = std::numeric_limits<float>::quiet_NaN();
    }
  } else if (f.has_sparse()) {
    const auto& s = f.sparse();
    if (s.index_delta_size() != s.value_size())
      return Rejection{Reject::Count, "sparse has " + std::to_string(s.index_delta_size()) + " indices and " +
                                          std::to_string(s.value_size()) + " values"};
    if (std::size_t(s.value_size()) > count)
      return Rejection{Reject::Count, "sparse lists more samples than the box holds"};
    std::uint64_t idx = 0;
    for (int i = 0; i < s.index_delta_size(); ++i) {
      const std::uint64_t d = s.index_delta(i);
      if (i > 0 && d == 0) return Rejection{Reject::Index, "sparse indices are not strictly increasing"};
      idx += d;
      if (idx >= count) return Rejection{Reject::Index, "sparse index " + std::to_string(idx) + " outside the box"};
      out.samples[idx] = s.value(i);
    }
  } else {
    return Rejection{Reject::Count, "frame has neither dense nor sparse samples"};
  }
  out.gateway_id = f.gateway_id();
  out.array_id = f.array_id();
  out.frame_seq = f.frame_seq();
  out.sent_unix_ns = h.sent_unix_ns();
  out.wire_bytes = bytes;
  return out;
}

}  // namespace iso::server
