// isostream control: changes the daemon's isovalue or estimator (a new
// epoch for every subscriber).
#include <chrono>
#include <cmath>
#include <iostream>
#include <memory>
#include <optional>

#include <thread>

#include "bus_options.hpp"
#include "commands.hpp"
#include "isostream/cluster/cluster_client.hpp"
#include "isostream/subscriber/clone_client.hpp"
#include "isostream/normals.hpp"

namespace isostream::cli {

void add_control(CLI::App& app) {
  auto endpoint = std::make_shared<std::string>("tcp://127.0.0.1:5556");
  auto iso = std::make_shared<std::optional<float>>();
  auto normals = std::make_shared<std::string>();
  auto curve = std::make_shared<CurveArgs>();
  CLI::App* cmd = app.add_subcommand("control", "change the daemon's isovalue or estimator (starts a new epoch)");
  cmd->footer("Examples:\n  isostream control --snapshot tcp://127.0.0.1:5556 --iso 0.1 --normals lsn\n"
              "  isostream control --bus nats://h1:4222,nats://h2:4222 --iso 0.1 --normals spline");
  cmd->add_option("--snapshot", *endpoint, "daemon snapshot/control endpoint")->capture_default_str();
  cmd->add_option("--iso", *iso, "new isovalue");
  cmd->add_option("--normals", *normals, "new estimator")->check(CLI::IsMember(estimator_names()));
  add_curve_options(cmd, *curve);  // with CURVE, the key must be in the daemon's operators folder
  auto bus = std::make_shared<BusArgs>();
  auto timeout = std::make_shared<double>(10);
  add_bus_options(cmd, *bus, false);
  cmd->add_option("--timeout", *timeout, "--bus: wait this long (s) for every shard to switch")->capture_default_str();
  cmd->callback([=] {
    if (!bus->urls.empty()) {
      // The cluster: the new settings and epoch go into its config; wait
      // until every shard's owner advertises that epoch.
      auto conn = connect_bus(*bus, "isostream-control");
      std::optional<Estimator> e;
      if (!normals->empty()) e = parse_estimator(*normals);
      cluster::ClusterConfig cfg;
      try {
        cfg = cluster::send_cluster_control(conn, bus->cluster, *iso, e);
      } catch (const std::runtime_error& err) {
        const std::string said = conn.last_async_error();
        throw CommandError(std::string(err.what()) + (said.empty() ? "" : " (the bus said: " + said + ")"));
      }
      const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(*timeout);
      std::string waiting;
      while (true) {
        waiting.clear();
        const auto ads = cluster::read_ads(conn, cluster::Names{bus->cluster}, cfg.shards());
        for (int k = 0; k < cfg.shards(); ++k)
          if (!ads[std::size_t(k)] || ads[std::size_t(k)]->epoch < cfg.control_epoch)
            waiting += (waiting.empty() ? "" : ", ") + std::to_string(k);
        if (waiting.empty() || std::chrono::steady_clock::now() >= until) break;
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
      }
      if (!waiting.empty())
        throw CommandError("control written (epoch " + std::to_string(cfg.control_epoch) + ") but shard(s) " + waiting +
                           " have not switched within " + std::to_string(*timeout) + " s");
      std::cout << "ok, epoch " << cfg.control_epoch << " (all " << cfg.shards() << " shards switched)\n";
      return;
    }
    proto::Control c;
    if (*iso) {
      if (!std::isfinite(**iso)) throw CommandError("--iso must be finite");
      c.isovalue = **iso;
    }
    if (!normals->empty()) c.estimator = parse_estimator(*normals);
    const proto::CurveClient keys = load_curve(*curve);
    zmq::context_t ctx(1);
    const auto r = subscriber::send_control(ctx, *endpoint, c, std::chrono::seconds(5), keys);
    if (!r.ok) throw CommandError("daemon refused: " + r.error);
    std::cout << "ok, epoch " << r.epoch << "\n";
  });
}

}  // namespace isostream::cli
