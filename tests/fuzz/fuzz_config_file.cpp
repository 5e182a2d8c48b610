// libFuzzer target: isostreamd's config file (--config FILE, TOML or INI,
// read by CLI11 as the daemon reads it: into declared options, unknown keys
// refused). Whatever the file holds, parsing ends with the options set or a
// CLI::Error, never a crash or a hang.
#include <CLI/CLI.hpp>

#include <sstream>
#include <string>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  CLI::App app{"fuzz"};
  std::string field, frames;
  int n = 0;
  double iso = 0;
  std::vector<int> dims;
  bool flag = false;
  app.add_option("--field", field);
  app.add_option("--frames", frames);
  app.add_option("--n", n);
  app.add_option("--iso", iso);
  app.add_option("--dims", dims)->expected(3);
  app.add_flag("--state-reset", flag);
  const bool ini = size && (data[0] & 1);
  if (ini) app.config_formatter(std::make_shared<CLI::ConfigINI>());
  app.allow_config_extras(false);
  std::istringstream in(std::string(reinterpret_cast<const char*>(data), size));
  try {
    app.parse_from_stream(in);
  } catch (const CLI::Error&) {
  }
  return 0;
}
