// isostream gateway: a simulated (or replaying) sensor gateway pushing
// frames to isostreamd.
#include <zmq.hpp>

#include <chrono>
#include <iostream>
#include <memory>
#include <thread>

#include "commands.hpp"
#include "isostream/cli/env.hpp"
#include "isostream/cli/source_options.hpp"
#include "isostream/client/gateway.hpp"
#include "isostream/client/recording.hpp"
#include "isostream/io/volume_io.hpp"
#include "isostream/proto/codec.hpp"
#include "isostream/proto/transport.hpp"

namespace iso::cli {

namespace {

struct GatewayArgs {
  SourceOptions source;
  std::string volume, replay, record, save_grid;
  std::string evolve = "drift";
  double period = 8;
  std::string endpoint = "tcp://127.0.0.1:5558";
  client::FrameBuilder fb;
  client::FaultModel faults;
  double rate = 100;
  std::uint64_t count = 0;
  double duration = 0;
  double connect_timeout = 5;
};

void run(GatewayArgs a) {
  using Clock = std::chrono::steady_clock;
  std::unique_ptr<client::SampleSource> src;
  std::vector<proto::SensorFrame> replay;
  if (!a.replay.empty()) {
    replay = client::read_recording(a.replay);
    if (replay.empty()) throw CommandError(a.replay + ": recording holds no frames");
  } else if (!a.volume.empty()) {
    SourceOptions s = a.source;
    s.path = a.volume;
    src = client::make_volume_source(load_source(s));
  } else {
    const std::string name = a.source.field.empty() ? "marschner-lobb" : a.source.field;
    const auto f = parse_field(name);
    if (!f) throw CommandError("unknown field '" + name + "'");
    const client::Evolution e = a.evolve == "pulse" ? client::Evolution::Pulse
                                : a.evolve == "drift" ? client::Evolution::Drift : client::Evolution::None;
    src = client::make_field_source(*f, a.source.n, e, a.period);
  }
  std::unique_ptr<client::RecordingWriter> record;
  if (!a.record.empty()) record = std::make_unique<client::RecordingWriter>(a.record);
  Grid mirror;
  if (src && !a.save_grid.empty()) mirror = src->geometry();

  zmq::context_t ctx(1);
  zmq::socket_t push(ctx, zmq::socket_type::push);
  // immediate: queue only on completed connections, so a send times out
  // instead of buffering forever while the daemon is unreachable.
  push.set(zmq::sockopt::immediate, 1);
  push.set(zmq::sockopt::sndtimeo, int(a.connect_timeout * 1000));
  push.set(zmq::sockopt::linger, 2000);
  push.set(zmq::sockopt::sndhwm, 1000);
  push.connect(a.endpoint);

  const auto t0 = Clock::now();
  std::uint64_t sent = 0, bytes = 0;
  const std::uint64_t total = replay.empty() ? a.count : (a.count ? a.count : replay.size());
  for (std::uint64_t i = 0;; ++i) {
    if (total && i >= total) break;
    const double elapsed = std::chrono::duration<double>(Clock::now() - t0).count();
    if (a.duration > 0 && elapsed >= a.duration) break;
    if (a.rate > 0) std::this_thread::sleep_until(t0 + std::chrono::duration<double>(double(i) / a.rate));
    const double t = a.rate > 0 ? double(i) / a.rate : double(i) / 100.0;
    proto::SensorFrame f;
    if (!replay.empty()) {
      f = replay[i % replay.size()];
      f.gateway_id = a.fb.gateway_id;
      f.frame_seq = i + 1;
    } else {
      f = client::build_frame(*src, a.faults, a.fb, i, t, i + 1);
      if (!mirror.values.empty()) client::apply_frame(mirror, f);
    }
    const std::string payload = proto::encode_frame(f);
    if (record) record->write(payload);
    if (!proto::send(push, proto::frame_topic(a.fb.gateway_id), proto::make_header(proto::Kind::Frame, 0, 0), payload))
      throw CommandError("daemon unreachable at " + a.endpoint + " for " + std::to_string(a.connect_timeout) + " s");
    ++sent;
    bytes += payload.size();
  }
  const double secs = std::chrono::duration<double>(Clock::now() - t0).count();
  std::cerr << "gateway " << a.fb.gateway_id << ": sent " << sent << " frames, " << bytes << " bytes in " << secs
            << " s (" << (secs > 0 ? double(sent) / secs : 0) << " frames/s)\n";
  if (!mirror.values.empty()) {
    save_nrrd(mirror, a.save_grid);
    std::cerr << "gateway: final grid written to " << a.save_grid << "\n";
  }
}
}  // namespace

void add_gateway(CLI::App& app) {
  auto a = std::make_shared<GatewayArgs>();
  CLI::App* cmd = app.add_subcommand("gateway", "simulate or replay a sensor gateway pushing frames to isostreamd");
  cmd->footer(
      "Examples:\n"
      "  isostream gateway --field marschner-lobb --n 64 --evolve drift --dropout 0.1 --rate 200 --duration 30\n"
      "  isostream gateway --volume ../shared/data/lobster_kvs_120x120x34_uint8.nhdr --sensor-failure 0.05 --count 500\n"
      "  isostream gateway --replay frames.rec --rate 50");
  cmd->add_option("--field", a->source.field, "built-in field (default marschner-lobb): " + field_names());
  cmd->add_option("--n", a->source.n, "samples along the longest axis of the field")->capture_default_str();
  cmd->add_option("--evolve", a->evolve, "how the field changes: drift, pulse, none")
      ->check(CLI::IsMember({"drift", "pulse", "none"}))->capture_default_str();
  cmd->add_option("--period", a->period, "period of the evolution in seconds")->capture_default_str();
  cmd->add_option("--volume", a->volume, "replay a volume file as the array's readings");
  cmd->add_option("--dims", a->source.dims, "raw --volume: X Y Z")->expected(3);
  cmd->add_option("--dtype", a->source.dtype, "raw --volume: dtype");
  cmd->add_option("--replay", a->replay, "resend frames recorded with --record");
  cmd->add_option("--record", a->record, "also write every frame sent to this file");
  cmd->add_option("--save-grid", a->save_grid, "write the grid as last sent (NaN = dropout) as NRRD at the end");
  cmd->add_option("--connect", a->endpoint, "daemon frames endpoint")->capture_default_str();
  cmd->add_option("--id", a->fb.gateway_id, "gateway id")->capture_default_str();
  cmd->add_option("--array", a->fb.array_id, "array id")->capture_default_str();
  cmd->add_option("--box", a->fb.box, "frame box edge in samples")->capture_default_str()->check(CLI::Range(1, 4096));
  cmd->add_option("--rate", a->rate, "frames per second (0 = as fast as possible)")->capture_default_str();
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
  env_from_option_names(*cmd, "ISOSTREAM_GATEWAY_");
  cmd->callback([a] { run(*a); });
}

}  // namespace iso::cli
