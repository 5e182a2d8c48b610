// libFuzzer target: the CURVE certificate reader (proto/curve.hpp), which
// reads every file in the daemon's allowlist folders on start and SIGHUP.
// Whatever a file holds, it is a CertificateError or a key pair whose
// public key is valid Z85 and, when a secret is present, derived from it.
#include <zmq.h>

#include <string_view>

#include "isostream/proto/curve.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  try {
    const isostream::proto::CurveKey k = isostream::proto::parse_certificate(text, "fuzz.key");
    std::uint8_t raw[32];
    if (k.public_key.size() != 40 || !zmq_z85_decode(raw, k.public_key.c_str())) __builtin_trap();
    if (!k.secret_key.empty()) {
      char derived[41] = {};
      if (zmq_curve_public(derived, k.secret_key.c_str()) != 0 || k.public_key != derived) __builtin_trap();
    }
  } catch (const isostream::proto::CertificateError&) {
  }
  return 0;
}
