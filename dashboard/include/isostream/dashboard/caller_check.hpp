// caller_check.hpp: who may talk to the dashboard, from a request's Host and
// Origin headers.
//
// Host (every request): DNS rebinding points a name the attacker controls
// at the dashboard's address, so a page of theirs is "same origin" with it.
// A Host is accepted only when it is an IP literal, "localhost", the host of
// the --http address, or one the operator allowed (--allow-host, or the host
// of an --allow-origin). A request without Host (not a browser) passes.
//
// Origin (WebSocket upgrades, hence every Control): a browser sends the
// page's origin. Accepted when it is this dashboard's own (http:// or
// https:// + the request's Host, e.g. behind a TLS proxy), listed in
// --allow-origin, or --allow-origin '*' was given. No Origin means no
// browser page (curl, a test, a script on the host): it passes, since
// anything that can open the port without a browser can do so anyway.
#pragma once
#include <string>
#include <string_view>
#include <vector>

namespace isostream::dashboard {

struct CallerPolicy {
  std::string bind_host;                  // the host of --http (an IP, or a name the operator chose)
  std::vector<std::string> allow_hosts;   // --allow-host, lower case compared
  std::vector<std::string> allow_origins; // --allow-origin: scheme://host[:port], or "*"
};

// The host of a Host header, lower case, without its port and an IPv6
// literal's brackets; empty when the header is not HOST[:PORT].
std::string host_of(std::string_view host_header);

// Returns whether a request with this Host header may be served.
bool host_allowed(std::string_view host_header, const CallerPolicy& policy);

// Returns whether a WebSocket upgrade with this Origin (empty = none) and
// Host may be accepted. The Host is checked separately (host_allowed).
bool origin_allowed(std::string_view origin, std::string_view host_header, const CallerPolicy& policy);

// Throws std::invalid_argument naming the value when an --allow-origin is
// not "*" or scheme://host[:port] (no path), lower case not required.
void check_allow_origins(const std::vector<std::string>& origins);

}  // namespace isostream::dashboard
