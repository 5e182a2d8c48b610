// isostream cluster init | status: create a cluster's records on the bus
// (settings, shard map, one stream per shard, buckets) and show its state.
#include <cmath>
#include <cstdio>
#include <iostream>
#include <memory>

#include "bus_options.hpp"
#include "commands.hpp"
#include "isostream/bus/publisher.hpp"
#include "isostream/cli/env.hpp"
#include "isostream/cli/missing_options.hpp"
#include "isostream/cli/source_options.hpp"
#include "isostream/cluster/bus_gateway.hpp"
#include "isostream/cluster/cluster_client.hpp"
#include "isostream/normals.hpp"
#include "isostream/proto/codec.hpp"

namespace isostream::cli {

namespace {

struct InitArgs {
  BusArgs bus;
  int shards = 1;
  SourceOptions source;
  std::string init;
  std::vector<double> origin;
  float iso = 0;
  std::string normals = "auto";
  MissingArgs missing;
  long long hold_ms = 5000;
  int history_frames = isostream::server::kDefaultHistoryFrames;
  int brick = 16;
  int replicas = 0;
  long long stream_max_bytes = 1ll << 30;
  int lease_ms = 3000;
  bool replace = false;
  bool if_absent = false;
};

// --init VOLUME: the volume's samples as frames of brick-sized boxes, one
// piece per shard window, through the same acknowledged path as a gateway.
std::uint64_t send_volume(bus::Connection& c, const cluster::ClusterConfig& config, const Grid& g) {
  cluster::BusGateway link(c, config, "init", 0);
  std::uint64_t seq = link.open();
  const std::uint64_t first = seq;
  const int edge = 32;
  for (int z = 0; z < g.dims[2]; z += edge)
    for (int y = 0; y < g.dims[1]; y += edge)
      for (int x = 0; x < g.dims[0]; x += edge) {
        proto::SensorFrame f;
        f.frame_seq = seq++;
        f.box.lo = {x, y, z};
        f.box.size = {std::min(edge, g.dims[0] - x), std::min(edge, g.dims[1] - y), std::min(edge, g.dims[2] - z)};
        f.samples.reserve(f.box.count());
        for (int k = 0; k < f.box.size[2]; ++k)
          for (int j = 0; j < f.box.size[1]; ++j)
            for (int i = 0; i < f.box.size[0]; ++i) {
              const std::size_t p = g.index(x + i, y + j, z + k);
              f.samples.push_back(g.valid.get(p) ? g.values[p] : std::nanf(""));
            }
        f.capture_unix_ns = proto::now_unix_ns();
        link.send(std::move(f));
      }
  if (!link.flush(std::chrono::seconds(60))) throw CommandError("the volume's frames were not all acknowledged within 60 s");
  return seq - first;
}

void run_init(const InitArgs& a) {
  cluster::ClusterConfig c;
  c.array = a.bus.cluster;
  if (const std::string why = cluster::check_token("--cluster", c.array); !why.empty()) throw CommandError(why);
  const int given = int(!a.source.field.empty()) + int(!a.init.empty()) + int(a.source.dims.size() == 3 && a.init.empty());
  if (given != 1) throw CommandError("give exactly one of --field NAME, --init VOLUME, --dims X Y Z");
  Grid volume;
  if (!a.source.field.empty()) {
    const Grid g = load_source(a.source, true);
    c.dims = g.dims;
    c.spacing = g.spacing;
    c.origin = g.origin;
    c.field = a.source.field;
    c.n = a.source.n;
  } else if (!a.init.empty()) {
    SourceOptions s = a.source;
    s.path = a.init;
    try {
      volume = load_source(s);
    } catch (const std::exception& e) {
      throw CommandError(e.what());
    }
    c.dims = volume.dims;
    c.spacing = volume.spacing;
    c.origin = volume.origin;
  } else {
    c.dims = {a.source.dims[0], a.source.dims[1], a.source.dims[2]};
    if (a.source.spacing.size() == 3) c.spacing = {a.source.spacing[0], a.source.spacing[1], a.source.spacing[2]};
  }
  if (a.origin.size() == 3) c.origin = {a.origin[0], a.origin[1], a.origin[2]};
  if (!std::isfinite(a.iso)) throw CommandError("--iso must be finite");
  c.iso = a.iso;
  c.estimator = *parse_estimator(a.normals);
  c.missing.policy = a.missing.parsed();
  c.missing.estimate_radius = a.missing.radius;
  c.missing.hold_ms = a.hold_ms;
  c.missing.history_frames = a.history_frames;
  try {
    c.map = cluster::make_shard_map(c.dims, a.brick, a.shards);
  } catch (const std::invalid_argument& e) {
    throw CommandError(e.what());
  }
  const auto urls = bus::parse_bus_urls(a.bus.urls);
  c.replicas = a.replicas > 0 ? a.replicas : std::min(3, int(urls.size()));
  c.stream_max_bytes = a.stream_max_bytes;
  c.lease_ms = a.lease_ms;
  auto conn = connect_bus(a.bus, "isostream-cluster-init");
  if (a.if_absent) {
    try {
      const cluster::ClusterConfig old = cluster::read_config(conn, c.array);
      std::cout << "cluster \"" << c.array << "\" is initialised already (" << old.shards()
                << " shards): left as it is\n";
      return;
    } catch (const bus::BusError& e) {
      throw CommandError(e.what());
    } catch (const std::runtime_error&) {
      // None yet: make it.
    }
  }
  try {
    cluster::init_cluster(conn, c, a.replace);
  } catch (const std::runtime_error& e) {
    throw CommandError(e.what());
  }
  std::cout << "cluster \"" << c.array << "\": " << c.dims[0] << "x" << c.dims[1] << "x" << c.dims[2] << " in bricks of "
            << a.brick << ", " << c.shards() << " shards, R" << c.replicas << "\n";
  const int ghost = cluster::ghost_bricks(c.map, c.missing);
  for (int k = 0; k < c.shards(); ++k) {
    const auto& r = c.map.shards[std::size_t(k)];
    const PointBox w = cluster::shard_window(c.map, k, ghost);
    std::cout << "  shard " << k << ": bricks [" << r.lo[0] << "," << r.hi[0] << ")x[" << r.lo[1] << "," << r.hi[1]
              << ")x[" << r.lo[2] << "," << r.hi[2] << "), window " << w.size[0] << "x" << w.size[1] << "x" << w.size[2]
              << " samples (ghost " << ghost << " brick" << (ghost == 1 ? "" : "s") << ")\n";
  }
  if (!volume.values.empty()) {
    const std::uint64_t n = send_volume(conn, c, volume);
    std::cout << "  " << a.init << ": " << n << " frames sent and acknowledged\n";
  }
}

struct StatusArgs {
  BusArgs bus;
  bool json = false;
};

void run_status(const StatusArgs& a) {
  auto conn = connect_bus(a.bus, "isostream-cluster-status");
  cluster::ClusterConfig c;
  std::vector<cluster::ShardStatus> st;
  try {
    c = cluster::read_config(conn, a.bus.cluster);
    st = cluster::read_status(conn, c);
  } catch (const std::runtime_error& e) {
    throw CommandError(e.what());
  }
  const auto now_ms = std::chrono::duration_cast<std::chrono::milliseconds>(
                          std::chrono::system_clock::now().time_since_epoch()).count();
  if (a.json) {
    std::cout << "{\"array\":\"" << c.array << "\",\"shards\":[";
    for (std::size_t i = 0; i < st.size(); ++i) {
      const auto& s = st[i];
      // lag: stream messages not yet acknowledged by the shard; null while unknown.
      const std::string lag = s.consumer && s.stream_known
                                  ? std::to_string(s.stream_last_seq - std::min(s.stream_last_seq, s.consumer->ack_floor))
                                  : std::string("null");
      std::cout << (i ? "," : "") << "{\"shard\":" << s.shard << ",\"lease\":" << (s.lease_owner ? "\"" + *s.lease_owner + "\"" : "null")
                << ",\"epoch\":" << (s.ad ? s.ad->epoch : 0) << ",\"publish\":\"" << (s.ad ? s.ad->publish : "")
                << "\",\"stream_last_seq\":" << (s.stream_known ? std::to_string(s.stream_last_seq) : std::string("null"))
                << ",\"lag\":" << lag << "}";
    }
    std::cout << "]}\n";
    return;
  }
  std::cout << "cluster \"" << c.array << "\": " << c.dims[0] << "x" << c.dims[1] << "x" << c.dims[2] << ", iso "
            << c.iso << ", normals " << estimator_name(c.estimator) << ", " << c.shards() << " shards, R" << c.replicas
            << "\n";
  std::printf("%-5s %-40s %-22s %-12s %10s %10s %8s\n", "shard", "lease owner", "publishes at", "epoch", "stream seq", "lag", "since");
  for (const auto& s : st) {
    const std::uint64_t acked = s.consumer ? s.consumer->ack_floor : 0;
    const std::uint64_t lag = s.stream_last_seq > acked ? s.stream_last_seq - acked : 0;
    const std::string since = s.ad ? std::to_string((now_ms - s.ad->since_unix_ms) / 1000) + " s" : "-";
    if (!s.unknown_why.empty()) std::printf("      (shard %d's stream figures unknown just now: %s)\n", s.shard, s.unknown_why.c_str());
    std::printf("%-5d %-40s %-22s %-12llu %10llu %10llu %8s\n", s.shard,
                s.lease_owner ? s.lease_owner->c_str() : "(lapsed: no owner)", s.ad ? s.ad->publish.c_str() : "-",
                (unsigned long long)(s.ad ? s.ad->epoch % 1000000000000ull : 0), (unsigned long long)s.stream_last_seq,
                (unsigned long long)lag, since.c_str());
  }
}

}  // namespace

void add_cluster(CLI::App& app) {
  CLI::App* cmd = app.add_subcommand("cluster", "cluster mode on NATS JetStream: init a cluster, show its status");
  cmd->require_subcommand(1);
  auto ia = std::make_shared<InitArgs>();
  CLI::App* init = cmd->add_subcommand("init", "store the array's settings and shard map in the cluster; create its streams and buckets");
  init->footer(
      "Example:\n"
      "  isostream cluster init --bus nats://h1:4222,nats://h2:4222,nats://h3:4222 --shards 3 \\\n"
      "      --field marschner-lobb --n 128 --iso 0 --normals spline --missing estimate --brick 16");
  add_bus_options(init, ia->bus);
  init->add_option("--shards", ia->shards, "how many shard daemons split the grid")->required()->check(CLI::Range(1, 4096));
  init->add_option("--field", ia->source.field, "start from a built-in field: " + field_names());
  init->add_option("--n", ia->source.n, "samples along the longest axis of --field")->capture_default_str()->check(CLI::Range(2, 4096));
  init->add_option("--init", ia->init, "start from a volume file (sent to the shards as frames)");
  init->add_option("--dims", ia->source.dims, "grid dims for an empty start (all samples missing), or of a raw --init")->expected(3);
  init->add_option("--dtype", ia->source.dtype, "dtype of a raw --init volume");
  init->add_option("--spacing", ia->source.spacing, "grid spacing hx hy hz")->expected(3);
  init->add_option("--origin", ia->origin, "grid origin x y z")->expected(3);
  init->add_option("--iso", ia->iso, "isovalue")->capture_default_str();
  init->add_option("--normals", ia->normals, "orientation estimator")->check(CLI::IsMember(estimator_names()))->capture_default_str();
  add_missing_options(*init, ia->missing, true);
  init->add_option("--hold-ms", ia->hold_ms, "--missing hold: how long a dropped-out sample keeps its last value")->capture_default_str();
  init->add_option("--history-frames", ia->history_frames,
                   "--missing estimate: for how many frames a dropped-out sample's own history enters its estimate; 0 = "
                   "from its neighbours only")
      ->capture_default_str()->check(CLI::Range(0, int(kMaxHistoryAge) - 1));
  init->add_option("--brick", ia->brick, "cells per brick edge")->capture_default_str()->check(CLI::Range(1, 1024));
  init->add_option("--replicas", ia->replicas, "replicas of every stream and bucket (default: 3, or fewer bus URLs)")->check(CLI::Range(1, 5));
  init->add_option("--stream-max-bytes", ia->stream_max_bytes, "each shard stream's size limit (oldest frames dropped)")->capture_default_str();
  init->add_option("--lease-ms", ia->lease_ms, "a shard lease lapses this long after its owner's last renewal")->capture_default_str()->check(CLI::Range(300, 600000));
  init->add_flag("--replace", ia->replace, "delete an existing cluster of this name (its frames too) and start anew");
  init->add_flag("--if-absent", ia->if_absent, "do nothing (and succeed) when the cluster exists already (for a one-shot init service)");
  init->callback([ia] { run_init(*ia); });

  auto sa = std::make_shared<StatusArgs>();
  CLI::App* status = cmd->add_subcommand("status", "shards, lease owners, where they publish, epochs, stream lag");
  add_bus_options(status, sa->bus);
  status->add_flag("--json", sa->json, "one JSON object on stdout");
  status->callback([sa] { run_status(*sa); });
}

}  // namespace isostream::cli
