// brick_wire.hpp: the dashboard's binary WebSocket message for one brick,
// laid out so the page views it without copying (docs/PROTOCOL.md,
// "Browser dashboard"). Little-endian; every section starts on 4 bytes:
//
//   0  u32 magic 0x4B495242 ("BRIK")     4  u16 layout (1)   6  u16 flags
//   8  i32 bx  12 i32 by  16 i32 bz      20 u32 vertices V    24 u32 triangles T
//   28 u32 0                             32 u64 brick version
//   40 f64 daemon send time, unix ms (0 in a full state)
//   48 u64 epoch                         56 u64 seq (0 in a full state)
//   64 f32 positions[3V], f32 normals[3V], u32 indices[3T],
//      u8 vertex flags[V] when flags bit 1 is set (zero-padded to 4 bytes)
//
// flags: bit 0 the brick is removed (V = T = 0), bit 1 vertex flags follow.
#pragma once
#include <cstdint>
#include <string>

#include "isostream/mesh.hpp"

namespace isostream::dashboard {

inline constexpr std::uint32_t kBrickMagic = 0x4B495242;
inline constexpr std::uint16_t kBrickLayout = 1;
inline constexpr std::size_t kBrickHeaderBytes = 64;
inline constexpr std::uint16_t kBrickRemoved = 1, kBrickHasFlags = 2;

struct BrickStamp {
  int bx = 0, by = 0, bz = 0;
  std::uint64_t version = 0;
  double sent_unix_ms = 0;
  std::uint64_t epoch = 0, seq = 0;
};

// `mesh` null = the brick is removed.
std::string encode_brick(const BrickStamp& stamp, const Mesh* mesh);

}  // namespace isostream::dashboard
