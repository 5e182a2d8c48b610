// extract_loop: classify + extract_with_normals on one input, repeated, the
// median and the minimum. Warm (the default) reuses the classes, mesh and
// buffers across calls; fresh builds them anew for every call after handing
// freed pages back (malloc_trim), so first-touch page faults count, as in
// the bench's fresh mode. For A/B runs of two builds of core/ (bench/ab.sh
// alternates them call pair by call pair; docs/PERFORMANCE.md, "How to
// measure"), where a whole `isostream-bench --sections paired` run is
// too coarse. Run from the repository root (mri-head reads ../shared/data, the test volumes beside the checkout).
//   isostream-extract-loop marschner-lobb|sphere|mri-head ESTIMATOR THREADS [warm|fresh] [CALLS]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <malloc.h>
#include <string>
#include <vector>

#include "isostream/extract_normals.hpp"
#include "isostream/fields.hpp"
#include "isostream/io/volume_io.hpp"

using namespace isostream;

int main(int argc, char** argv) {
  if (argc < 4 || argc > 6) {
    std::fprintf(stderr,
                 "usage: isostream-extract-loop marschner-lobb|sphere|mri-head ESTIMATOR THREADS [warm|fresh] [CALLS]\n");
    return 2;
  }
  const std::string input = argv[1];
  const auto estimator = parse_estimator(argv[2]);
  const int threads = std::atoi(argv[3]);
  const std::string memory = argc > 4 ? argv[4] : "warm";
  const int calls = argc > 5 ? std::atoi(argv[5]) : 15;
  if (!estimator || threads < 1 || (input != "marschner-lobb" && input != "sphere" && input != "mri-head") ||
      (memory != "warm" && memory != "fresh") || calls < 1 || calls > 1000) {
    std::fprintf(stderr, "isostream-extract-loop: unknown input, estimator, thread count, memory mode or call count\n");
    return 2;
  }
  const bool fresh = memory == "fresh";
  Grid g;
  float iso = 0;
  if (input == "mri-head") {
    g = load_volume("../shared/data/mri_head_vispy_256x256x256_uint8.nhdr").grid;
    iso = 40;  // the bench's mri_head isovalue
  } else {
    g = sample_field(input == "sphere" ? Field::Sphere : Field::MarschnerLobb, 256);
  }
  NormalOptions opt;
  opt.method = *estimator;
  Classes cls;
  Mesh mesh;
  ExtractNormalsBuffers buffers;
  std::vector<double> ms;
  std::size_t vertices = 0;
  for (int rep = 0; rep < calls; ++rep) {
    if (fresh) {
      cls = Classes{};
      mesh = Mesh{};
      buffers = ExtractNormalsBuffers{};
      malloc_trim(0);
    }
    const auto a = std::chrono::steady_clock::now();
    classify(g, iso, cls, threads);
    extract_with_normals(g, cls, iso, opt, threads, mesh, buffers);
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - a).count());
    vertices = mesh.vertex_count();
  }
  std::sort(ms.begin(), ms.end());
  std::printf("%s %s %d threads %s: median %.2f ms, min %.2f ms (%zu vertices)\n", input.c_str(), argv[2], threads,
              memory.c_str(), ms[ms.size() / 2], ms.front(), vertices);
}
