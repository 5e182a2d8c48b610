// brick_cache.hpp: the encoded BrickMesh of every non-empty brick, kept so
// that a snapshot is a walk over ready payloads. The daemon feeds it the
// changes LiveSurface::remesh() returns and publishes what it encodes.
#pragma once
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "isostream/server/live_surface.hpp"

namespace isostream::server {

class BrickCache {
 public:
  struct Entry {
    Index3 coords{0, 0, 0};
    std::uint64_t version = 0;
    std::string topic;                            // proto::brick_topic(coords)
    std::shared_ptr<const std::string> payload;   // encoded BrickMesh
  };
  // Encodes one change; keeps it, or forgets the brick when it was removed.
  // Returns the entry to publish (for a removal: the removal message).
  Entry apply(BrickChange&& change);  // takes the mesh
  // The bricks whose topic starts with `prefix`, in brick order.
  std::vector<Entry> snapshot(std::string_view prefix = {}) const;
  std::size_t size() const { return bricks_.size(); }
  std::size_t payload_bytes() const { return bytes_; }

 private:
  std::map<int, Entry> bricks_;
  std::size_t bytes_ = 0;
};

}  // namespace isostream::server
