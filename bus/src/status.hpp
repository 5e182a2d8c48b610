// status.hpp: libnats statuses as the bus layer reports them (bus.cpp,
// kv.cpp, publisher.cpp). Private to bus/.
#pragma once
#include <nats/nats.h>

#include <string>

#include "isostream/bus/bus.hpp"

namespace isostream::bus::detail {

// Throws BusError "what: status text (last error)"; the thread's last
// libnats error often says more than the status.
[[noreturn]] inline void fail(const std::string& what, natsStatus s) {
  std::string text = natsStatus_GetText(s);
  const char* last = nats_GetLastError(nullptr);
  if (last && *last && text.find(last) == std::string::npos) text += std::string(" (") + last + ")";
  throw BusError(what + ": " + text);
}

inline void check(natsStatus s, const std::string& what) {
  if (s != NATS_OK) fail(what, s);
}

}  // namespace isostream::bus::detail
