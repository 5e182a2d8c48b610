// curve_options.hpp: --curve-server and --curve-key, the two flags every
// client (gateway, watch, control, dashboard) takes to talk to a daemon with
// CURVE on. Only the file names live here; proto/curve.hpp reads them.
#pragma once
#include <CLI/CLI.hpp>

#include <string>

namespace isostream::cli {

struct CurveArgs {
  std::string server;  // the daemon's public certificate (NAME.key)
  std::string key;     // this client's secret certificate (NAME.key_secret)
};

inline void add_curve_options(CLI::App* cmd, CurveArgs& a) {
  cmd->add_option("--curve-server", a.server,
                  "the daemon's public certificate: talk CURVE to it (with --curve-key; both empty = plain)");
  cmd->add_option("--curve-key", a.key,
                  "this client's secret certificate (isostream keygen's NAME.key_secret); a gateway's NAME is its --id");
}

}  // namespace isostream::cli
