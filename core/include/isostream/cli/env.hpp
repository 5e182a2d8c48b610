// env.hpp: lets every long option of a CLI11 app also come from the
// environment, named PREFIX + the option name upper-cased with '-' -> '_'
// (--tick-ms -> ISOSTREAM_TICK_MS). Flags on the command line still win.
#pragma once
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cctype>
#include <string>

namespace iso::cli {

inline void env_from_option_names(CLI::App& app, const std::string& prefix) {
  for (CLI::Option* o : app.get_options()) {
    const auto& names = o->get_lnames();
    if (names.empty() || names[0] == "help" || names[0] == "config" || !o->get_envname().empty()) continue;
    std::string env = names[0];
    std::transform(env.begin(), env.end(), env.begin(), [](unsigned char c) { return c == '-' ? '_' : char(std::toupper(c)); });
    o->envname(prefix + env);
  }
}

}  // namespace iso::cli
