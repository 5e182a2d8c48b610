// extract_loop: classify + extract_with_normals on one input, 15 calls with
// reused buffers (warm), the median and the minimum. For A/B runs of two
// builds of core/ pinned to one vCPU and alternated (docs/PERFORMANCE.md,
// "Session 16"), where a whole `isostream-bench --sections paired` run is too
// coarse. Run from the repository root (mri-head reads ../shared/data).
//   isostream-extract-loop marschner-lobb|sphere|mri-head ESTIMATOR THREADS
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "isostream/extract_normals.hpp"
#include "isostream/fields.hpp"
#include "isostream/io/volume_io.hpp"

using namespace iso;

int main(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: isostream-extract-loop marschner-lobb|sphere|mri-head ESTIMATOR THREADS\n");
    return 2;
  }
  const std::string input = argv[1];
  const auto estimator = parse_estimator(argv[2]);
  const int threads = std::atoi(argv[3]);
  if (!estimator || threads < 1 || (input != "marschner-lobb" && input != "sphere" && input != "mri-head")) {
    std::fprintf(stderr, "isostream-extract-loop: unknown input, estimator or thread count\n");
    return 2;
  }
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
  for (int rep = 0; rep < 15; ++rep) {
    const auto a = std::chrono::steady_clock::now();
    classify(g, iso, cls, threads);
    extract_with_normals(g, cls, iso, opt, threads, mesh, buffers);
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - a).count());
  }
  std::sort(ms.begin(), ms.end());
  std::printf("%s %s %d threads: median %.2f ms, min %.2f ms (%zu vertices)\n", input.c_str(), argv[2], threads,
              ms[ms.size() / 2], ms.front(), mesh.vertex_count());
}
