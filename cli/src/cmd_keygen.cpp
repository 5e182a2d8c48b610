// isostream keygen DIR NAME: a CURVE key pair as ZeroMQ certificate files
// (DIR/NAME.key public, DIR/NAME.key_secret secret, mode 0600), the format
// czmq's zcert and pyzmq's zmq.auth read and write. NAME is how the daemon
// knows the key's holder: a gateway's NAME is its --id.
#include <iostream>
#include <memory>

#include "commands.hpp"
#include "isostream/proto/curve.hpp"

namespace isostream::cli {

void add_keygen(CLI::App& app) {
  auto dir = std::make_shared<std::string>();
  auto name = std::make_shared<std::string>();
  CLI::App* cmd = app.add_subcommand("keygen", "make a CURVE key pair (ZeroMQ certificate files) for the daemon or a client");
  cmd->footer(
      "Example (the daemon's key, and a gateway's whose public half the daemon allows):\n"
      "  isostream keygen keys server\n"
      "  isostream keygen keys gw-1 && mkdir -p keys/gateways && cp keys/gw-1.key keys/gateways/\n"
      "  isostreamd --curve-secret keys/server.key_secret --allow-gateways keys/gateways ...\n"
      "  isostream gateway --id gw-1 --curve-server keys/server.key --curve-key keys/gw-1.key_secret ...");
  cmd->add_option("dir", *dir, "folder to write into (created if missing)")->required();
  cmd->add_option("name", *name, "the key's name: letters, digits, '.', '_', '-'")->required();
  cmd->callback([=] {
    try {
      const proto::CurveKey k = proto::write_certificate_pair(*dir, *name);
      std::cout << *dir << "/" << *name << ".key (public: " << k.public_key << ")\n"
                << *dir << "/" << *name << ".key_secret (secret, mode 0600)\n";
    } catch (const proto::CertificateError& e) {
      throw CommandError(e.what());
    }
  });
}

}  // namespace isostream::cli
