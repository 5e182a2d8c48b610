// errors.hpp: what a request to the daemon's ROUTER throws (request.hpp),
// in proto so that the gateway and the subscriber libraries can both throw
// and catch them without one depending on the other.
#pragma once
#include <stdexcept>

namespace isostream::proto {

// No answer within the request's timeout (the daemon is down, unreachable,
// or refused the CURVE handshake).
class SnapshotTimeout : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The daemon answered the request with a RequestError that is final (not
// "busy, retry after").
class RequestRefused : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace isostream::proto
