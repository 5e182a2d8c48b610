// key_ring.cpp: see key_ring.hpp.
#include "isostream/server/key_ring.hpp"

#include <filesystem>
#include <stdexcept>

#include "isostream/proto/curve.hpp"

namespace isostream::server {

const char* auth_socket_name(AuthSocket s) {
  switch (s) {
    case AuthSocket::Frames: return "frames";
    case AuthSocket::Publish: return "publish";
    case AuthSocket::Snapshot: return "snapshot";
  }
  return "?";
}

unsigned roles_admitted(AuthSocket s) {
  return s == AuthSocket::Frames ? unsigned(kGateway) : unsigned(kGateway | kSubscriber | kOperator);
}

const char* auth_failure_name(AuthFailure f) {
  switch (f) {
    case AuthFailure::UnknownKey: return "unknown_key";
    case AuthFailure::Role: return "role";
    case AuthFailure::Identity: return "identity";
    case AuthFailure::Handshake: return "handshake";
  }
  return "?";
}

const KeyEntry* KeyRing::find_key(const std::string& z85) const {
  const auto it = by_key.find(z85);
  return it == by_key.end() ? nullptr : &it->second;
}

void KeyRing::skip(std::string why) {
  if (skipped.size() < kMaxSkippedListed) skipped.push_back(std::move(why));
  ++skipped_count;
}

unsigned KeyRing::roles_of(const std::string& name) const {
  const auto it = by_name.find(name);
  return it == by_name.end() ? 0u : it->second;
}

KeyRing load_key_ring(const SecurityOptions& o) {
  namespace fs = std::filesystem;
  KeyRing ring;
  const std::pair<const std::string*, Role> folders[] = {
      {&o.allow_gateways, kGateway}, {&o.allow_subscribers, kSubscriber}, {&o.allow_operators, kOperator}};
  for (const auto& [dir, role] : folders) {
    if (dir->empty()) continue;
    std::error_code ec;
    fs::directory_iterator it(*dir, ec);
    if (ec) throw std::runtime_error("allowlist folder " + *dir + ": " + ec.message());
    for (; it != fs::directory_iterator(); it.increment(ec)) {
      if (ec) throw std::runtime_error("allowlist folder " + *dir + ": " + ec.message());
      const fs::path p = it->path();
      if (p.extension() != ".key") continue;  // secret certificates and anything else are not allowlist entries
      const std::string name = proto::certificate_name(p.string());
      if (!proto::valid_certificate_name(name)) {
        ring.skip(p.string() + ": invalid key name");
        continue;
      }
      proto::CurveKey k;
      try {
        k = proto::read_certificate(p.string());
      } catch (const proto::CertificateError& e) {
        ring.skip(e.what());
        continue;
      }
      auto [entry, fresh] = ring.by_key.try_emplace(k.public_key, KeyEntry{name, 0});
      if (!fresh && entry->second.name != name)
        throw std::runtime_error("one key under two names: " + entry->second.name + " and " + name + " (" + p.string() + ")");
      const auto named = ring.by_name.find(name);
      if (named != ring.by_name.end() && fresh)
        throw std::runtime_error("two keys under one name: " + name + " (" + p.string() + ")");
      entry->second.roles |= role;
      ring.by_name[name] = entry->second.roles;
      if (ring.by_key.size() > kMaxKeys)
        throw std::runtime_error("more than " + std::to_string(kMaxKeys) + " keys in the allowlist folders");
    }
  }
  return ring;
}

bool lost_any(const KeyRing& before, const KeyRing& after) {
  for (const auto& [key, e] : before.by_key) {
    const KeyEntry* now = after.find_key(key);
    if (!now || now->name != e.name || (e.roles & ~now->roles) != 0) return true;
  }
  return false;
}

}  // namespace isostream::server
