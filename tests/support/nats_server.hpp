// nats_server.hpp: real nats-server processes for the cluster tests: one
// JetStream node, or a three-node JetStream cluster on loopback ports, each
// with its own store directory, stopped (SIGKILL) when the object goes.
// Ready means /healthz on the node's monitoring port answers 200, which
// nats-server gives once JetStream is current (a meta leader is elected).
#pragma once
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "isostream/http/server.hpp"
#include "support/process.hpp"

namespace isostream::test {

inline const char* kNatsServer = "/usr/sbin/nats-server";
inline bool have_nats_server() { return std::filesystem::exists(kNatsServer); }

struct NatsNode {
  std::string name, dir;
  int port = 0, cluster_port = 0, monitor_port = 0;
  Process process;
  std::string url() const { return "nats://127.0.0.1:" + std::to_string(port); }
};

class NatsCluster {
 public:
  // `nodes` = 1: a single JetStream server; 3: a cluster. `include`, if
  // given, is a configuration file (users and permissions) copied beside the
  // nodes' and included by each (nats-server resolves includes relative to
  // the including file). Waits for every node to be ready; fails the test
  // after 20 s.
  NatsCluster(const std::string& dir, int nodes, const std::string& include = {}) : dir_(dir) {
    std::filesystem::remove_all(dir);
    std::filesystem::create_directories(dir);
    if (!include.empty()) {
      const auto name = std::filesystem::path(include).filename();
      std::filesystem::copy_file(include, std::filesystem::path(dir) / name);
      extra_ = "include " + name.string() + "\n";
    }
    for (int i = 0; i < nodes; ++i) {
      NatsNode n;
      n.name = "n" + std::to_string(i);
      n.dir = dir + "/" + n.name;
      n.port = free_tcp_port();
      n.cluster_port = free_tcp_port();
      n.monitor_port = free_tcp_port();
      nodes_.push_back(std::move(n));
    }
    for (int i = 0; i < nodes; ++i) start(i);
    for (int i = 0; i < nodes; ++i) wait_ready(i);
  }

  std::string urls() const {
    std::string out;
    for (const auto& n : nodes_) out += (out.empty() ? "" : ",") + n.url();
    return out;
  }
  NatsNode& node(int i) { return nodes_[std::size_t(i)]; }
  int size() const { return int(nodes_.size()); }

  void kill(int i) {
    nodes_[std::size_t(i)].process.signal(SIGKILL);
    nodes_[std::size_t(i)].process.wait(std::chrono::seconds(5));
  }
  void start(int i) {
    NatsNode& n = nodes_[std::size_t(i)];
    const std::string conf = n.dir + ".conf";
    std::ofstream c(conf);
    c << "server_name: " << n.name << "\nlisten: 127.0.0.1:" << n.port << "\nhttp: 127.0.0.1:" << n.monitor_port
      << "\njetstream { store_dir: \"" << n.dir << "\" }\n";
    if (nodes_.size() > 1) {
      c << "cluster { name: iso\n listen: 127.0.0.1:" << n.cluster_port << "\n routes: [";
      for (const auto& o : nodes_)
        if (o.name != n.name) c << "\n  nats://127.0.0.1:" << o.cluster_port;
      c << "\n ] }\n";
    }
    c << extra_;
    c.close();
    n.process = Process::start({kNatsServer, "-c", conf}, n.dir + "-log");
  }
  void wait_ready(int i) {
    const NatsNode& n = nodes_[std::size_t(i)];
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    while (std::chrono::steady_clock::now() < until) {
      if (http::get_status("http://127.0.0.1:" + std::to_string(n.monitor_port) + "/healthz", 500) == 200) return;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    ADD_FAILURE() << "nats-server " << n.name << " not ready: " << n.process.read_err();
  }

 private:
  std::string dir_, extra_;
  std::vector<NatsNode> nodes_;
};

}  // namespace isostream::test
