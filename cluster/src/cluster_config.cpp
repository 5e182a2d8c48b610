// cluster_config.cpp: the config's JSON form and the names (cluster_config.hpp).
#include "isostream/cluster/cluster_config.hpp"

#include <nlohmann/json.hpp>

#include <cctype>
#include <cmath>
#include <stdexcept>

namespace isostream::cluster {

using nlohmann::json;

std::string Names::upper() const {
  std::string u = array;
  for (char& ch : u) ch = ch == '-' ? '_' : char(std::toupper(static_cast<unsigned char>(ch)));
  return u;
}

std::string check_token(std::string_view what, std::string_view token) {
  if (token.empty()) return std::string(what) + " is empty";
  if (token.size() > 64) return std::string(what) + " is longer than 64 characters";
  for (char ch : token)
    if (!std::isalnum(static_cast<unsigned char>(ch)) && ch != '-' && ch != '_')
      return std::string(what) + " '" + std::string(token) + "' may hold only letters, digits, '-' and '_'";
  return {};
}

std::string encode_config(const ClusterConfig& c) {
  json shards = json::array();
  for (const BrickRange& r : c.map.shards) shards.push_back({{"lo", r.lo}, {"hi", r.hi}});
  json j = {{"format", 1},
            {"array", c.array},
            {"dims", c.dims},
            {"spacing", c.spacing},
            {"origin", c.origin},
            {"field", c.field},
            {"n", c.n},
            {"iso", c.iso},
            {"normals", std::string(estimator_name(c.estimator))},
            {"missing", std::string(missing_policy_name(c.missing.policy))},
            {"estimate_radius", c.missing.estimate_radius},
            {"hold_ms", c.missing.hold_ms},
            {"history_frames", c.missing.history_frames},
            {"brick", c.map.brick},
            {"shards", shards},
            {"replicas", c.replicas},
            {"stream_max_bytes", c.stream_max_bytes},
            {"lease_ms", c.lease_ms},
            {"control_epoch", c.control_epoch}};
  return j.dump();
}

ClusterConfig decode_config(std::string_view text) {
  json j;
  try {
    j = json::parse(text);
  } catch (const std::exception& e) {
    throw std::runtime_error(std::string("cluster config is not JSON: ") + e.what());
  }
  auto need = [&](const char* key) -> const json& {
    if (!j.contains(key)) throw std::runtime_error(std::string("cluster config lacks \"") + key + "\"");
    return j.at(key);
  };
  ClusterConfig c;
  try {
    if (need("format").get<int>() != 1) throw std::runtime_error("cluster config has an unknown format");
    c.array = need("array").get<std::string>();
    c.dims = need("dims").get<Index3>();
    c.spacing = need("spacing").get<std::array<double, 3>>();
    c.origin = need("origin").get<std::array<double, 3>>();
    c.field = need("field").get<std::string>();
    c.n = need("n").get<int>();
    c.iso = need("iso").get<float>();
    const auto e = parse_estimator(need("normals").get<std::string>());
    if (!e) throw std::runtime_error("cluster config names an unknown estimator");
    c.estimator = *e;
    const auto m = parse_missing_policy(need("missing").get<std::string>());
    if (!m) throw std::runtime_error("cluster config names an unknown missing policy");
    c.missing.policy = *m;
    c.missing.estimate_radius = need("estimate_radius").get<int>();
    c.missing.hold_ms = need("hold_ms").get<std::int64_t>();
    // A config written before space-time estimation has none: spatial only,
    // which keeps the ghost layers it was split with.
    c.missing.history_frames = j.contains("history_frames") ? j.at("history_frames").get<int>() : 0;
    if (c.missing.history_frames < 0 || c.missing.history_frames >= int(kMaxHistoryAge))
      throw std::runtime_error("cluster config's history_frames is outside 0.." + std::to_string(kMaxHistoryAge - 1));
    c.map.dims = c.dims;
    c.map.brick = need("brick").get<int>();
    for (const json& s : need("shards")) c.map.shards.push_back({s.at("lo").get<Index3>(), s.at("hi").get<Index3>()});
    c.replicas = need("replicas").get<int>();
    c.stream_max_bytes = need("stream_max_bytes").get<std::int64_t>();
    c.lease_ms = need("lease_ms").get<int>();
    c.control_epoch = need("control_epoch").get<std::uint64_t>();
  } catch (const json::exception& e) {
    throw std::runtime_error(std::string("cluster config: ") + e.what());
  }
  if (!std::isfinite(c.iso)) throw std::runtime_error("cluster config: iso is not finite");
  if (const std::string why = check_shard_map(c.map); !why.empty()) throw std::runtime_error("cluster config: " + why);
  return c;
}

}  // namespace isostream::cluster
