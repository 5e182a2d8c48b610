// missing_options.hpp: --missing and --estimate-radius, shared by extract,
// eval and the daemon (which adds --hold-ms).
#pragma once
#include <CLI/CLI.hpp>

#include <string>

#include "isostream/missing.hpp"

namespace isostream::cli {

struct MissingArgs {
  std::string policy = "estimate";
  int radius = kDefaultEstimateRadius;
  MissingPolicy parsed() const { return *parse_missing_policy(policy); }
};

inline void add_missing_options(CLI::App& app, MissingArgs& m, bool with_hold) {
  app.add_option("--missing", m.policy,
                 with_hold ? "missing samples: estimate (from neighbours), hold (last value for --hold-ms, then "
                             "estimate) or hole (cells with a missing corner are holes)"
                           : "missing samples: estimate (from neighbours) or hole (cells with a missing corner are "
                             "holes); hold acts as estimate offline")
      ->check(CLI::IsMember(missing_policy_names()))
      ->capture_default_str();
  app.add_option("--estimate-radius", m.radius, "rounds of the outward fill: how far from data a sample is estimated")
      ->check(CLI::Range(0, kMaxEstimateRadius))
      ->capture_default_str();
}

}  // namespace isostream::cli
