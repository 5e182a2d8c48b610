// counters.hpp: what an HTTP server (server.hpp) counts, readable from any
// thread; apart so that a metrics table can hold one without Beast.
#pragma once
#include <atomic>
#include <cstdint>

namespace isostream::http {

struct Counters {
  std::atomic<std::uint64_t> connections{0};  // open now
  std::atomic<std::uint64_t> evicted{0};      // closed to admit a newcomer
};

}  // namespace isostream::http
