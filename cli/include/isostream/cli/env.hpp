// env.hpp: lets every long option of a CLI11 app also come from the
// environment, named PREFIX + the option name upper-cased with '-' -> '_'
// (--tick-ms -> ISOSTREAM_TICK_MS). Flags on the command line still win.
#pragma once
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <string>
#include <vector>

namespace isostream::cli {

inline void env_from_option_names(CLI::App& app, const std::string& prefix) {
  for (CLI::Option* o : app.get_options()) {
    const auto& names = o->get_lnames();
    if (names.empty() || names[0] == "help" || names[0] == "config" || !o->get_envname().empty()) continue;
    std::string env = names[0];
    std::transform(env.begin(), env.end(), env.begin(), [](unsigned char c) { return c == '-' ? '_' : char(std::toupper(c)); });
    o->envname(prefix + env);
  }
}

}  // namespace isostream::cli

namespace isostream::cli {

// CLI11 lets a config file win over the environment. To get the documented
// order (flags > environment > config file > defaults), single-value options
// set in the environment are passed as if given first on the command line,
// and such options keep the last value given. Returns the new argument list.
inline std::vector<std::string> args_with_env_first(CLI::App& app, const std::string& prefix, int argc, char** argv) {
  std::vector<std::string> args{argv[0]};
  for (CLI::Option* o : app.get_options()) {
    const auto& names = o->get_lnames();
    if (names.empty() || o->get_type_size() != 1 || o->get_expected_min() != 1 || o->get_items_expected_max() != 1) continue;
    std::string env = names[0];
    std::transform(env.begin(), env.end(), env.begin(), [](unsigned char c) { return c == '-' ? '_' : char(std::toupper(c)); });
    const char* value = std::getenv((prefix + env).c_str());
    o->envname("");
    o->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);
    if (value && *value) args.push_back("--" + names[0] + "=" + value);
  }
  for (int i = 1; i < argc; ++i) args.emplace_back(argv[i]);
  return args;
}

}  // namespace isostream::cli
