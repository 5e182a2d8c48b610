// brick_cache.cpp: see brick_cache.hpp.
#include "isostream/server/brick_cache.hpp"

#include "isostream/proto/codec.hpp"
#include "isostream/proto/transport.hpp"

namespace isostream::server {

BrickCache::Entry BrickCache::apply(BrickChange&& c) {
  proto::BrickMessage msg;
  msg.coords = c.coords;
  msg.version = c.version;
  msg.removed = c.removed;
  msg.mesh = std::move(c.mesh);
  Entry e{c.coords, c.version, proto::brick_topic(c.coords),
          std::make_shared<const std::string>(proto::encode_brick(msg))};
  auto it = bricks_.find(c.brick);
  if (it != bricks_.end()) {
    bytes_ -= it->second.payload->size();
    bricks_.erase(it);
  }
  if (!c.removed) {
    bytes_ += e.payload->size();
    bricks_.emplace(c.brick, e);
  }
  return e;
}

std::vector<BrickCache::Entry> BrickCache::snapshot(std::string_view prefix) const {
  std::vector<Entry> out;
  out.reserve(bricks_.size());
  for (const auto& [b, e] : bricks_)
    if (e.topic.starts_with(prefix)) out.push_back(e);
  return out;
}

}  // namespace isostream::server
