// prom_text.hpp: reads the daemon's /metrics (Prometheus text format 0.0.4)
// into the few numbers the dashboard page shows, and turns two readings into
// rates. Only the isostream_* series the page uses are kept, so a hostile or
// huge exposition costs one pass and a bounded map.
#pragma once
#include <nlohmann/json.hpp>

#include <chrono>
#include <map>
#include <string>
#include <string_view>

namespace isostream::dashboard::prom {

struct Sample {
  std::chrono::steady_clock::time_point at{};
  bool valid = false;
  std::map<std::string, double> values;     // series name (with labels) -> value, isostream_* only
  std::map<std::string, double> rejected;   // frames_rejected_total by reason
};

Sample parse(std::string_view text, std::chrono::steady_clock::time_point at);
// {frames_accepted, frames_per_s, rejected:{reason:n}, rejected_per_s, lost_frames,
//  triangles, bricks, ready, store_ok, held_samples, estimated_samples, snapshots_served, gateway_streams}
nlohmann::json summary(const Sample& now, const Sample& before);

}  // namespace isostream::dashboard::prom
