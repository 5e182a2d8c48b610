// test_util.hpp: helpers shared by the test files (mesh topology, data dir).
#pragma once
#include <cstdlib>
#include <filesystem>
#include <map>
#include <string>
#include <utility>

#include "isostream/mesh.hpp"

namespace isostream::test {

// shared/data beside the checkout, or $ISOSTREAM_DATA.
inline std::filesystem::path data_dir() {
  if (const char* d = std::getenv("ISOSTREAM_DATA")) return d;
  return std::filesystem::path(ISOSTREAM_SOURCE_DIR) / ".." / "shared" / "data";
}

struct Topology {
  std::size_t vertices = 0, edges = 0, faces = 0;
  std::size_t boundary_edges = 0, nonmanifold_edges = 0;
  long euler() const { return long(vertices) - long(edges) + long(faces); }
};

inline Topology topology(const Mesh& m) {
  std::map<std::pair<std::uint32_t, std::uint32_t>, int> uses;
  for (std::size_t t = 0; t < m.triangle_count(); ++t)
    for (int k = 0; k < 3; ++k) {
      std::uint32_t a = m.triangles[3 * t + k], b = m.triangles[3 * t + (k + 1) % 3];
      if (a > b) std::swap(a, b);
      ++uses[{a, b}];
    }
  Topology top;
  top.vertices = m.vertex_count();
  top.edges = uses.size();
  top.faces = m.triangle_count();
  for (auto& [e, n] : uses) {
    if (n == 1) ++top.boundary_edges;
    if (n > 2) ++top.nonmanifold_edges;
  }
  return top;
}

}  // namespace isostream::test
