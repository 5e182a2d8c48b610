// logging.hpp: spdlog loggers that write one JSON object per line, and a
// per-cause rate limiter so a flood of bad input cannot flood the log.
#pragma once
#include <spdlog/spdlog.h>

#include <chrono>
#include <map>
#include <memory>
#include <string>

namespace isostream::server {

// A logger writing JSON lines to stdout: {"ts","lvl","logger","msg"}, the
// message JSON-escaped. Not registered globally.
std::shared_ptr<spdlog::logger> make_json_logger(const std::string& name, const std::string& level);

// At most one line per cause per interval; the next line says how many were
// suppressed in between. Causes are a fixed set of names chosen by the code
// (never peer data), so the table stays small; messages are cut at
// kMaxMessage bytes.
class RateLimitedLog {
 public:
  static constexpr std::size_t kMaxMessage = 512;
  explicit RateLimitedLog(std::chrono::milliseconds interval = std::chrono::seconds(1)) : interval_(interval) {}
  void warn(spdlog::logger& log, const std::string& cause, const std::string& message) {
    write(log, spdlog::level::warn, cause, message);
  }
  void info(spdlog::logger& log, const std::string& cause, const std::string& message) {
    write(log, spdlog::level::info, cause, message);
  }

 private:
  void write(spdlog::logger& log, spdlog::level::level_enum level, const std::string& cause, const std::string& message);
  struct Slot {
    std::chrono::steady_clock::time_point last{};
    std::uint64_t suppressed = 0;
  };
  std::chrono::milliseconds interval_;
  std::map<std::string, Slot> slots_;
};

}  // namespace isostream::server
