// libFuzzer target: every decoder of proto/codec.hpp that reads bytes from a
// peer: the subscriber's (brick, grid info, heartbeat, snapshot end, error),
// the ROUTER's requests (snapshot request, Control, stream query) and the
// gateway's Ack. The first byte picks the decoder. Each either throws
// DecodeError or returns a message that keeps the codec's promises.
#include <cmath>
#include <string_view>

#include "isostream/proto/codec.hpp"

namespace {
bool finite(const isostream::Vec3f& v) { return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z); }
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const std::string_view bytes(reinterpret_cast<const char*>(data) + 1, size - 1);
  using namespace isostream::proto;
  try {
    switch (data[0] % 11) {
      case 0: {
        const BrickMessage b = decode_brick(bytes);
        const auto& m = b.mesh;
        const std::size_t n = m.keys.size();
        if (m.positions.size() != n || m.normals.size() != n || m.triangles.size() % 3) __builtin_trap();
        if (!m.flags.empty() && m.flags.size() != n) __builtin_trap();
        for (std::uint32_t i : m.triangles)
          if (i >= n) __builtin_trap();
        for (std::size_t i = 0; i < n; ++i)
          if (!finite(m.positions[i]) || !finite(m.normals[i])) __builtin_trap();
        break;
      }
      case 1: {
        const GridInfo g = decode_grid_info(bytes);
        if (!std::isfinite(g.isovalue)) __builtin_trap();
        break;
      }
      case 2: (void)decode_heartbeat(bytes); break;
      case 3: (void)decode_snapshot_end(bytes); break;
      case 4: (void)decode_request_error(bytes); break;
      case 5: (void)decode_snapshot_request(bytes); break;
      case 6: {
        const Control c = decode_control(bytes);
        if (c.isovalue && !std::isfinite(*c.isovalue)) __builtin_trap();
        break;
      }
      case 7: (void)decode_control_reply(bytes); break;
      case 8: (void)decode_stream_query(bytes); break;
      case 9: (void)decode_ack(bytes); break;
      default: (void)decode_header(bytes); break;
    }
  } catch (const DecodeError&) {
  }
  return 0;
}
