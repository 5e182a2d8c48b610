// isostream control: changes the daemon's isovalue or estimator (a new
// epoch for every subscriber).
#include <chrono>
#include <cmath>
#include <iostream>
#include <memory>
#include <optional>

#include "commands.hpp"
#include "isostream/subscriber/clone_client.hpp"
#include "isostream/normals.hpp"

namespace isostream::cli {

void add_control(CLI::App& app) {
  auto endpoint = std::make_shared<std::string>("tcp://127.0.0.1:5556");
  auto iso = std::make_shared<std::optional<float>>();
  auto normals = std::make_shared<std::string>();
  auto curve = std::make_shared<CurveArgs>();
  CLI::App* cmd = app.add_subcommand("control", "change the daemon's isovalue or estimator (starts a new epoch)");
  cmd->footer("Example:\n  isostream control --snapshot tcp://127.0.0.1:5556 --iso 0.1 --normals lsn");
  cmd->add_option("--snapshot", *endpoint, "daemon snapshot/control endpoint")->capture_default_str();
  cmd->add_option("--iso", *iso, "new isovalue");
  cmd->add_option("--normals", *normals, "new estimator")->check(CLI::IsMember(estimator_names()));
  add_curve_options(cmd, *curve);  // with CURVE, the key must be in the daemon's operators folder
  cmd->callback([=] {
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
