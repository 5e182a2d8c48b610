// gateway.cpp: a sensor gateway in a few dozen lines. It fills an NX x NY x NZ
// array with a sphere's distance field, sends it as 8^3 boxes (every tenth
// sample missing), and waits until isostreamd has acknowledged every frame.
//   example_gateway FRAMES PUBLISH SNAPSHOT NX NY NZ
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>

#include <zmq.hpp>

#include "isostream/gateway/gateway_link.hpp"

int main(int argc, char** argv) {
  if (argc != 7) {
    std::fprintf(stderr, "usage: %s FRAMES PUBLISH SNAPSHOT NX NY NZ\n", argv[0]);
    return 2;
  }
  const int n[3] = {std::atoi(argv[4]), std::atoi(argv[5]), std::atoi(argv[6])};
  isostream::gateway::LinkOptions options;
  options.frames_endpoint = argv[1];
  options.publish_endpoint = argv[2];
  options.snapshot_endpoint = argv[3];
  zmq::context_t ctx;
  isostream::gateway::GatewayLink link(ctx, options, "example-gw", 0);
  try {
    std::uint64_t seq = link.open();  // continues after what the daemon already applied
    const int b = 8;
    for (int z0 = 0; z0 < n[2]; z0 += b)
      for (int y0 = 0; y0 < n[1]; y0 += b)
        for (int x0 = 0; x0 < n[0]; x0 += b) {
          isostream::proto::SensorFrame f;
          f.frame_seq = seq++;
          f.box.lo = {x0, y0, z0};
          f.box.size = {std::min(b, n[0] - x0), std::min(b, n[1] - y0), std::min(b, n[2] - z0)};
          for (int z = z0; z < z0 + f.box.size[2]; ++z)
            for (int y = y0; y < y0 + f.box.size[1]; ++y)
              for (int x = x0; x < x0 + f.box.size[0]; ++x) {
                const double dx = x - n[0] / 2.0, dy = y - n[1] / 2.0, dz = z - n[2] / 2.0;
                const bool missing = (x * 7 + y * 3 + z) % 10 == 0;
                f.samples.push_back(missing ? std::numeric_limits<float>::quiet_NaN()
                                            : float(std::sqrt(dx * dx + dy * dy + dz * dz) - n[0] / 3.0));
              }
          link.send(std::move(f));
        }
    if (!link.flush(std::chrono::seconds(30))) {
      std::fprintf(stderr, "not every frame was acknowledged within 30 s\n");
      return 1;
    }
  } catch (const isostream::gateway::LinkError& e) {
    std::fprintf(stderr, "%s\n", e.what());
    return 1;
  }
  std::printf("frames acknowledged up to %llu, daemon applied %llu\n", (unsigned long long)link.acked_seq(),
              (unsigned long long)link.stats().daemon_applied);
  return 0;
}
