// curve.hpp: CurveZMQ (RFC 26) keys as ZeroMQ certificate files, and the
// socket options that use them.
//
// The file format is the one czmq's zcert and pyzmq's zmq.auth write (ZPL,
// ZeroMQ RFC 4): a `curve` section with `public-key = "<40 Z85 chars>"`,
// plus `secret-key` in the secret file. `NAME.key` holds the public key and
// may be handed out; `NAME.key_secret` holds both and stays with its owner.
// A certificate's name is its file name without the extension: it is the
// ZAP User-Id the daemon knows the peer by (for a gateway, its gateway_id).
#pragma once
#include <zmq.hpp>

#include <stdexcept>
#include <string>
#include <string_view>

namespace isostream::proto {

class CertificateError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct CurveKey {
  std::string public_key;  // 40 Z85 characters
  std::string secret_key;  // 40 Z85 characters; empty in a public certificate
  bool secret_exposed = false;  // a secret file readable by group or others
};

// The largest certificate file read; real ones are under 1 KiB.
inline constexpr std::size_t kMaxCertificateBytes = 64 * 1024;

// Letters, digits, '.', '_', '-'; 1..64 bytes, not starting with '.'. Names
// become file names and gateway ids, so nothing else is allowed.
bool valid_certificate_name(std::string_view name);

// Reads a public or secret certificate. Throws CertificateError naming the
// file when it is missing, not a regular file, larger than
// kMaxCertificateBytes, has no valid public key, or holds a secret key that
// does not belong to its public key.
CurveKey read_certificate(const std::string& path);
// The same checks on a certificate's text; `name` is what errors call it.
CurveKey parse_certificate(std::string_view text, const std::string& name);

// A new key pair written as DIR/NAME.key (mode 0644) and DIR/NAME.key_secret
// (mode 0600). Refuses an invalid name and existing files (a key is never
// replaced by accident); DIR is created if missing.
CurveKey write_certificate_pair(const std::string& dir, const std::string& name);

// The file name without directory and extension: the certificate's name.
std::string certificate_name(const std::string& path);

// A client's CURVE settings: the server's public key, and its own pair.
struct CurveClient {
  std::string server_public, public_key, secret_key;
  bool enabled() const { return !server_public.empty(); }
};
// Loads --curve-server (a public or secret certificate of the daemon) and
// --curve-key (the client's secret certificate). Both empty: CURVE off; one
// without the other is an error.
CurveClient load_curve_client(const std::string& server_file, const std::string& key_file);
// Sets the socket's CURVE client options (before connect); no-op when off.
void apply_curve(zmq::socket_t& s, const CurveClient& c);

}  // namespace isostream::proto
