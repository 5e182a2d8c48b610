// isostream: the command-line front end (extract, eval, gateway, watch, ...).
#include <CLI/CLI.hpp>

#include <iostream>

#include "commands.hpp"

int main(int argc, char** argv) {
  CLI::App app{"isostream: shaded isosurfaces from sensor-array grids with dropouts"};
  app.require_subcommand(1);
  app.footer(
      "Run 'isostream SUBCOMMAND --help' for the options of one subcommand. Example:\n"
      "  isostream extract --field genus3 --n 128 --iso 0 -o genus3.ply");
  isostream::cli::add_extract(app);
  isostream::cli::add_gateway(app);
  isostream::cli::add_watch(app);
  isostream::cli::add_control(app);
  isostream::cli::add_keygen(app);
  isostream::cli::add_eval(app);
  isostream::cli::add_dashboard(app);
  isostream::cli::add_cluster(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const std::exception& e) {
    std::cerr << "isostream: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
