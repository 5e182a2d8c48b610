// commands.hpp: one registration function per `isostream` subcommand. Each
// adds its options to the app and a callback that runs the command; a
// command reports failure by throwing CommandError (exit code 1).
#pragma once
#include <CLI/CLI.hpp>

#include <stdexcept>

namespace iso::cli {

struct CommandError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

void add_extract(CLI::App& app);
void add_gateway(CLI::App& app);
void add_watch(CLI::App& app);
void add_control(CLI::App& app);
void add_eval(CLI::App& app);

}  // namespace iso::cli
