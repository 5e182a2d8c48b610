// mesh_store.cpp
#include "isostream/subscriber/mesh_store.hpp"

namespace isostream::subscriber {

bool MeshStore::apply(proto::BrickMessage b) {
  const BrickKey key{b.coords[0], b.coords[1], b.coords[2]};
  auto it = bricks_.find(key);
  if (it != bricks_.end() && b.version <= it->second.version) return false;
  if (b.removed) {
    if (it != bricks_.end()) bricks_.erase(it);
    return true;
  }
  bricks_[key] = StoredBrick{b.version, std::move(b.mesh)};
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

const StoredBrick* MeshStore::find(const BrickKey& key) const {
  const auto it = bricks_.find(key);
  return it == bricks_.end() ? nullptr : &it->second;
}

Mesh MeshStore::merged(const std::vector<const MeshStore*>& stores) {
  std::map<BrickKey, const Mesh*> order;
  for (const MeshStore* s : stores)
    for (const auto& [k, e] : s->bricks_) order.emplace(k, &e.mesh);
  Mesh out;
  for (const auto& [k, m] : order) append_merged(out, *m);
  return out;
}

Mesh MeshStore::merged() const {
  Mesh out;
  for (const auto& [k, e] : bricks_) append_merged(out, e.mesh);
  return out;
}

}  // namespace isostream::subscriber
