// commands.hpp: one registration function per `isostream` subcommand. Each
// adds its options to the app and a callback that runs the command; a
// command reports failure by throwing CommandError (exit code 1).
#pragma once
#include <CLI/CLI.hpp>

#include <stdexcept>

#include "isostream/cli/curve_options.hpp"
#include "isostream/proto/curve.hpp"

namespace isostream::cli {

struct CommandError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// --curve-server/--curve-key read into a client's CURVE settings; a bad
// file is a CommandError naming it.
inline proto::CurveClient load_curve(const CurveArgs& a) {
  try {
    return proto::load_curve_client(a.server, a.key);
  } catch (const proto::CertificateError& e) {
    throw CommandError(e.what());
  }
}

void add_extract(CLI::App& app);
void add_keygen(CLI::App& app);
void add_gateway(CLI::App& app);
void add_watch(CLI::App& app);
void add_control(CLI::App& app);
void add_eval(CLI::App& app);
void add_dashboard(CLI::App& app);
void add_cluster(CLI::App& app);

}  // namespace isostream::cli
