// isostream gateway: a simulated (or replaying) sensor gateway pushing
// frames to isostreamd.
#include <pthread.h>
#include <signal.h>
#include <sys/signalfd.h>
#include <unistd.h>
#include <zmq.hpp>

#include <chrono>
#include <cmath>
#include <iostream>
#include <memory>
#include <sstream>
#include <thread>

#include "bus_options.hpp"
#include "commands.hpp"
#include "isostream/cluster/bus_gateway.hpp"
#include "isostream/cluster/cluster_client.hpp"
#include "isostream/cli/env.hpp"
#include "isostream/cli/source_options.hpp"
#include "isostream/gateway/frame_source.hpp"
#include "isostream/gateway/gateway_link.hpp"
#include "isostream/gateway/recording.hpp"
#include "isostream/io/volume_io.hpp"
#include "isostream/proto/codec.hpp"
#include "isostream/proto/transport.hpp"

namespace isostream::cli {

namespace {

struct GatewayArgs {
  SourceOptions source;
  std::string volume, replay, record, save_grid, save_truth;
  std::string evolve;  // empty: drift for a --field, none for a --volume
  double period = 8;
  gateway::LinkOptions link;
  CurveArgs curve;
  double ack_timeout = 30, resend_ms = 1000;
  bool no_acks = false;
  std::string part = "1/1";
  gateway::FrameBuilder fb;
  gateway::FaultModel faults;
  double rate = 100;
  std::string sampling = "step";
  std::uint64_t count = 0;
  double duration = 0;
  double connect_timeout = 5;
  BusArgs bus;  // --bus: send to a cluster instead of one daemon
};

// The frame loop's link: one daemon over ZeroMQ, or a cluster over the bus.
struct Link {
  virtual ~Link() = default;
  virtual void send(proto::SensorFrame f) = 0;
  virtual void pump(std::chrono::milliseconds wait) = 0;
  virtual bool flush(std::chrono::milliseconds timeout) = 0;
  virtual std::uint64_t acked_seq() const = 0;
  virtual std::size_t unacked() const = 0;
  virtual std::string summary() const = 0;
  virtual std::string bus_said() const { return {}; }  // what the bus refused, if it did
};

struct DaemonLink final : Link {
  gateway::GatewayLink link;
  bool acks;
  DaemonLink(zmq::context_t& ctx, const gateway::LinkOptions& lo, const std::string& id, std::uint32_t array)
      : link(ctx, lo, id, array), acks(lo.acks) {}
  void send(proto::SensorFrame f) override {
    try {
      link.send(std::move(f));
    } catch (const gateway::LinkError& e) {
      throw CommandError(e.what());
    }
  }
  void pump(std::chrono::milliseconds wait) override { link.pump(wait); }
  bool flush(std::chrono::milliseconds timeout) override { return link.flush(timeout); }
  std::uint64_t acked_seq() const override { return link.acked_seq(); }
  std::size_t unacked() const override { return link.unacked(); }
  std::string summary() const override {
    const auto& st = link.stats();
    return acks ? ", acked to frame_seq " + std::to_string(link.acked_seq()) + ", resent " + std::to_string(st.resent) +
                      " in " + std::to_string(st.resend_rounds) + " rounds, backpressure waits " +
                      std::to_string(st.backpressure_waits) + ", daemon applied " + std::to_string(st.daemon_applied) +
                      " of this stream"
                : std::string();
  }
};

struct ClusterLink final : Link {
  bus::Connection conn;
  std::unique_ptr<cluster::BusGateway> link;
  ClusterLink(const BusArgs& b, const std::string& id, std::uint32_t array, const gateway::LinkOptions& lo)
      : conn(connect_bus(b, "isostream-gateway-" + id)) {
    cluster::ClusterConfig config;
    try {
      config = cluster::read_config(conn, b.cluster);
    } catch (const std::runtime_error& e) {
      throw CommandError(e.what());
    }
    cluster::BusGatewayOptions o;
    o.max_unacked_pieces = lo.max_unacked;
    o.ack_timeout = lo.ack_timeout;
    try {
      link = std::make_unique<cluster::BusGateway>(conn, config, id, array, o);
    } catch (const std::invalid_argument& e) {
      throw CommandError(e.what());
    }
  }
  std::uint64_t open() { return link->open(); }
  void send(proto::SensorFrame f) override {
    try {
      link->send(std::move(f));
    } catch (const cluster::BusLinkError& e) {
      const std::string said = bus_said();
      throw CommandError(std::string(e.what()) + (said.empty() ? "" : " (the bus said: " + said + ")"));
    }
  }
  std::string bus_said() const override { return conn.last_async_error(); }
  void pump(std::chrono::milliseconds wait) override { link->pump(wait); }
  bool flush(std::chrono::milliseconds timeout) override {
    try {
      return link->flush(timeout);
    } catch (const cluster::BusLinkError&) {
      return false;
    }
  }
  std::uint64_t acked_seq() const override { return link->acked_seq(); }
  std::size_t unacked() const override { return link->unacked_frames(); }
  std::string summary() const override {
    const auto& st = link->stats();
    return ", " + std::to_string(st.pieces) + " pieces, acknowledged by the cluster to frame_seq " +
           std::to_string(link->acked_seq()) + ", replayed " + std::to_string(st.replayed) + " pieces in " + std::to_string(st.replays) + " replays, duplicates " +
           std::to_string(st.duplicates) + ", backpressure waits " + std::to_string(st.backpressure_waits);
  }
};

void run(GatewayArgs a) {
  using Clock = std::chrono::steady_clock;
  {
    char slash = 0;
    std::istringstream in(a.part);
    in >> a.fb.part >> slash >> a.fb.parts;
  }
  std::unique_ptr<gateway::SampleSource> src;
  std::vector<proto::SensorFrame> replay;
  if (!a.replay.empty()) {
    replay = gateway::read_recording(a.replay);
    if (replay.empty()) throw CommandError(a.replay + ": recording holds no frames");
  } else if (!a.volume.empty()) {
    SourceOptions s = a.source;
    s.path = a.volume;
    const gateway::Evolution e = a.evolve == "pulse" ? gateway::Evolution::Pulse
                                : a.evolve == "drift" ? gateway::Evolution::Drift : gateway::Evolution::None;
    src = gateway::make_volume_source(load_source(s), e, a.period);
  } else {
    const std::string name = a.source.field.empty() ? "marschner-lobb" : a.source.field;
    const auto f = parse_field(name);
    if (!f) throw CommandError("unknown field '" + name + "'");
    const gateway::Evolution e = a.evolve == "pulse" ? gateway::Evolution::Pulse
                                : a.evolve == "none" ? gateway::Evolution::None : gateway::Evolution::Drift;
    src = gateway::make_field_source(*f, a.source.n, e, a.period);
  }
  std::unique_ptr<gateway::RecordingWriter> record;
  if (!a.record.empty()) record = std::make_unique<gateway::RecordingWriter>(a.record);
  Grid mirror, truth;
  if (src && !a.save_grid.empty()) mirror = src->geometry();
  // --save-truth: each sample as the source gave it when last sent, before
  // any fault: what a measurement against a live daemon compares with.
  if (src && !a.save_truth.empty()) truth = src->geometry();

  // SIGINT/SIGTERM end the run like --count would: stop sending, wait
  // (bounded by --ack-timeout) for the acks of what was sent, exit 0.
  sigset_t mask;
  sigemptyset(&mask);
  sigaddset(&mask, SIGINT);
  sigaddset(&mask, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &mask, nullptr);
  const int sfd = signalfd(-1, &mask, SFD_NONBLOCK | SFD_CLOEXEC);
  auto stop_requested = [&] {
    signalfd_siginfo si;
    return sfd >= 0 && read(sfd, &si, sizeof si) == ssize_t(sizeof si);
  };

  zmq::context_t ctx(1);
  gateway::LinkOptions lo = a.link;
  lo.acks = !a.no_acks;
  lo.connect_timeout = std::chrono::milliseconds(std::int64_t(a.connect_timeout * 1000));
  lo.ack_timeout = std::chrono::milliseconds(std::int64_t(a.ack_timeout * 1000));
  lo.resend_after = std::chrono::milliseconds(std::int64_t(a.resend_ms));
  lo.curve = load_curve(a.curve);
  if (const std::string key_name = proto::certificate_name(a.curve.key);
      lo.curve.enabled() && key_name != a.fb.gateway_id)
    std::cerr << "gateway " << a.fb.gateway_id << ": warning: --curve-key is named \"" << key_name
              << "\"; the daemon takes frames only under the name of the key that sends them (give --id " << key_name
              << ")\n";
  std::unique_ptr<Link> owned;
  std::uint64_t first_seq = 1;
  if (!a.bus.urls.empty()) {
    auto cl = std::make_unique<ClusterLink>(a.bus, a.fb.gateway_id, a.fb.array_id, lo);
    try {
      first_seq = cl->open();
    } catch (const bus::BusError& e) {
      const std::string said = cl->bus_said();
      throw CommandError(std::string(e.what()) + (said.empty() ? "" : " (the bus said: " + said + ")"));
    }
    std::cerr << "gateway " << a.fb.gateway_id << ": starting at frame_seq " << first_seq << " (cluster \""
              << a.bus.cluster << "\", acknowledged by JetStream)\n";
    owned = std::move(cl);
  } else {
    auto dl = std::make_unique<DaemonLink>(ctx, lo, a.fb.gateway_id, a.fb.array_id);
    try {
      first_seq = dl->link.open();
    } catch (const gateway::LinkError& e) {
      throw CommandError(std::string(e.what()) + " (is isostreamd running at " + lo.snapshot_endpoint + "?)");
    }
    std::cerr << "gateway " << a.fb.gateway_id << ": starting at frame_seq " << first_seq
              << (lo.acks ? " (acknowledged)" : " (fire and forget)") << "\n";
    owned = std::move(dl);
  }
  Link& link = *owned;

  const auto t0 = Clock::now();
  std::uint64_t sent = 0, bytes = 0;
  bool stopped = false;
  const std::uint64_t total = replay.empty() ? a.count : (a.count ? a.count : replay.size());
  std::uint64_t step_capture_ns = 0;
  const std::uint64_t step_frames =
      replay.empty() && a.sampling == "step" ? gateway::tiles_in_part(src->geometry().dims, a.fb) : 1;
  {
    for (std::uint64_t i = 0;; ++i) {
      if (total && i >= total) break;
      const double elapsed = std::chrono::duration<double>(Clock::now() - t0).count();
      if (a.duration > 0 && elapsed >= a.duration) break;
      if (stop_requested()) {
        stopped = true;
        break;
      }
      // --sampling step: the array samples every sensor of the part at one
      // time step and sends its boxes together, at the step's time (frame i
      // belongs to the step starting at frame `due_frame`); box: each box at
      // its own time, evenly paced.
      const std::uint64_t due_frame = step_frames > 1 ? i - i % step_frames : i;
      if (a.rate > 0) {
        // Wait for the frame's time while taking acks.
        const auto due =
            t0 + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(double(due_frame) / a.rate));
        for (auto now = Clock::now(); now < due; now = Clock::now())
          link.pump(std::chrono::duration_cast<std::chrono::milliseconds>(due - now));
      }
      const double t = a.rate > 0 ? double(due_frame) / a.rate : double(due_frame) / 100.0;
      const std::uint64_t seq = first_seq + i;
      proto::SensorFrame f;
      if (!replay.empty()) {
        f = replay[i % replay.size()];
        f.frame_seq = seq;
      } else {
        f = gateway::build_frame(*src, a.faults, a.fb, i, t, seq);
        if (i == due_frame) step_capture_ns = f.capture_unix_ns;
        if (step_frames > 1) f.capture_unix_ns = step_capture_ns;  // sampled with the step's first box
        if (!mirror.values.empty()) gateway::apply_frame(mirror, f);
        if (!truth.values.empty())
          for (int z = f.box.lo[2]; z < f.box.lo[2] + f.box.size[2]; ++z)
            for (int y = f.box.lo[1]; y < f.box.lo[1] + f.box.size[1]; ++y)
              for (int x = f.box.lo[0]; x < f.box.lo[0] + f.box.size[0]; ++x) {
                const float v = src->value(x, y, z, t);
                const std::size_t p = truth.index(x, y, z);
                truth.values[p] = v;
                truth.valid.set(p, !std::isnan(v));
              }
      }
      if (record) record->write(proto::encode_frame(f));
      bytes += f.samples.size() * 4;
      link.send(std::move(f));
      ++sent;
      if (i % 1000 == 999)
        std::cerr << "gateway " << a.fb.gateway_id << ": " << sent << " frames sent, acked to " << link.acked_seq()
                  << ", " << link.unacked() << " waiting\n";
    }
  }
  const bool all_acked = link.flush(lo.ack_timeout);
  if (sfd >= 0) close(sfd);
  const double secs = std::chrono::duration<double>(Clock::now() - t0).count();
  std::cerr << "gateway " << a.fb.gateway_id << ": sent " << sent << " frames, " << bytes << " sample bytes in " << secs
            << " s (" << (secs > 0 ? double(sent) / secs : 0) << " frames/s)" << link.summary()
            << (stopped ? " (stopped by signal)" : "") << "\n";
  if (!mirror.values.empty()) {
    save_nrrd(mirror, a.save_grid);
    std::cerr << "gateway: final grid written to " << a.save_grid << "\n";
  }
  if (!truth.values.empty()) {
    save_nrrd(truth, a.save_truth);
    std::cerr << "gateway: the fault-free field as last sent written to " << a.save_truth << "\n";
  }
  if (!all_acked)
    throw CommandError(std::to_string(link.unacked()) + " frames not acknowledged within --ack-timeout " +
                       std::to_string(a.ack_timeout) + " s (last acked frame_seq " + std::to_string(link.acked_seq()) + ")" +
                       (link.bus_said().empty() ? std::string() : "; the bus said: " + link.bus_said()));
}
}  // namespace

void add_gateway(CLI::App& app) {
  auto a = std::make_shared<GatewayArgs>();
  CLI::App* cmd = app.add_subcommand("gateway", "simulate or replay a sensor gateway pushing frames to isostreamd");
  cmd->footer(
      "Examples:\n"
      "  isostream gateway --field marschner-lobb --n 64 --evolve drift --dropout 0.1 --rate 200 --duration 30\n"
      "  isostream gateway --volume lobster_kvs_120x120x34_uint8.nhdr --sensor-failure 0.05 --count 500\n"
      "  isostream gateway --replay frames.rec --rate 50\n"
      "  isostream gateway --bus nats://h1:4222,nats://h2:4222 --field marschner-lobb --n 128 --dropout 0.1");
  cmd->add_option("--field", a->source.field, "built-in field (default marschner-lobb): " + field_names());
  cmd->add_option("--n", a->source.n, "samples along the longest axis of the field")->capture_default_str();
  cmd->add_option("--evolve", a->evolve,
                  "how the readings change over time: drift (along x; a --volume by up to half a sample), pulse "
                  "(the level moves; a --volume's intensity), none. Default: drift for a --field, none for a --volume")
      ->check(CLI::IsMember({"drift", "pulse", "none"}));
  cmd->add_option("--period", a->period, "period of the evolution in seconds")->capture_default_str();
  cmd->add_option("--volume", a->volume, "replay a volume file as the array's readings");
  cmd->add_option("--dims", a->source.dims, "raw --volume: X Y Z")->expected(3);
  cmd->add_option("--dtype", a->source.dtype, "raw --volume: dtype");
  cmd->add_option("--replay", a->replay, "resend frames recorded with --record");
  cmd->add_option("--record", a->record, "also write every frame sent to this file");
  cmd->add_option("--save-grid", a->save_grid, "write the grid as last sent (NaN = dropout) as NRRD at the end");
  cmd->add_option("--save-truth", a->save_truth,
                  "write, as NRRD at the end, each sample as the source gave it when last sent, without any fault "
                  "(dropouts, failures, bursts, stuck sensors, noise): the complete current field to measure against");
  cmd->add_option("--connect", a->link.frames_endpoint, "daemon frames endpoint")->capture_default_str();
  cmd->add_option("--publish", a->link.publish_endpoint, "daemon PUB endpoint (acks)")->capture_default_str();
  cmd->add_option("--snapshot", a->link.snapshot_endpoint, "daemon request endpoint (where the stream stands at start)")->capture_default_str();
  cmd->add_flag("--no-acks", a->no_acks, "fire and forget: no acks, no resends, frames lost in a daemon crash stay lost");
  cmd->add_option("--max-unacked", a->link.max_unacked, "frames kept until acknowledged; then sending waits (backpressure)")->capture_default_str()->check(CLI::Range(std::size_t(1), std::size_t(10000000)));
  add_curve_options(cmd, a->curve);  // with CURVE, the key's name must be --id
  cmd->add_option("--ack-timeout", a->ack_timeout, "give up (exit non-zero) when nothing is acknowledged for this long (s)")->capture_default_str()->check(CLI::Range(0.1, 86400.0));
  cmd->add_option("--resend-ms", a->resend_ms, "resend the unacknowledged frames when acks stall this long")->capture_default_str()->check(CLI::Range(10.0, 600000.0));
  cmd->add_option("--id", a->fb.gateway_id, "gateway id")->capture_default_str();
  cmd->add_option("--array", a->fb.array_id, "array id")->capture_default_str();
  cmd->add_option("--part", a->part, "send only part K of N of the array (K/N, contiguous slabs along z), e.g. 1/2")
      ->check([](const std::string& v) {
        int k = 0, n = 0;
        char slash = 0;
        std::istringstream in(v);
        return (in >> k >> slash >> n) && in.eof() && slash == '/' && n >= 1 && n <= 4096 && k >= 1 && k <= n
                   ? std::string()
                   : std::string("--part wants K/N with 1 <= K <= N <= 4096");
      });
  cmd->add_option("--box", a->fb.box, "frame box edge in samples")->capture_default_str()->check(CLI::Range(1, 4096));
  cmd->add_option("--rate", a->rate, "frames per second (0 = as fast as possible)")->capture_default_str();
  cmd->add_option("--sampling", a->sampling,
                  "step: every box of a time step sampled at the same time and sent together, as a real array does; "
                  "box: each box sampled and sent at its own time")
      ->capture_default_str()
      ->check(CLI::IsMember({"step", "box"}));
  cmd->add_option("--count", a->count, "frames to send (0 and no --duration: until stopped)");
  cmd->add_option("--duration", a->duration, "seconds to run (0 and no --count: until stopped)");
  cmd->add_option("--connect-timeout", a->connect_timeout, "give up when the daemon is unreachable this long (s)")->capture_default_str();
  cmd->add_option("--dropout", a->faults.dropout, "independent per-sample loss probability")->check(CLI::Range(0.0, 1.0));
  cmd->add_option("--sensor-failure", a->faults.sensor_failure, "probability a sensor is down in a failure window")->check(CLI::Range(0.0, 1.0));
  cmd->add_option("--failure-frames", a->faults.failure_frames, "failure window length in sweeps")->capture_default_str();
  cmd->add_option("--burst", a->faults.burst, "probability a frame loses a sub-box")->check(CLI::Range(0.0, 1.0));
  cmd->add_option("--burst-size", a->faults.burst_size, "edge of a lost sub-box")->capture_default_str();
  cmd->add_option("--stuck", a->faults.stuck, "fraction of sensors stuck at their first value")->check(CLI::Range(0.0, 1.0));
  cmd->add_option("--noise", a->faults.noise, "additive Gaussian noise sigma (value units)");
  cmd->add_option("--seed", a->faults.seed, "seed of every fault model")->capture_default_str();
  add_bus_options(cmd, a->bus, false);
  env_from_option_names(*cmd, "ISOSTREAM_GATEWAY_");
  cmd->callback([a] { run(*a); });
}

}  // namespace isostream::cli
