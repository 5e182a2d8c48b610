// bus_options.hpp: the flags every cluster-mode subcommand shares (--bus,
// --cluster, NATS credentials) and the connection they make.
#pragma once
#include <CLI/CLI.hpp>

#include <string>

#include "commands.hpp"
#include "isostream/bus/bus.hpp"

namespace isostream::cli {

struct BusArgs {
  std::string urls, user, password, ca, cluster = "iso";
};

inline void add_bus_options(CLI::App* cmd, BusArgs& b, bool required = true) {
  auto* o = cmd->add_option("--bus", b.urls, "NATS URLs of the cluster, comma-separated (nats://h1:4222,nats://h2:4222,...)");
  if (required) o->required();
  cmd->add_option("--cluster", b.cluster, "the cluster's name (prefix of its streams and buckets; one cluster per array)")->capture_default_str();
  cmd->add_option("--bus-user", b.user, "NATS user");
  cmd->add_option("--bus-password", b.password, "NATS password");
  cmd->add_option("--bus-ca", b.ca, "CA certificate for tls:// URLs");
}

inline bus::Connection connect_bus(const BusArgs& b, const std::string& name) {
  bus::BusOptions o;
  try {
    o.urls = bus::parse_bus_urls(b.urls);
  } catch (const std::invalid_argument& e) {
    throw CommandError(e.what());
  }
  o.name = name;
  o.user = b.user;
  o.password = b.password;
  o.tls_ca = b.ca;
  try {
    return bus::Connection::open(o);
  } catch (const bus::BusError& e) {
    throw CommandError(e.what());
  }
}

}  // namespace isostream::cli
