// mesh.hpp: an indexed triangle mesh whose vertices carry their grid-edge
// key, so fragments extracted from different bricks merge exactly.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

#include "isostream/vec.hpp"

namespace isostream {

struct Mesh {
  std::vector<std::uint64_t> keys;      // vertex_key(p0, axis), one per vertex
  std::vector<Vec3f> positions;         // world coordinates
  std::vector<Vec3f> normals;           // gradient direction (raw, may be zero = undefined)
  std::vector<std::uint32_t> triangles; // 3 vertex indices per triangle
  std::vector<std::uint8_t> flags;      // per vertex (kVertex* bits), or empty = all zero

  std::size_t vertex_count() const { return keys.size(); }
  std::size_t triangle_count() const { return triangles.size() / 3; }
  void clear() { keys.clear(); positions.clear(); normals.clear(); triangles.clear(); flags.clear(); }
  bool flagged(std::size_t v, std::uint8_t bit) const { return v < flags.size() && (flags[v] & bit); }
};

// Mesh::flags bits.
inline constexpr std::uint8_t kVertexInferred = 1;  // an endpoint of the vertex's edge was held or estimated, not measured

// Appends `part` to `into`, sharing vertices whose keys are already present.
void append_merged(Mesh& into, const Mesh& part);

// Triangles with area <= eps * h^2 (ALGORITHMS.md §2.3), counted, never removed.
std::size_t count_degenerate(const Mesh& mesh, double h);

}  // namespace isostream
