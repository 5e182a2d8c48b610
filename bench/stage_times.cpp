// stage_times: per-stage timing (classify, extract with a fresh mesh, each estimator), min of 5,
// single thread. Uses only API that every version of core/ has, so it can be compiled against an
// older checkout to measure before/after (docs/PERFORMANCE.md gives the commands).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include "isostream/fields.hpp"
#include "isostream/marching_cubes.hpp"
#include "isostream/normals.hpp"
using namespace isostream;
int main(int argc, char** argv) {
  const int n = argc > 1 ? std::atoi(argv[1]) : 128;
  Grid g = sample_field(Field::MarschnerLobb, n);
  double best[5] = {1e9, 1e9, 1e9, 1e9, 1e9};
  for (int rep = 0; rep < 5; ++rep) {
    auto t0 = std::chrono::steady_clock::now();
    Classes c = classify(g, 0);
    auto t1 = std::chrono::steady_clock::now();
    Mesh m = extract(g, c, 0, 1);
    auto t2 = std::chrono::steady_clock::now();
    double st[3];
    int i = 0;
    for (Estimator e : {Estimator::Central, Estimator::Spline, Estimator::Lsn}) {
      NormalOptions o; o.method = e;
      auto a = std::chrono::steady_clock::now();
      estimate_mesh_normals(g, c, 0, m, o, 1);
      st[i++] = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - a).count();
    }
    auto ms = [](auto a, auto b) { return std::chrono::duration<double, std::milli>(b - a).count(); };
    double v[5] = {ms(t0, t1), ms(t1, t2), st[0], st[1], st[2]};
    for (int k = 0; k < 5; ++k) best[k] = std::min(best[k], v[k]);
  }
  printf("classify %.2f extract %.2f central %.2f spline %.2f lsn %.2f ms (min of 5)\n", best[0], best[1], best[2], best[3], best[4]);
}
