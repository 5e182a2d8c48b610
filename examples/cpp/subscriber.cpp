// subscriber.cpp: follow isostreamd's live surface in a few dozen lines. It
// takes a snapshot, applies deltas for a while (resyncing by itself when it
// must), and prints the merged surface's size.
//   example_subscriber PUBLISH SNAPSHOT [SECONDS]
#include <cstdio>
#include <cstdlib>

#include <zmq.hpp>

#include "isostream/subscriber/clone_client.hpp"

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: %s PUBLISH SNAPSHOT [SECONDS]\n", argv[0]);
    return 2;
  }
  isostream::subscriber::CloneOptions options;
  options.publish_endpoint = argv[1];
  options.snapshot_endpoint = argv[2];
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(argc > 3 ? std::atoi(argv[3]) : 2);
  zmq::context_t ctx;
  isostream::subscriber::CloneClient client(ctx, options);
  try {
    client.sync();
    while (std::chrono::steady_clock::now() < until) client.poll(std::chrono::milliseconds(100));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s\n", e.what());
    return 1;
  }
  const isostream::Mesh mesh = client.store().merged();
  std::printf("epoch %llu seq %llu: %zu bricks, %zu vertices, %zu triangles\n", (unsigned long long)client.epoch(),
              (unsigned long long)client.seq(), client.store().bricks(), mesh.positions.size(),
              mesh.triangles.size() / 3);
  return 0;
}
