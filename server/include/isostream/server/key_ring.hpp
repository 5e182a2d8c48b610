// key_ring.hpp: who may do what, from allowlist folders of public
// certificates (proto/curve.hpp). A key's name is its certificate's file
// name; the folders give it roles:
//   gateways/     may PUSH frames (as gateway_id = its name), and read acks
//   subscribers/  may SUB and take snapshots
//   operators/    may also send Control
// The ring is immutable; a reload (SIGHUP) builds a new one and swaps it in.
#pragma once
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

namespace isostream::server {

enum Role : unsigned { kGateway = 1, kSubscriber = 2, kOperator = 4 };

// The daemon's three sockets, as ZAP domains and as the `socket` label of
// isostream_auth_failures_total.
enum class AuthSocket { Frames, Publish, Snapshot };
inline constexpr int kAuthSockets = 3;
const char* auth_socket_name(AuthSocket s);
// What each socket admits at the handshake. The publish socket admits
// gateways too: their acks travel on it. The snapshot socket admits every
// known key; what each request needs is checked per request.
unsigned roles_admitted(AuthSocket s);

// Why a peer was refused: the `reason` label of isostream_auth_failures_total.
enum class AuthFailure {
  UnknownKey,  // a CURVE key in no allowlist (or revoked)
  Role,        // a known key without the role this socket or request needs
  Identity,    // a frame whose gateway_id is not its certificate's name
  Handshake,   // no CURVE at all, the wrong server key, or a broken handshake
};
inline constexpr int kAuthFailures = 4;
const char* auth_failure_name(AuthFailure f);

struct SecurityOptions {
  std::string curve_secret;  // the daemon's secret certificate; empty = CURVE off
  std::string allow_gateways, allow_subscribers, allow_operators;
  bool enabled() const { return !curve_secret.empty(); }
};

struct KeyEntry {
  std::string name;
  unsigned roles = 0;
};

struct KeyRing {
  std::map<std::string, KeyEntry> by_key;  // Z85 public key -> entry
  std::map<std::string, unsigned> by_name;  // name -> roles
  std::vector<std::string> skipped;         // files that are not usable certificates, with why (the first few)
  std::size_t skipped_count = 0;
  static constexpr std::size_t kMaxSkippedListed = 20;
  void skip(std::string why);
  const KeyEntry* find_key(const std::string& z85) const;
  unsigned roles_of(const std::string& name) const;
};

// The most keys a ring holds; more is a configuration error.
inline constexpr std::size_t kMaxKeys = 100000;

// Reads every NAME.key in the three folders (an empty path is no folder).
// Throws std::runtime_error for a folder that cannot be read, one name with
// two different keys, or more than kMaxKeys; files that are not valid public
// certificates (or have invalid names) are skipped and listed.
KeyRing load_key_ring(const SecurityOptions& o);

// Keys of `before` that `after` no longer admits with the same roles.
bool lost_any(const KeyRing& before, const KeyRing& after);

}  // namespace isostream::server
