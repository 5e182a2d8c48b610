// brick_wire.cpp: see brick_wire.hpp.
#include "isostream/dashboard/brick_wire.hpp"

#include <bit>
#include <cstring>

namespace isostream::dashboard {

static_assert(std::endian::native == std::endian::little, "the browser layout is little-endian: add byte swaps here");

namespace {
template <class T>
void put(std::string& out, std::size_t at, T v) {
  std::memcpy(out.data() + at, &v, sizeof v);
}
}  // namespace

std::string encode_brick(const BrickStamp& s, const Mesh* mesh) {
  const std::size_t v = mesh ? mesh->vertex_count() : 0;
  const std::size_t t = mesh ? mesh->triangle_count() : 0;
  bool flagged = false;
  if (mesh)
    for (std::size_t i = 0; i < mesh->flags.size() && !flagged; ++i) flagged = mesh->flags[i] != 0;
  const std::size_t flag_bytes = flagged ? (v + 3) / 4 * 4 : 0;
  std::string out(kBrickHeaderBytes + v * 24 + t * 12 + flag_bytes, '\0');
  put(out, 0, kBrickMagic);
  put(out, 4, kBrickLayout);
  put(out, 6, std::uint16_t((mesh ? 0 : kBrickRemoved) | (flagged ? kBrickHasFlags : 0)));
  put(out, 8, std::int32_t(s.bx));
  put(out, 12, std::int32_t(s.by));
  put(out, 16, std::int32_t(s.bz));
  put(out, 20, std::uint32_t(v));
  put(out, 24, std::uint32_t(t));
  put(out, 32, s.version);
  put(out, 40, s.sent_unix_ms);
  put(out, 48, s.epoch);
  put(out, 56, s.seq);
  if (!mesh) return out;
  std::size_t at = kBrickHeaderBytes;
  static_assert(sizeof(Vec3f) == 12, "Vec3f is three packed floats");
  std::memcpy(out.data() + at, mesh->positions.data(), v * 12);
  at += v * 12;
  // Zero stays zero ("undefined", shown in the warning colour); the rest
  // are sent as published (unit vectors).
  std::memcpy(out.data() + at, mesh->normals.data(), v * 12);
  at += v * 12;
  std::memcpy(out.data() + at, mesh->triangles.data(), t * 12);
  at += t * 12;
  if (flagged) std::memcpy(out.data() + at, mesh->flags.data(), std::min(v, mesh->flags.size()));
  return out;
}

}  // namespace isostream::dashboard
