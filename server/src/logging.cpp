// logging.cpp: JSON-lines formatting for spdlog 1.10 (its %v is not escaped,
// so the message goes through a custom flag that escapes it).
#include "isostream/server/logging.hpp"

#include <spdlog/pattern_formatter.h>
#include <algorithm>
#include <spdlog/sinks/stdout_sinks.h>

namespace isostream::server {

namespace {
class JsonMessage : public spdlog::custom_flag_formatter {
 public:
  void format(const spdlog::details::log_msg& msg, const std::tm&, spdlog::memory_buf_t& dest) override {
    static const char* hex = "0123456789abcdef";
    for (char c : std::string_view(msg.payload.data(), msg.payload.size())) {
      switch (c) {
        case '"': dest.append(std::string_view("\\\"")); break;
        case '\\': dest.append(std::string_view("\\\\")); break;
        case '\n': dest.append(std::string_view("\\n")); break;
        case '\r': dest.append(std::string_view("\\r")); break;
        case '\t': dest.append(std::string_view("\\t")); break;
        default:
          if (static_cast<unsigned char>(c) < 0x20) {
            const char esc[6] = {'\\', 'u', '0', '0', hex[(c >> 4) & 0xf], hex[c & 0xf]};
            dest.append(esc, esc + 6);
          } else {
            dest.push_back(c);
          }
      }
    }
  }
  std::unique_ptr<custom_flag_formatter> clone() const override { return std::make_unique<JsonMessage>(); }
};
}  // namespace

std::shared_ptr<spdlog::logger> make_json_logger(const std::string& name, const std::string& level) {
  auto sink = std::make_shared<spdlog::sinks::stdout_sink_mt>();
  auto log = std::make_shared<spdlog::logger>(name, sink);
  auto f = std::make_unique<spdlog::pattern_formatter>();
  f->add_flag<JsonMessage>('*').set_pattern(
      R"({"ts":"%Y-%m-%dT%H:%M:%S.%f%z","lvl":"%l","logger":"%n","msg":"%*"})");
  log->set_formatter(std::move(f));
  log->set_level(spdlog::level::from_str(level));
  log->flush_on(spdlog::level::info);
  return log;
}

void RateLimitedLog::write(spdlog::logger& log, spdlog::level::level_enum level, const std::string& cause,
                           const std::string& message) {
  Slot& s = slots_[cause];
  const auto now = std::chrono::steady_clock::now();
  if (s.last != std::chrono::steady_clock::time_point{} && now - s.last < interval_) {
    ++s.suppressed;
    return;
  }
  // A message can quote peer data: never more than kMaxMessage bytes of it.
  const std::string_view text(message.data(), std::min(message.size(), kMaxMessage));
  const char* cut = message.size() > kMaxMessage ? "...(cut)" : "";
  if (s.suppressed) log.log(level, "{}{} ({} similar suppressed)", text, cut, s.suppressed);
  else log.log(level, "{}{}", text, cut);
  s.last = now;
  s.suppressed = 0;
}

}  // namespace isostream::server
