// mesh_store.hpp: the subscriber's copy of the live surface: the latest
// mesh of every brick, with replacement semantics and per-brick versions.
#pragma once
#include <cstdint>
#include <map>
#include <vector>

#include "isostream/mesh.hpp"
#include "isostream/proto/messages.hpp"

namespace isostream::subscriber {

struct BrickKey {
  int x = 0, y = 0, z = 0;
  auto operator<=>(const BrickKey&) const = default;
};

struct StoredBrick {
  std::uint64_t version = 0;
  Mesh mesh;
};

class MeshStore {
 public:
  // Applies one decoded brick; a version not newer than the held one is
  // ignored (returns false).
  bool apply(proto::BrickMessage brick);
  void clear() { bricks_.clear(); }
  std::size_t bricks() const { return bricks_.size(); }
  std::size_t vertices() const;   // summed over bricks (shared vertices counted per brick)
  std::size_t triangles() const;
  // The whole surface, vertices shared between bricks merged by key.
  Mesh merged() const;
  // One brick (null when it holds no mesh), and all of them in key order.
  const StoredBrick* find(const BrickKey& key) const;
  const std::map<BrickKey, StoredBrick>& all() const { return bricks_; }
  // The union of several stores holding disjoint bricks (a cluster's
  // shards), merged in brick order as one store's merged() would be.
  static Mesh merged(const std::vector<const MeshStore*>& stores);

 private:
  std::map<BrickKey, StoredBrick> bricks_;
};

}  // namespace isostream::subscriber
