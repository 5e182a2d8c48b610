// caller_check.cpp: see caller_check.hpp.
#include "isostream/dashboard/caller_check.hpp"

#include <arpa/inet.h>

#include <algorithm>
#include <cctype>
#include <stdexcept>

namespace isostream::dashboard {

namespace {

std::string lower(std::string_view s) {
  std::string out(s);
  std::transform(out.begin(), out.end(), out.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return out;
}

bool ip_literal(const std::string& host) {
  unsigned char buf[16];
  return inet_pton(AF_INET, host.c_str(), buf) == 1 || inet_pton(AF_INET6, host.c_str(), buf) == 1;
}

bool contains(const std::vector<std::string>& list, const std::string& value) {
  return std::any_of(list.begin(), list.end(), [&](const std::string& s) { return lower(s) == value; });
}

// "scheme://host[:port]" -> host (lower case), or empty.
std::string origin_host(std::string_view origin) {
  const auto sep = origin.find("://");
  if (sep == std::string_view::npos) return {};
  return host_of(origin.substr(sep + 3));
}

}  // namespace

std::string host_of(std::string_view h) {
  if (h.empty() || h.size() > 255) return {};
  std::string_view host = h;
  if (h.front() == '[') {
    const auto close = h.find(']');
    if (close == std::string_view::npos) return {};
    host = h.substr(1, close - 1);
    const std::string_view rest = h.substr(close + 1);
    if (!rest.empty() && rest.front() != ':') return {};
  } else if (const auto colon = h.find(':'); colon != std::string_view::npos) {
    host = h.substr(0, colon);
  }
  if (host.empty()) return {};
  for (const char c : host)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '-' || c == '_' || c == ':')) return {};
  return lower(host);
}

bool host_allowed(std::string_view host_header, const CallerPolicy& p) {
  if (host_header.empty()) return true;
  const std::string host = host_of(host_header);
  if (host.empty()) return false;
  if (ip_literal(host) || host == "localhost" || host == lower(p.bind_host) || contains(p.allow_hosts, host)) return true;
  return std::any_of(p.allow_origins.begin(), p.allow_origins.end(),
                     [&](const std::string& o) { return o != "*" && origin_host(o) == host; });
}

bool origin_allowed(std::string_view origin, std::string_view host_header, const CallerPolicy& p) {
  if (origin.empty()) return true;
  const std::string o = lower(origin);
  if (contains(p.allow_origins, "*") || contains(p.allow_origins, o)) return true;
  const std::string h = lower(host_header);
  return !h.empty() && (o == "http://" + h || o == "https://" + h);
}

void check_allow_origins(const std::vector<std::string>& origins) {
  for (const auto& o : origins) {
    if (o == "*") continue;
    const auto sep = o.find("://");
    const bool ok = sep != std::string::npos && (o.compare(0, sep, "http") == 0 || o.compare(0, sep, "https") == 0) &&
                    o.find('/', sep + 3) == std::string::npos && !host_of(o.substr(sep + 3)).empty();
    if (!ok)
      throw std::invalid_argument("--allow-origin '" + o + "': not '*' or http(s)://HOST[:PORT] (no path)");
  }
}

}  // namespace isostream::dashboard
