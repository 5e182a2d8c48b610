// prom_text.cpp: see prom_text.hpp.
#include "isostream/dashboard/prom_text.hpp"

#include <charconv>
#include <cmath>

namespace isostream::dashboard::prom {

namespace {
constexpr std::size_t kMaxSeries = 512;

double value_of(std::string_view v) {
  while (!v.empty() && v.front() == ' ') v.remove_prefix(1);
  const auto sp = v.find(' ');  // an optional timestamp follows
  if (sp != std::string_view::npos) v = v.substr(0, sp);
  if (v == "+Inf") return INFINITY;
  if (v == "-Inf") return -INFINITY;
  double d = NAN;
  std::from_chars(v.data(), v.data() + v.size(), d);
  return d;
}
}  // namespace

Sample parse(std::string_view text, std::chrono::steady_clock::time_point at) {
  Sample s;
  s.at = at;
  const std::string_view reject_prefix = "isostream_frames_rejected_total{reason=\"";
  while (!text.empty()) {
    const auto nl = text.find('\n');
    std::string_view line = text.substr(0, nl);
    text = nl == std::string_view::npos ? std::string_view() : text.substr(nl + 1);
    if (line.rfind("isostream_", 0) != 0 || line.size() > 4096) continue;
    // The name ends at the space after the labels (label values may hold spaces).
    std::size_t end = line.find('{');
    if (end != std::string_view::npos) {
      const auto close = line.find("} ", end);
      if (close == std::string_view::npos) continue;
      end = close + 1;
    } else {
      end = line.find(' ');
      if (end == std::string_view::npos) continue;
    }
    const std::string_view name = line.substr(0, end);
    const double v = value_of(line.substr(end + 1));
    if (!std::isfinite(v)) continue;
    if (name.rfind(reject_prefix, 0) == 0) {
      const auto q = name.find('"', reject_prefix.size());
      if (q != std::string_view::npos && s.rejected.size() < 64) s.rejected[std::string(name.substr(reject_prefix.size(), q - reject_prefix.size()))] = v;
      continue;
    }
    if (s.values.size() < kMaxSeries) s.values[std::string(name)] = v;
  }
  s.valid = s.values.count("isostream_frames_accepted_total") > 0;
  return s;
}

nlohmann::json summary(const Sample& now, const Sample& before) {
  auto get = [](const Sample& s, const char* name) {
    const auto it = s.values.find(name);
    return it == s.values.end() ? 0.0 : it->second;
  };
  nlohmann::json j;
  j["frames_accepted"] = get(now, "isostream_frames_accepted_total");
  j["lost_frames"] = get(now, "isostream_lost_frames_total");
  j["triangles"] = get(now, "isostream_triangles");
  j["bricks"] = get(now, "isostream_bricks");
  j["ready"] = get(now, "isostream_ready") > 0;
  j["store_ok"] = get(now, "isostream_store_ok") > 0;
  j["held_samples"] = get(now, "isostream_held_samples");
  j["estimated_samples"] = get(now, "isostream_estimated_samples");
  j["snapshots_served"] = get(now, "isostream_snapshots_served_total");
  j["gateway_streams"] = get(now, "isostream_gateway_streams");
  nlohmann::json rej = nlohmann::json::object();
  double rejected = 0, rejected_before = 0;
  for (const auto& [reason, n] : now.rejected) {
    if (n > 0) rej[reason] = n;
    rejected += n;
  }
  for (const auto& [reason, n] : before.rejected) rejected_before += n;
  j["rejected"] = rej;
  const double dt = std::chrono::duration<double>(now.at - before.at).count();
  const bool rate = before.valid && now.valid && dt > 0;
  j["frames_per_s"] = rate ? std::max(0.0, (get(now, "isostream_frames_accepted_total") -
                                            get(before, "isostream_frames_accepted_total")) / dt)
                           : 0.0;
  j["rejected_per_s"] = rate ? std::max(0.0, (rejected - rejected_before) / dt) : 0.0;
  return j;
}

}  // namespace isostream::dashboard::prom
