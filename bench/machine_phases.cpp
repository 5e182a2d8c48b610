// machine_phases: is this machine giving two independent cores right now?
//
// Second by second, for SECONDS windows (default 30): a dependent pointer
// chase over 256 KiB (an L2-sized ring) and a dependent floating-point loop
// on each vCPU alone, the same chase on both at once, and extract_with_normals (central, Marschner-Lobb 256^3,
// best of 3) pinned to each vCPU alone and on both. A window is
//   "independent" when both 1-thread times are within 15 % of the run's best
//                 and 2 threads beat the faster by at least 1.3x;
//   "shared"      when both 1-thread times are that fast but 2 threads do
//                 not reach 1.15x: the two vCPUs slow each other as
//                 hyperthreads of one core would;
//   "slowed"      when a 1-thread time is more than 15 % above the best (a
//                 vCPU slowed on its own: its L2 chase latency up, its
//                 compute loop not).
// The summary counts the windows of each kind and gives the 2-thread
// speed-up's median in the independent ones: the only ones in which a
// 2-thread figure says something about our code.
#include <sched.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <numeric>
#include <random>
#include <thread>
#include <vector>

#include "isostream/extract_normals.hpp"
#include "isostream/fields.hpp"
#include "isostream/marching_cubes.hpp"

using namespace isostream;
using Clock = std::chrono::steady_clock;

namespace {

void pin(const std::vector<int>& cpus) {
  cpu_set_t set;
  CPU_ZERO(&set);
  for (int c : cpus) CPU_SET(c, &set);
  sched_setaffinity(0, sizeof set, &set);
}

// A random cyclic order of the cache lines of `bytes`, one index per line.
std::vector<std::uint32_t> ring(std::size_t bytes) {
  const std::size_t lines = bytes / 64;
  std::vector<std::uint32_t> order(lines);
  std::iota(order.begin(), order.end(), 0u);
  std::shuffle(order.begin() + 1, order.end(), std::mt19937(1));
  std::vector<std::uint32_t> next(lines * 16);
  for (std::size_t i = 0; i < lines; ++i) next[order[i] * 16] = order[(i + 1) % lines] * 16;
  return next;
}

// ns per dependent load.
double chase(const std::vector<std::uint32_t>& next, long steps) {
  std::uint32_t p = 0;
  const auto t0 = Clock::now();
  for (long i = 0; i < steps; ++i) p = next[p];
  const double ns = std::chrono::duration<double, std::nano>(Clock::now() - t0).count() / double(steps);
  volatile std::uint32_t sink = p;
  (void)sink;
  return ns;
}

// ms for a chain of dependent multiply-adds: CPU speed without memory.
double compute_ms() {
  volatile double x = 1;
  const auto t0 = Clock::now();
  for (int i = 0; i < 20000000; ++i) x = x * 1.0000001 + 1e-9;
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  const int windows = argc > 1 ? std::max(1, std::atoi(argv[1])) : 30;
  if (std::thread::hardware_concurrency() < 2) {
    std::printf("machine_phases: needs two CPUs\n");
    return 1;
  }
  const Grid g = sample_field(Field::MarschnerLobb, 256);
  const Classes c = classify(g, 0);
  Mesh mesh;
  ExtractNormalsBuffers buffers;
  NormalOptions central;
  central.method = Estimator::Central;
  auto extract_ms = [&](int threads) {
    double best = 1e9;
    for (int r = 0; r < 3; ++r) {
      const auto t0 = Clock::now();
      extract_with_normals(g, c, 0, central, threads, mesh, buffers);
      best = std::min(best, std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
    }
    return best;
  };
  const auto l2 = ring(std::size_t(256) << 10);
  struct Window {
    double chase_alone[2], compute[2], chase_both, one[2], two;
  };
  std::vector<Window> w(static_cast<std::size_t>(windows));
  std::printf("window | L2 chase ns: cpu0  cpu1  both | compute ms: cpu0 cpu1 | extract ms: 1t cpu0  1t cpu1     2t | "
              "2t speed-up over the faster 1t\n");
  for (Window& x : w) {
    for (int cpu = 0; cpu < 2; ++cpu) {
      pin({cpu});
      x.chase_alone[cpu] = chase(l2, 2000000);
      x.compute[cpu] = compute_ms();
      x.one[cpu] = extract_ms(1);
    }
    double other = 0;
    std::thread t([&] {
      pin({1});
      other = chase(l2, 2000000);
    });
    pin({0});
    // This chase first, then the join: as two arguments of one call their
    // order would be unspecified, and a join evaluated first would time the
    // two chases one after the other instead of side by side.
    const double mine = chase(l2, 2000000);
    t.join();
    x.chase_both = std::max(mine, other);
    pin({0, 1});
    x.two = extract_ms(2);
    std::printf("%6td | %17.1f %5.1f %5.1f | %16.0f %4.0f | %19.1f %8.1f %6.1f | %5.2f\n", &x - w.data(), x.chase_alone[0],
                x.chase_alone[1], x.chase_both, x.compute[0], x.compute[1], x.one[0], x.one[1], x.two,
                std::min(x.one[0], x.one[1]) / x.two);
    std::fflush(stdout);
  }
  double best = 1e9;
  for (const Window& x : w) best = std::min({best, x.one[0], x.one[1]});
  int independent = 0, shared = 0, slowed = 0, other = 0;
  std::vector<double> speedups;
  for (const Window& x : w) {
    const bool fast = std::max(x.one[0], x.one[1]) <= 1.15 * best;
    const double s = std::min(x.one[0], x.one[1]) / x.two;
    if (!fast) ++slowed;
    else if (s >= 1.3) {
      ++independent;
      speedups.push_back(s);
    } else if (s < 1.15) ++shared;
    else ++other;
  }
  std::printf("summary: %d windows; best 1-thread %.1f ms; independent %d (2-thread speed-up median %.2f), "
              "shared %d, slowed %d, between %d\n",
              windows, best, independent, median(speedups), shared, slowed, other);
  return 0;
}
