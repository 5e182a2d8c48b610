// mesh_store.cpp
#include "isostream/client/mesh_store.hpp"

#include "isostream/wire.hpp"

namespace iso::client {

bool MeshStore::apply(const ::isostream::v1::BrickMesh& b) {
  const BrickKey key{b.bx(), b.by(), b.bz()};
  auto it = bricks_.find(key);
  if (it != bricks_.end() && b.version() <= it->second.version) return false;
  if (b.removed()) {
    if (it != bricks_.end()) bricks_.erase(it);
    return true;
  }
  Entry e{b.version(), wire::decode_brick(b)};
  bricks_[key] = std::move(e);
  return true;
}

std::size_t MeshStore::vertices() const {
  std::size_t n = 0;
  for (const auto& [k, e] : bricks_) n += e.mesh.vertex_count();
  return n;
}

std::size_t MeshStore::triangles() const {
  std::size_t n = 0;
  for (const auto& [k, e] : bricks_) n += e.mesh.triangle_count();
  return n;
}

Mesh MeshStore::merged() const {
  Mesh out;
  for (const auto& [k, e] : bricks_) append_merged(out, e.mesh);
  return out;
}

}  // namespace iso::client
