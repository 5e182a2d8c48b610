// isostream-bench: every performance figure in docs/PERFORMANCE.md.
//   extract      full extraction + normals vs vtkFlyingEdges3D (same process)
//   orient       the orientation pass alone, LSN vs spline (the paper's Table 6)
//   incremental  one brick / 1 % / 10 % of the bricks vs a full extraction
//   e2e          loopback TCP: frames/s, MB/s, frame-in -> delta-out latency
//   curve        the e2e throughput and latency with CURVE + ZAP on vs off, same run
//   memory       bytes per sample / vertex, peak RSS (use --memory N alone)
//   durable      acknowledged frames/s and send->ack latency without a state
//                store, with --sync full and periodic; store bytes per sample;
//                restart time from a 256^3 store to the first snapshot served
// Microbenchmarks use Google Benchmark (median of repetitions); a summary
// table of ratios against the same-run baselines follows. VTK's TBB thread
// count is fixed per process, so run --threads 1 and --threads 2 separately
// (bench/run.sh does).
#include <benchmark/benchmark.h>
#include <malloc.h>
#include <sys/eventfd.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <map>
#include <memory>
#include <set>
#include <sstream>
#include <thread>

#include "cluster_bench.hpp"
#include "isostream/subscriber/clone_client.hpp"
#include "isostream/gateway/gateway_link.hpp"
#include "isostream/server/sample_blocks.hpp"
#include <filesystem>
#include "isostream/extract_normals.hpp"
#include "isostream/fields.hpp"
#include "isostream/io/volume_io.hpp"
#include "isostream/marching_cubes.hpp"
#include "mc_sweep.hpp"  // core/src: the slab phases, timed one by one (stages)
#include "isostream/normals.hpp"
#include "isostream/parallel.hpp"
#include "isostream/server/daemon.hpp"
#include "isostream/random.hpp"
#include "isostream/sparse.hpp"
#include "isostream/proto/codec.hpp"
#include "isostream/proto/curve.hpp"
#include "isostream/proto/transport.hpp"
#include "vtk_baseline.hpp"

namespace {

using namespace isostream;
using Clock = std::chrono::steady_clock;

struct Options {
  int threads = 1;
  bool quick = false;
  std::set<std::string> sections{"extract", "orient", "incremental", "e2e"};
  int memory_n = 0;
  int tick_ms = 10;
  std::string data = "../shared/data";  // real volumes (the extract section's mri_head case)
  std::vector<std::pair<std::string, float>> volumes;  // --volume FILE --iso V: the user's own cases
};

// Medians (ns) reported by Google Benchmark, by benchmark name.
class Collector : public benchmark::ConsoleReporter {
 public:
  explicit Collector(OutputOptions o) : ConsoleReporter(o) {}
  std::map<std::string, double> median_ns;
  std::map<std::string, std::map<std::string, double>> counters;  // of the median run
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs)
      if (r.run_type == Run::RT_Aggregate && r.aggregate_name == "median") {
        median_ns[r.run_name.function_name] = r.GetAdjustedRealTime() * 1e6 / 1e6;  // ms (time unit ms)
        for (const auto& [k, c] : r.counters) counters[r.run_name.function_name][k] = c.value;
      }
    ConsoleReporter::ReportRuns(runs);
  }
};

// A grid to extract from: an analytic field sampled at n^3, or a volume file
// (then `file` names it inside --data and `iso` is its isovalue).
struct Case {
  std::string name;
  Field field;
  int n;
  std::string file;
  float iso = 0;
};

std::map<std::string, std::shared_ptr<const Grid>>& grid_cache() {
  static std::map<std::string, std::shared_ptr<const Grid>> cache;  // bench-process scratch only
  return cache;
}

std::shared_ptr<const Grid> grid_for(const Case& c) {
  auto& cache = grid_cache();
  const std::string key = c.name;
  if (!cache.count(key))
    cache[key] = std::make_shared<const Grid>(c.file.empty() ? sample_field(c.field, c.n) : load_volume(c.file).grid);
  return cache[key];
}

// Minor page faults of this process so far (first touches of fresh pages).
long minor_faults() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_minflt;
}

// The two analytic fields at n^3 and, at full size, the real volume: a T1
// MRI head at its skin isovalue (eval's mri-head case), when --data has it.
std::vector<Case> extract_cases(const Options& o, int n, const char* section) {
  const std::string size = std::to_string(n);
  std::vector<Case> cases = {{"marschner-lobb-" + size, Field::MarschnerLobb, n, "", 0}, {"sphere-" + size, Field::Sphere, n, "", 0}};
  // The user's volumes (--volume FILE --iso V), once, whatever the size.
  if (n == (o.quick ? 128 : 256) || std::string(section) == "paired")
    for (const auto& [file, iso] : o.volumes)
      cases.push_back({std::filesystem::path(file).stem().string() + "-iso" + std::to_string(iso).substr(0, 6),
                       Field::Sphere, 0, file, iso});
  if (n < 256) return cases;
  const auto mri = std::filesystem::path(o.data) / "mri_head_vispy_256x256x256_uint8.nhdr";
  if (std::filesystem::exists(mri)) cases.push_back({"mri-head-256", Field::Sphere, 256, mri.string(), 40});
  else std::printf("%s: %s not found (--data DIR), the real-volume case is skipped\n", section, mri.string().c_str());
  return cases;
}

// Classification + extraction with normals into warm (or just emptied)
// buffers, as `isostream extract` runs it: the time in ms.
double timed_extraction(const Grid& g, float iso, const NormalOptions& opt, int threads, Classes& cls, Mesh& mesh,
                        ExtractNormalsBuffers& buf) {
  const auto t0 = std::chrono::steady_clock::now();
  classify(g, iso, cls, threads);
  extract_with_normals(g, cls, iso, opt, threads, mesh, buf);
  benchmark::DoNotOptimize(mesh.normals.data());
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

void register_extract(const Options& o) {
  std::vector<Case> cases = extract_cases(o, 128, "extract");
  if (!o.quick)
    for (Case& c : extract_cases(o, 256, "extract")) cases.push_back(std::move(c));
  for (const Case& c : cases) {
    for (const char* est : {"central", "lsn", "spline", "edge-trilinear", "auto"})
      for (bool fresh : {false, true}) {
        const std::string name = "extract/" + c.name + "/" + est + (fresh ? "/fresh" : "/warm");
        benchmark::RegisterBenchmark(name.c_str(), [c, est = std::string(est), fresh, o](benchmark::State& st) {
          auto g = grid_for(c);
          NormalOptions opt;
          opt.method = *parse_estimator(est);
          auto cls = std::make_unique<Classes>();
          auto mesh = std::make_unique<Mesh>();
          auto buf = std::make_unique<ExtractNormalsBuffers>();
          std::size_t tris = 0;
          long faults = 0;
          for (auto _ : st) {
            if (fresh) {
              st.PauseTiming();
              cls = std::make_unique<Classes>();
              mesh = std::make_unique<Mesh>();
              buf = std::make_unique<ExtractNormalsBuffers>();
              malloc_trim(0);  // give pages back so the next run touches fresh memory
              st.ResumeTiming();
            }
            const long f0 = minor_faults();
            classify(*g, c.iso, *cls, o.threads);
            extract_with_normals(*g, *cls, c.iso, opt, o.threads, *mesh, *buf);
            faults += minor_faults() - f0;
            tris = mesh->triangle_count();
            benchmark::DoNotOptimize(mesh->normals.data());
          }
          st.counters["triangles"] = double(tris);
          st.counters["page_faults"] = benchmark::Counter(double(faults), benchmark::Counter::kAvgIterations);
          st.counters["Mcells/s"] = benchmark::Counter(double(g->size()) * 1e-6, benchmark::Counter::kIsIterationInvariantRate);
        })->Unit(benchmark::kMillisecond)->UseRealTime()->Repetitions(o.quick ? 3 : 5)->ReportAggregatesOnly(true)->MinTime(0.2);
      }
    if (bench::vtk_available())
      for (bool fresh : {false, true}) {
        const std::string name = "vtk/" + c.name + (fresh ? "/fresh" : "/warm");
        benchmark::RegisterBenchmark(name.c_str(), [c, fresh](benchmark::State& st) {
          auto g = grid_for(c);
          bench::VtkFlyingEdges fe(*g);
          fe.run(c.iso, false);
          std::size_t tris = 0;
          long faults = 0;
          for (auto _ : st) {
            if (fresh) { st.PauseTiming(); malloc_trim(0); st.ResumeTiming(); }
            const long f0 = minor_faults();
            tris = fe.run(c.iso, fresh);
            faults += minor_faults() - f0;
          }
          st.counters["triangles"] = double(tris);
          st.counters["page_faults"] = benchmark::Counter(double(faults), benchmark::Counter::kAvgIterations);
        })->Unit(benchmark::kMillisecond)->UseRealTime()->Repetitions(o.quick ? 3 : 5)->ReportAggregatesOnly(true)->MinTime(0.2);
      }
  }
}

// ---- paired: isostream and VTK alternated run by run --------------------------
//
// The extract section times every configuration of ours, then VTK's, seconds
// apart. On a shared VM whose speed changes for minutes at a time (the same
// binary measured 45 and 70 ms an hour apart), the ratio of two such medians
// can be off by 1.5x. Here each pair times one run of ours and one of VTK's
// back to back (which goes first alternates), and the ratio is taken per
// pair: both halves of a pair see the same machine. The median of the pairs'
// ratios is the figure; min and max show the spread.

struct Paired {
  double ratio_median = 0, ratio_min = 0, ratio_max = 0;
  double a_ms = 0, b_ms = 0;  // medians of the two sides (ours and VTK's; for the speed-up, 1 and N threads)
};

double median_of(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n == 0 ? 0 : (n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]));
}

// One warm-up run of each, then `pairs` pairs of a() and b() (ms), which goes
// first alternating; the ratio a/b is taken per pair.
template <class A, class B>
Paired alternate(int pairs, A&& a, B&& b) {
  a();  // first touches, VTK's TBB start-up
  b();
  std::vector<double> ratios, ta, tb;
  for (int i = 0; i < pairs; ++i) {
    double x, y;
    if (i % 2 == 0) x = a(), y = b();
    else y = b(), x = a();
    ratios.push_back(x / y);
    ta.push_back(x);
    tb.push_back(y);
  }
  Paired r;
  r.ratio_median = median_of(ratios);
  r.ratio_min = *std::min_element(ratios.begin(), ratios.end());
  r.ratio_max = *std::max_element(ratios.begin(), ratios.end());
  r.a_ms = median_of(ta);
  r.b_ms = median_of(tb);
  return r;
}

Paired run_paired_case(const Case& c, Estimator est, bool fresh, int threads, int pairs) {
  using clock = std::chrono::steady_clock;
  const auto g = grid_for(c);
  NormalOptions opt;
  opt.method = est;
  auto cls = std::make_unique<Classes>();
  auto mesh = std::make_unique<Mesh>();
  auto buf = std::make_unique<ExtractNormalsBuffers>();
  bench::VtkFlyingEdges fe(*g);
  auto ours = [&] {
    if (fresh) {
      cls = std::make_unique<Classes>();
      mesh = std::make_unique<Mesh>();
      buf = std::make_unique<ExtractNormalsBuffers>();
      malloc_trim(0);
    }
    return timed_extraction(*g, c.iso, opt, threads, *cls, *mesh, *buf);
  };
  auto theirs = [&] {
    if (fresh) malloc_trim(0);
    const auto t0 = clock::now();
    const std::size_t tris = fe.run(c.iso, fresh);
    benchmark::DoNotOptimize(tris);
    return std::chrono::duration<double, std::milli>(clock::now() - t0).count();
  };
  return alternate(pairs, ours, theirs);
}

// Ours at 1 thread against ours at `threads`, alternated the same way (one
// process, so the figure VTK's fixed thread count cannot give): the speed-up.
Paired run_speedup_case(const Case& c, Estimator est, int threads, int pairs) {
  const auto g = grid_for(c);
  NormalOptions opt;
  opt.method = est;
  struct Side {
    Classes cls;
    Mesh mesh;
    ExtractNormalsBuffers buf;
  };
  auto one = std::make_unique<Side>(), many = std::make_unique<Side>();  // warm buffers each
  auto run = [&](Side& side, int t) { return timed_extraction(*g, c.iso, opt, t, side.cls, side.mesh, side.buf); };
  return alternate(pairs, [&] { return run(*one, 1); }, [&] { return run(*many, threads); });
}

void run_paired(const Options& o) {
  if (!bench::vtk_available()) {
    std::printf("paired: VTK is not available, nothing to compare\n");
    return;
  }
  const std::vector<Case> cases = extract_cases(o, o.quick ? 128 : 256, "paired");
  const int pairs = o.quick ? 5 : 9;
  std::printf("\n== paired (threads=%d): isostream / VTK FlyingEdges3D+normals per pair, %d alternating pairs ==\n",
              o.threads, pairs);
  for (const Case& c : cases)
    for (bool fresh : {false, true})
      for (Estimator est : kEstimators) {
        const Paired r = run_paired_case(c, est, fresh, o.threads, pairs);
        std::printf("paired/%s/%s/%s  isostream/VTK median %.2f (pairs %.2f-%.2f); medians: isostream %.1f ms, VTK %.1f ms%s\n",
                    c.name.c_str(), std::string(estimator_name(est)).c_str(), fresh ? "fresh" : "warm", r.ratio_median,
                    r.ratio_min, r.ratio_max, r.a_ms, r.b_ms, r.ratio_median <= 0.75 ? "  (target <= 0.75 met)" : "");
      }
  if (o.threads < 2) return;
  std::printf("\n== paired speed-up: isostream at 1 thread / at %d threads per pair, warm, %d alternating pairs ==\n",
              o.threads, pairs);
  for (const Case& c : cases)
    for (Estimator est : kEstimators) {
      const Paired r = run_speedup_case(c, est, o.threads, pairs);
      std::printf("speedup/%s/%s  %.2fx median (pairs %.2f-%.2f); medians: 1 thread %.1f ms, %d threads %.1f ms%s\n",
                  c.name.c_str(), std::string(estimator_name(est)).c_str(), r.ratio_median, r.ratio_min, r.ratio_max,
                  r.a_ms, o.threads, r.b_ms, r.ratio_median >= 1.7 ? "  (target >= 1.7 met)" : "");
    }
}

void register_orient(const Options& o) {
  const int n = o.quick ? 96 : 256;
  for (auto [name, f] : {std::pair{"flower", Field::Flower}, std::pair{"six-peaks", Field::SixPeaks},
                         std::pair{"marschner-lobb", Field::MarschnerLobb}})
    for (const char* est : {"lsn", "spline", "auto"}) {
      const std::string bname = std::string("orient/") + name + "/" + est;
      benchmark::RegisterBenchmark(bname.c_str(), [f = f, n, est = std::string(est), name = std::string(name)](benchmark::State& st) {
        static std::map<std::string, std::shared_ptr<std::pair<SparseGrid, Mesh>>> prepared;
        auto& p = prepared[name];
        if (!p) {
          SparseGrid sp = sparse_convert(sample_field(f, n), 0);
          Mesh m = extract(sp.grid, sp.classes, 0);
          p = std::make_shared<std::pair<SparseGrid, Mesh>>(std::move(sp), std::move(m));
        }
        NormalOptions opt;
        opt.method = *parse_estimator(est);
        for (auto _ : st) {
          estimate_mesh_normals(p->first.grid, p->first.classes, 0, p->second, opt, 1);  // single thread, as the paper times it
          benchmark::DoNotOptimize(p->second.normals.data());
        }
        st.counters["vertices"] = double(p->second.vertex_count());
      })->Unit(benchmark::kMillisecond)->UseRealTime()->Repetitions(5)->ReportAggregatesOnly(true)->MinTime(0.2);
    }
}

void register_incremental(const Options& o) {
  const int n = o.quick ? 128 : 256;
  auto base = std::make_shared<const Grid>(sample_field(Field::MarschnerLobb, n));
  auto surface = std::make_shared<server::LiveSurface>(*base, 0, NormalOptions{}, 16);
  surface->remesh(o.threads);
  const Index3 nb = surface->brick_counts();
  // Bricks the surface passes through, in a fixed pseudo-random order.
  std::vector<int> active;
  {
    Classes c = classify(*base, 0);
    for (int b = 0; b < nb[0] * nb[1] * nb[2]; ++b) {
      const Index3 bc{b % nb[0], (b / nb[0]) % nb[1], b / (nb[0] * nb[1])};
      Mesh m;
      ExtractWorkspace ws;
      extract_box(*base, c, 0, {{bc[0] * 16, bc[1] * 16, bc[2] * 16}, {bc[0] * 16 + 16, bc[1] * 16 + 16, bc[2] * 16 + 16}}, m, ws);
      if (m.triangle_count() > 50) active.push_back(b);
    }
    std::sort(active.begin(), active.end(), [](int a, int b) { return (a * 2654435761u) % 1000003 < (b * 2654435761u) % 1000003; });
  }
  const int total = nb[0] * nb[1] * nb[2];
  // The interior 12^3 samples of brick b: exactly that brick's cells and
  // normals read them.
  auto interior_box = [nb, base](int b) {
    const Index3 bc{b % nb[0], (b / nb[0]) % nb[1], b / (nb[0] * nb[1])};
    PointBox box{{bc[0] * 16 + 2, bc[1] * 16 + 2, bc[2] * 16 + 2}, {12, 12, 12}};
    for (int a = 0; a < 3; ++a) box.size[a] = std::max(0, std::min(12, base->dims[a] - box.lo[a]));
    return box;
  };
  for (auto [label, count] : {std::pair{"1brick", 1}, std::pair{"1pct", std::max(1, total / 100)},
                              std::pair{"10pct", std::max(1, total / 10)}}) {
    const std::string name = std::string("incremental/") + label;
    auto flips = std::make_shared<std::size_t>(0);  // outlives the repetitions, as the surface does
    benchmark::RegisterBenchmark(name.c_str(), [=](benchmark::State& st) {
      // Each frame moves the surface inside the interior 12^3 samples of a
      // brick (so exactly that brick reads them); alternate two offsets so
      // every iteration changes the mesh.
      std::size_t published = 0, frame_vertices = 0;
      for (auto _ : st) {
        st.PauseTiming();
        const float shift = ((*flips)++ % 2) ? 0.02f : -0.02f;
        std::vector<std::pair<PointBox, std::vector<float>>> writes;
        for (int i = 0; i < count && i < int(active.size()); ++i) {
          const PointBox box = interior_box(active[std::size_t(i)]);
          std::vector<float> v;
          for (int z = 0; z < box.size[2]; ++z)
            for (int y = 0; y < box.size[1]; ++y)
              for (int x = 0; x < box.size[0]; ++x)
                v.push_back(base->values[base->index(box.lo[0] + x, box.lo[1] + y, box.lo[2] + z)] + shift);
          writes.push_back({box, std::move(v)});
        }
        st.ResumeTiming();
        for (auto& [box, v] : writes) surface->write(box, v);
        const auto changes = surface->remesh(o.threads);
        published = changes.size();
        frame_vertices = 0;
        for (const auto& c : changes) frame_vertices += c.mesh.vertex_count();
      }
      st.counters["bricks_published"] = double(published);
      // The share of the surface the frame re-extracted: its bricks' vertices
      // over all bricks' (both count a vertex on a brick face once per brick).
      st.counters["vertex_share"] = double(frame_vertices) / double(std::max<std::size_t>(1, surface->total_vertices()));
    })->Unit(benchmark::kMillisecond)->UseRealTime()->Repetitions(5)->ReportAggregatesOnly(true)->MinTime(0.2);
  }
  // The cost of estimation: the same one-brick frames (12^3 interior samples,
  // 5 % of them dropouts, fixed) on a grid with 5 % dropouts, with holes,
  // with estimation (space-time, the default) and with spatial estimation
  // alone (--history-frames 0), in the same run.
  auto dropped = std::make_shared<const Grid>(dropout_d2(*base, 0.05, 7));
  const std::pair<const char*, int> variants[] = {{"hole", -1}, {"estimate", server::kDefaultHistoryFrames}, {"spatial", 0}};
  for (const auto& [variant, history] : variants) {
    const MissingPolicy policy = history < 0 ? MissingPolicy::Hole : MissingPolicy::Estimate;
    const std::string name = std::string("incremental/1brick-5pct/") + variant;
    server::MissingOptions mo;
    mo.policy = policy;
    mo.history_frames = std::max(0, history);
    NormalOptions opt;
    opt.method = Estimator::Auto;
    auto s5 = std::make_shared<server::LiveSurface>(*dropped, 0, opt, 16, mo);
    s5->remesh(o.threads);
    // The frame count lives as long as the surface: Google Benchmark calls
    // the function once per repetition, and a count restarting at 0 would
    // write each brick's previous values again, frames that change nothing.
    auto frames = std::make_shared<std::size_t>(0);
    benchmark::RegisterBenchmark(name.c_str(), [=](benchmark::State& st) {
      std::size_t published = 0, n = 0, bricks = 0, fill_boxes = 0;
      double refill = 0;
      const std::size_t ring = std::min<std::size_t>(active.size(), 64);
      for (auto _ : st) {
        st.PauseTiming();
        // Each brick of the ring in turn; its shift flips on every visit, so
        // every iteration changes the mesh.
        const std::size_t k = (*frames)++;
        ++n;
        const float shift = ((k / ring) % 2) ? 0.02f : -0.02f;
        const PointBox box = interior_box(active[k % ring]);
        std::vector<float> v;
        for (int z = 0; z < box.size[2]; ++z)
          for (int y = 0; y < box.size[1]; ++y)
            for (int x = 0; x < box.size[0]; ++x) {
              const std::size_t p = base->index(box.lo[0] + x, box.lo[1] + y, box.lo[2] + z);
              v.push_back(uniform01(7, 999, p) < 0.05 ? std::numeric_limits<float>::quiet_NaN() : base->values[p] + shift);
            }
        st.ResumeTiming();
        s5->write(box, v);
        published = s5->remesh(o.threads).size();
        bricks += s5->last_remesh().bricks;
        fill_boxes += s5->last_remesh().fill_boxes;
        refill += s5->last_remesh().refill_seconds;
      }
      st.counters["bricks_published"] = double(published);
      st.counters["bricks_per_frame"] = double(bricks) / double(std::max<std::size_t>(1, n));
      st.counters["refill_ms"] = 1e3 * refill / double(std::max<std::size_t>(1, n));
      // Boxes re-estimated per frame: 1 when a frame is one window.
      st.counters["fill_boxes_per_frame"] = double(fill_boxes) / double(std::max<std::size_t>(1, n));
    })->Unit(benchmark::kMillisecond)->UseRealTime()->Repetitions(5)->ReportAggregatesOnly(true)->MinTime(0.2);
  }
  benchmark::RegisterBenchmark("incremental/full", [=](benchmark::State& st) {
    Classes cls;
    Mesh mesh;
    ExtractBuffers buf;
    for (auto _ : st) {
      classify(*base, 0, cls, o.threads);
      extract(*base, cls, 0, o.threads, mesh, buf);
      estimate_mesh_normals(*base, cls, 0, mesh, NormalOptions{}, o.threads);
    }
  })->Unit(benchmark::kMillisecond)->UseRealTime()->Repetitions(5)->ReportAggregatesOnly(true)->MinTime(0.2);
  // A full extraction with the normals in one sweep (what `isostream
  // extract` runs, section 1): incremental/full above is the path the
  // incremental targets were first given against, this is what a full
  // remesh costs today, so the summary prints both ratios. With
  // `alternate` the isovalue flips between 0 and 0.01, as the Control below
  // flips it.
  auto one_sweep = [&](const char* name, const NormalOptions& opt, bool alternate) {
    benchmark::RegisterBenchmark(name, [=](benchmark::State& st) {
      Classes cls;
      Mesh mesh;
      ExtractNormalsBuffers buf;
      std::size_t k = 0;
      for (auto _ : st) {
        const float iso = alternate && k++ % 2 ? 0.01f : 0.0f;
        classify(*base, iso, cls, o.threads);
        extract_with_normals(*base, cls, iso, opt, o.threads, mesh, buf);
      }
    })->Unit(benchmark::kMillisecond)->UseRealTime()->Repetitions(5)->ReportAggregatesOnly(true)->MinTime(0.2);
  };
  one_sweep("incremental/full-one-sweep", NormalOptions{}, false);
  // A Control (new isovalue) in the daemon: every brick re-extracted (auto,
  // the daemon's default), against the one-sweep extraction of the whole
  // grid with the same estimator and isovalues.
  NormalOptions auto_opt;
  auto_opt.method = Estimator::Auto;
  auto live = std::make_shared<server::LiveSurface>(*base, 0, auto_opt, 16);
  live->remesh(o.threads);
  auto calls = std::make_shared<std::size_t>(0);
  benchmark::RegisterBenchmark("incremental/control-auto", [=](benchmark::State& st) {
    std::size_t changes = 0;
    for (auto _ : st) {
      live->reset_surface((*calls)++ % 2 ? 0.01f : 0.0f, auto_opt, o.threads);
      changes += live->remesh(o.threads).size();
    }
    st.counters["bricks_published"] = double(changes) / double(std::max<std::int64_t>(1, st.iterations()));
  })->Unit(benchmark::kMillisecond)->UseRealTime()->Repetitions(5)->ReportAggregatesOnly(true)->MinTime(0.2);
  one_sweep("incremental/full-one-sweep-auto", auto_opt, true);
}

// ---- end to end over loopback TCP -------------------------------------------------

struct E2E {
  double frames_per_s = 0, mb_per_s = 0, median_ms = 0, p99_ms = 0;
  std::size_t frames = 0;
};

proto::SensorFrame frame_of(const Grid& g, const std::string& gw, std::uint64_t seq, Index3 lo, int edge, float shift) {
  proto::SensorFrame f;
  f.gateway_id = gw;
  f.frame_seq = seq;
  f.box = {lo, {edge, edge, edge}};
  for (int z = 0; z < edge; ++z)
    for (int y = 0; y < edge; ++y)
      for (int x = 0; x < edge; ++x) f.samples.push_back(g.values[g.index(lo[0] + x, lo[1] + y, lo[2] + z)] + shift);
  return f;
}

std::string frame_payload(const Grid& g, const std::string& gw, std::uint64_t seq, Index3 lo, int edge, float shift) {
  return proto::encode_frame(frame_of(g, gw, seq, lo, edge, shift));
}

// A daemon on three loopback ports from port_base, at the bench's threads and tick.
server::DaemonConfig loopback_config(const Options& o, int port_base) {
  server::DaemonConfig cfg;
  cfg.frames_endpoint = "tcp://127.0.0.1:" + std::to_string(port_base);
  cfg.publish_endpoint = "tcp://127.0.0.1:" + std::to_string(port_base + 1);
  cfg.snapshot_endpoint = "tcp://127.0.0.1:" + std::to_string(port_base + 2);
  cfg.threads = o.threads;
  cfg.tick_ms = o.tick_ms;
  return cfg;
}

// CURVE for run_e2e: a server key, a key per gateway name (allowed as a
// gateway), and one subscriber key, in a scratch folder.
struct CurveSetup {
  std::filesystem::path dir;
  server::SecurityOptions security;
  proto::CurveClient client(const std::string& name) const {
    return proto::load_curve_client((dir / "server.key").string(), (dir / (name + ".key_secret")).string());
  }
};

CurveSetup make_curve_setup(const std::vector<std::string>& gateways) {
  CurveSetup c;
  c.dir = std::filesystem::temp_directory_path() / ("isostream_bench_curve_" + std::to_string(::getpid()));
  std::filesystem::remove_all(c.dir);
  proto::write_certificate_pair(c.dir.string(), "server");
  proto::write_certificate_pair(c.dir.string(), "sub");
  std::filesystem::create_directories(c.dir / "gateways");
  std::filesystem::create_directories(c.dir / "subscribers");
  std::filesystem::copy_file(c.dir / "sub.key", c.dir / "subscribers" / "sub.key");
  for (const auto& g : gateways) {
    proto::write_certificate_pair(c.dir.string(), g);
    std::filesystem::copy_file(c.dir / (g + ".key"), c.dir / "gateways" / (g + ".key"));
  }
  c.security = {(c.dir / "server.key_secret").string(), (c.dir / "gateways").string(),
                (c.dir / "subscribers").string(), ""};
  return c;
}

E2E run_e2e(const Options& o, int gateways, bool paced, int n, int port_base, const CurveSetup* curve = nullptr) {
  Grid g = sample_field(Field::MarschnerLobb, n);
  server::LiveSurface surface(g, 0, NormalOptions{}, 16);
  // Bricks the surface passes through: frames move the surface inside them.
  std::vector<Index3> busy;
  for (const auto& b : surface.remesh(o.threads))
    if (b.mesh.triangle_count() > 200) busy.push_back(b.coords);
  server::Metrics metrics;
  server::DaemonConfig cfg = loopback_config(o, port_base);
  if (curve) cfg.security = curve->security;
  auto keys = [&](const std::string& name) { return curve ? curve->client(name) : proto::CurveClient{}; };
  zmq::context_t ctx(1);
  auto log = server::make_json_logger("bench", "off");
  server::Daemon daemon(ctx, cfg, std::move(surface), log, metrics);
  const int stop = eventfd(0, 0);
  std::thread dt([&] { daemon.run(stop); });
  while (!metrics.ready) std::this_thread::sleep_for(std::chrono::milliseconds(5));

  // Two subscribers follow the stream; the first one timestamps arrivals.
  std::atomic<bool> done{false};
  std::atomic<int> synced{0};
  std::atomic<std::uint64_t> seen_seq{0};
  std::vector<std::thread> subs;
  for (int s = 0; s < 2; ++s)
    subs.emplace_back([&, s] {
      subscriber::CloneOptions co{cfg.publish_endpoint, cfg.snapshot_endpoint};
      co.curve = keys("sub");
      subscriber::CloneClient c(ctx, co);
      c.sync();
      ++synced;
      while (!done) {
        c.poll(std::chrono::milliseconds(5));
        if (s == 0) seen_seq = c.seq();
      }
    });
  // Both snapshots received before the clock starts: at 256^3 they take
  // longer than a fixed pause, and frames measured while the daemon still
  // streams them (the first ~45 of 1000) made the p99.
  while (synced < 2) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  std::this_thread::sleep_for(std::chrono::milliseconds(100));

  // Frames cover the 12^3 interior of a surface brick, so exactly that brick
  // is dirty and (with alternating offsets) its mesh changes every frame.
  auto interior = [&](std::size_t i) {
    const Index3 bc = busy[(i * 7919) % busy.size()];
    return Index3{bc[0] * 16 + 2, bc[1] * 16 + 2, bc[2] * 16 + 2};
  };
  const Index3 lo = interior(0);
  E2E r;
  std::vector<double> lat;
  std::uint64_t bytes = 0;
  const auto t0 = Clock::now();
  if (paced) {
    zmq::socket_t push(ctx, zmq::socket_type::push);
    proto::apply_curve(push, keys("lat"));
    push.connect(cfg.frames_endpoint);
    std::this_thread::sleep_for(std::chrono::milliseconds(100));  // the handshake done before the clock starts
    // The schedule starts now, after the handshake: started before it, the
    // first 100 ms of frames went out back to back, each emptying the
    // publish bucket, and the catch-up made the p99.
    const auto start = Clock::now();
    const int frames = o.quick ? 200 : 1000;
    for (int i = 0; i < frames; ++i) {
      std::this_thread::sleep_until(start + std::chrono::microseconds(10000 * i));  // 100 frames/s
      const std::string p = frame_payload(g, "lat", std::uint64_t(i + 1), lo, 12, (i % 2) ? 0.02f : -0.02f);
      // What the subscriber holds now: the daemon's publish_seq gauge is
      // set after a tick's publishes, so a subscriber can be past it.
      const std::uint64_t before = seen_seq.load();
      const auto sent = Clock::now();
      proto::send(push, proto::frame_topic("lat"), proto::make_header(proto::Kind::Frame, 0, 0), p);
      // Sleep-poll rather than spin: a spinning measurer would take a core from the daemon.
      while (seen_seq.load() <= before && Clock::now() - sent < std::chrono::seconds(1))
        std::this_thread::sleep_for(std::chrono::microseconds(20));
      lat.push_back(std::chrono::duration<double, std::milli>(Clock::now() - sent).count());
      bytes += p.size();
    }
    r.frames = std::size_t(frames);
  } else {
    // Throughput: each gateway sends one-brick frames as fast as it can.
    const int per = o.quick ? 500 : 3000;
    std::vector<std::thread> gws;
    std::atomic<std::uint64_t> total_bytes{0};
    for (int k = 0; k < gateways; ++k)
      gws.emplace_back([&, k] {
        zmq::socket_t push(ctx, zmq::socket_type::push);
        push.set(zmq::sockopt::sndhwm, 100000);
        const std::string name = "gw" + std::to_string(k);
        proto::apply_curve(push, keys(name));
        push.connect(cfg.frames_endpoint);
        std::vector<proto::SensorFrame> frames;
        for (int v = 0; v < 2; ++v)
          frames.push_back(frame_of(g, name, 0, interior(std::size_t(k)), 12, v ? 0.02f : -0.02f));
        for (int i = 0; i < per; ++i) {
          proto::SensorFrame& f = frames[std::size_t(i % 2)];
          f.frame_seq = std::uint64_t(i + 1);
          const std::string p = proto::encode_frame(f);
          proto::send(push, proto::frame_topic(name), proto::make_header(proto::Kind::Frame, 0, 0), p);
          total_bytes += p.size();
        }
      });
    for (auto& t : gws) t.join();
    const std::uint64_t want = std::uint64_t(per) * std::uint64_t(gateways);
    while (metrics.frames_accepted < want) std::this_thread::sleep_for(std::chrono::microseconds(200));
    r.frames = std::size_t(want);
    bytes = total_bytes;
  }
  const double secs = std::chrono::duration<double>(Clock::now() - t0).count();
  r.frames_per_s = double(r.frames) / secs;
  r.mb_per_s = double(bytes) / secs / 1e6;
  if (!lat.empty()) {
    std::sort(lat.begin(), lat.end());
    r.median_ms = lat[lat.size() / 2];
    r.p99_ms = lat[std::min(lat.size() - 1, lat.size() * 99 / 100)];
  }
  done = true;
  for (auto& t : subs) t.join();
  const std::uint64_t one = 1;
  (void)!write(stop, &one, sizeof one);
  dt.join();
  close(stop);
  return r;
}

// The baseline for ingest: the same one-brick frames from the same number of
// gateways over a plain PUSH/PULL pair on loopback, whose receiver only
// parses each message (header and SensorFrame). frames/s.
double run_bare_transport(const Options& o, int gateways, int n, int port) {
  Grid g = sample_field(Field::MarschnerLobb, n);
  const std::string ep = "tcp://127.0.0.1:" + std::to_string(port);
  zmq::context_t ctx(1);
  zmq::socket_t pull(ctx, zmq::socket_type::pull);
  pull.set(zmq::sockopt::linger, 0);
  pull.bind(ep);
  const int per = o.quick ? 500 : 3000;
  const std::uint64_t want = std::uint64_t(per) * std::uint64_t(gateways);
  std::atomic<std::uint64_t> parsed{0};
  std::thread receiver([&] {
    while (parsed < want) {
      auto m = proto::receive(pull);
      if (!m || m->parts_seen != 3) continue;
      const proto::Header h = proto::decode_header(m->part(1));
      const proto::SensorFrame f = proto::decode_frame(m->part(2));
      benchmark::DoNotOptimize(h.kind);
      benchmark::DoNotOptimize(f.samples.data());
      ++parsed;
    }
  });
  const Index3 lo{18, 18, 18};
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  const auto t0 = Clock::now();
  std::vector<std::thread> gws;
  for (int k = 0; k < gateways; ++k)
    gws.emplace_back([&, k] {
      zmq::socket_t push(ctx, zmq::socket_type::push);
      push.set(zmq::sockopt::sndhwm, 100000);
      push.set(zmq::sockopt::linger, 2000);
      const std::string name = "gw" + std::to_string(k);
      push.connect(ep);
      std::vector<proto::SensorFrame> frames;
      for (int v = 0; v < 2; ++v) frames.push_back(frame_of(g, name, 0, lo, 12, v ? 0.02f : -0.02f));
      for (int i = 0; i < per; ++i) {
        proto::SensorFrame& f = frames[std::size_t(i % 2)];
        f.frame_seq = std::uint64_t(i + 1);
        proto::send(push, proto::frame_topic(name), proto::make_header(proto::Kind::Frame, 0, 0), proto::encode_frame(f));
      }
    });
  for (auto& t : gws) t.join();
  receiver.join();
  return double(want) / std::chrono::duration<double>(Clock::now() - t0).count();
}

// Durable state: one acknowledged gateway (the GatewayLink) against an
// in-process daemon with no store, or a store with --sync full / periodic.
struct Durable {
  double frames_per_s = 0, median_ms = 0, p99_ms = 0, store_bytes_per_sample = 0, ready_s = 0, restart_s = 0;
};

enum class StoreMode { Memory, Full, Periodic };

Durable run_durable(const Options& o, StoreMode mode, int n, int port_base) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("isostream-bench-store-" + std::to_string(::getpid()) + "-" +
                                                    std::to_string(port_base));
  fs::remove_all(dir);
  Grid g = sample_field(Field::MarschnerLobb, n);
  std::vector<Index3> busy;
  {
    server::LiveSurface probe(g, 0, NormalOptions{}, 16);
    for (const auto& b : probe.remesh(o.threads))
      if (b.mesh.triangle_count() > 200) busy.push_back(b.coords);
  }
  server::DaemonConfig cfg = loopback_config(o, port_base);
  cfg.restore_grace_ms = 0;
  auto make_durability = [&] {
    server::Durability d;
    if (mode == StoreMode::Memory) return d;
    server::StoreOptions so;
    so.dir = dir.string();
    so.sync = mode == StoreMode::Full ? server::SyncMode::Full : server::SyncMode::Periodic;
    d.store = std::make_unique<server::StateStore>(so);
    d.restored = d.store->load();
    return d;
  };
  Durable r;
  zmq::context_t ctx(1);
  auto log = server::make_json_logger("bench", "off");
  auto interior = [&](std::size_t i) {
    const Index3 bc = busy[(i * 7919) % busy.size()];
    return Index3{bc[0] * 16 + 2, bc[1] * 16 + 2, bc[2] * 16 + 2};
  };
  {
    server::Metrics metrics;
    server::Daemon daemon(ctx, cfg, server::LiveSurface(g, 0, NormalOptions{}, 16), log, metrics, make_durability());
    const int stop = eventfd(0, 0);
    std::thread dt([&] { daemon.run(stop); });
    while (!metrics.ready) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    gateway::LinkOptions lo;
    lo.frames_endpoint = cfg.frames_endpoint;
    lo.publish_endpoint = cfg.publish_endpoint;
    lo.snapshot_endpoint = cfg.snapshot_endpoint;
    gateway::GatewayLink link(ctx, lo, "bench", 0);
    std::uint64_t seq = link.open();
    std::this_thread::sleep_for(std::chrono::milliseconds(200));  // the ack subscription is in
    // Throughput: one-brick frames as fast as acks allow.
    const int frames = o.quick ? 1000 : 5000;
    std::vector<proto::SensorFrame> two;
    for (int v = 0; v < 2; ++v) two.push_back(frame_of(g, "bench", 0, interior(0), 12, v ? 0.02f : -0.02f));
    const auto t0 = Clock::now();
    for (int i = 0; i < frames; ++i) {
      proto::SensorFrame f = two[std::size_t(i % 2)];
      f.frame_seq = seq++;
      link.send(std::move(f));
    }
    link.flush(std::chrono::seconds(60));
    r.frames_per_s = frames / std::chrono::duration<double>(Clock::now() - t0).count();
    // Latency at 100 frames/s: send -> ack (the frame is applied, committed
    // and published).
    std::vector<double> lat;
    const int paced = o.quick ? 100 : 500;
    const auto p0 = Clock::now();
    for (int i = 0; i < paced; ++i) {
      std::this_thread::sleep_until(p0 + std::chrono::microseconds(10000 * i));
      proto::SensorFrame f = frame_of(g, "bench", 0, interior(std::size_t(i)), 12, (i % 2) ? 0.02f : -0.02f);
      f.frame_seq = seq++;
      const std::uint64_t want = f.frame_seq;
      const auto sent = Clock::now();
      link.send(std::move(f));
      while (link.acked_seq() < want && Clock::now() - sent < std::chrono::seconds(2)) link.pump(std::chrono::milliseconds(1));
      lat.push_back(std::chrono::duration<double, std::milli>(Clock::now() - sent).count());
    }
    std::sort(lat.begin(), lat.end());
    r.median_ms = lat[lat.size() / 2];
    r.p99_ms = lat[std::min(lat.size() - 1, lat.size() * 99 / 100)];
    r.store_bytes_per_sample = double(metrics.store_bytes) / double(g.size());
    const std::uint64_t one = 1;
    (void)!write(stop, &one, sizeof one);
    dt.join();
    close(stop);
  }
  if (mode != StoreMode::Memory) {
    // Restart: open the store, restore the grid, rebuild every mesh, serve.
    const auto t0 = Clock::now();
    server::Durability d = make_durability();
    Grid restored = field_geometry(Field::MarschnerLobb, n);  // as isostreamd does with a stored state
    float iso = 0;
    NormalOptions opt;
    server::RestoredSamples held;
    server::restore_grid(*d.restored, d.store->data_file(), 16, restored, iso, opt.method, held);
    server::Metrics metrics;
    server::Daemon daemon(ctx, cfg, server::LiveSurface(std::move(restored), iso, opt, 16), log, metrics, std::move(d));
    const int stop = eventfd(0, 0);
    std::thread dt([&] { daemon.run(stop); });
    while (!metrics.ready) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    r.ready_s = std::chrono::duration<double>(Clock::now() - t0).count();
    subscriber::CloneClient c(ctx, {cfg.publish_endpoint, cfg.snapshot_endpoint, std::chrono::milliseconds(30000)});
    c.sync();
    r.restart_s = std::chrono::duration<double>(Clock::now() - t0).count();
    const std::uint64_t one = 1;
    (void)!write(stop, &one, sizeof one);
    dt.join();
    close(stop);
  }
  fs::remove_all(dir);
  return r;
}

// Per-stage timing at o.threads (warm buffers, min of 5) plus two machine
// probes — a latency-bound compute loop and a strided memory read — that show
// how far two threads can speed up each kind of work on this machine.
void run_stages(const Options& o) {
  using ms = std::chrono::duration<double, std::milli>;
  const Grid g = sample_field(Field::MarschnerLobb, o.quick ? 128 : 256);
  Classes c;
  Mesh m, fused;
  ExtractBuffers b;
  ExtractNormalsBuffers fb;
  double best[7] = {1e9, 1e9, 1e9, 1e9, 1e9, 1e9, 1e9};
  for (int r = 0; r < 5; ++r) {
    const auto t0 = Clock::now();
    classify(g, 0, c, o.threads);
    const auto t1 = Clock::now();
    extract(g, c, 0, o.threads, m, b);
    const auto t2 = Clock::now();
    estimate_mesh_normals(g, c, 0, m, NormalOptions{}, o.threads);
    const auto t3 = Clock::now();
    NormalOptions central;
    central.method = Estimator::Central;
    estimate_mesh_normals(g, c, 0, m, central, o.threads);
    const auto t4 = Clock::now();
    extract_with_normals(g, c, 0, NormalOptions{}, o.threads, fused, fb);
    const auto t5 = Clock::now();
    // Central and auto: computed as the sweep creates each vertex.
    extract_with_normals(g, c, 0, central, o.threads, fused, fb);
    const auto t6 = Clock::now();
    extract_with_normals(g, c, 0, NormalOptions{Estimator::Auto}, o.threads, fused, fb);
    const auto t7 = Clock::now();
    best[4] = std::min(best[4], ms(t5 - t4).count());
    best[5] = std::min(best[5], ms(t6 - t5).count());
    best[6] = std::min(best[6], ms(t7 - t6).count());
    best[0] = std::min(best[0], ms(t1 - t0).count());
    best[1] = std::min(best[1], ms(t2 - t1).count());
    best[2] = std::min(best[2], ms(t3 - t2).count());
    best[3] = std::min(best[3], ms(t4 - t3).count());
  }
  std::printf("stages (threads=%d, %d^3 Marschner-Lobb, warm, min of 5): classify %.1f ms, extract %.1f ms, "
              "spline normals %.1f ms, central normals %.1f ms; extract + normals in one sweep: spline %.1f ms, "
              "central %.1f ms, auto %.1f ms\n",
              o.threads, g.dims[0], best[0], best[1], best[2], best[3], best[4], best[5], best[6]);
  if (o.threads > 1) {
    // extract()'s slab path phase by phase (core/src/mc_sweep.hpp): the
    // sweeps run in parallel, the merge (matching the vertices two slabs
    // share, then the stitch into one mesh) is what keeps 2 threads from 2x.
    const int slabs = detail::slab_count(o.threads, all_cells(g).hi[2]);
    double phase[3] = {1e9, 1e9, 1e9};
    for (int r = 0; r < 5; ++r) {
      const auto t0 = Clock::now();
      detail::extract_slabs(g, c, 0, o.threads, slabs, b, false, [](std::size_t, int, const CellBox&) { return detail::NoCellVisitor{}; });
      const auto t1 = Clock::now();
      detail::find_shared_plane_vertices(g, o.threads, slabs, b);
      const auto t2 = Clock::now();
      detail::stitch_slabs(o.threads, slabs, b, m);
      const auto t3 = Clock::now();
      phase[0] = std::min(phase[0], ms(t1 - t0).count());
      phase[1] = std::min(phase[1], ms(t2 - t1).count());
      phase[2] = std::min(phase[2], ms(t3 - t2).count());
    }
    std::printf("  extract's %d slabs: sweeps %.1f ms, shared-vertex matching %.1f ms, stitch %.1f ms\n", slabs,
                phase[0], phase[1], phase[2]);
  }
  {
    // The cut-edge count a one-shot extraction reserves from: word XORs of
    // the class bits (a grid whose points all have classes) against the
    // general count, which realigns every row first.
    double best_xor = 1e9, best_rows = 1e9;
    std::size_t n_xor = 0, n_rows = 0;
    for (int r = 0; r < 5; ++r) {
      const auto t0 = Clock::now();
      n_xor = detail::count_cuts_of_layers(g, c, 0, g.dims[2] - 1);
      const auto t1 = Clock::now();
      n_rows = detail::count_cut_edges(g, c, all_cells(g));
      const auto t2 = Clock::now();
      best_xor = std::min(best_xor, ms(t1 - t0).count());
      best_rows = std::min(best_rows, ms(t2 - t1).count());
    }
    std::printf("  cut-edge count (1 thread, min of 5): word XORs %.2f ms, row realignment %.2f ms (%zu and %zu edges)\n",
                best_xor, best_rows, n_xor, n_rows);
  }
  {
    // The whole-grid fill (start-up, `isostream extract --dropout`): in
    // slabs, on 1 thread and on o.threads, alternated (`alternate`).
    const Grid dropped = dropout_d2(g, 0.05, 7);
    auto fill = [&](int threads) {
      const auto t0 = Clock::now();
      BitMask est;
      const Grid f = fill_missing(dropped, kDefaultEstimateRadius, &est, threads);
      benchmark::DoNotOptimize(f.values.data());
      return ms(Clock::now() - t0).count();
    };
    const Paired r = alternate(5, [&] { return fill(1); }, [&] { return fill(o.threads); });
    std::printf("  whole-grid fill, 5 %% dropouts: 1 thread %.1f ms, %d threads %.1f ms (speed-up %.2fx, median of 5 alternating pairs)\n",
                r.a_ms, o.threads, r.b_ms, r.ratio_median);
  }
  double compute = 1e9, memory = 1e9;
  std::vector<float> big(std::size_t(1) << 26, 1.0f);
  for (int r = 0; r < 5; ++r) {
    std::atomic<double> sink{0};
    auto t0 = Clock::now();
    parallel_for(64, o.threads, [&](std::size_t i, int) {
      double a = 0;
      for (int k = 0; k < 500000; ++k) a += std::sqrt(double(k) + double(i));
      sink = sink + a;
    });
    compute = std::min(compute, ms(Clock::now() - t0).count());
    t0 = Clock::now();
    parallel_for(256, o.threads, [&](std::size_t ch, int) {
      double a = 0;
      const std::size_t n = big.size() / 256;
      for (std::size_t i = ch * n; i < (ch + 1) * n; i += 16) a += big[i];
      sink = sink + a;
    });
    memory = std::min(memory, ms(Clock::now() - t0).count());
    benchmark::DoNotOptimize(sink.load());
  }
  std::printf("machine probes (threads=%d): compute loop %.1f ms, strided read of 256 MiB %.1f ms\n", o.threads,
              compute, memory);
}

long peak_rss_kb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss;
}

int run_memory(int n) {
  const long before = peak_rss_kb();
  Grid g = sample_field(Field::Sphere, n);
  const long grid_kb = peak_rss_kb();
  server::LiveSurface s(std::move(g), 0, NormalOptions{}, 16);
  server::BrickCache cache;
  for (auto& b : s.remesh(2)) cache.apply(std::move(b));
  const long after = peak_rss_kb();
  const double samples = double(n) * n * n;
  std::printf("memory n=%d: samples %.0f, surface vertices %zu (per-brick), bricks %zu\n", n, samples, s.total_vertices(), s.nonempty_bricks());
  std::printf("  grid: %.3f bytes/sample in the daemon's model (4 value + 3 bits validity/classes)\n",
              (double(s.grid().values.size()) * 4 + 3.0 * double(s.grid().size()) / 8) / samples);
  std::printf("  peak RSS: %.1f MiB (process start %.1f MiB, after sampling %.1f MiB)\n", double(after) / 1024,
              double(before) / 1024, double(grid_kb) / 1024);
  const std::size_t held = cache.payload_bytes() + cache.size() * (sizeof(server::BrickCache::Entry) + 64);  // messages + bookkeeping
  const double verts = double(std::max<std::size_t>(1, s.total_vertices()));
  std::printf("  mesh: %.1f bytes per vertex held between remeshes (serialized brick messages), %.1f at the peak of a full remesh\n",
              double(held) / verts, double(after - grid_kb) * 1024 / verts);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  std::vector<char*> bargs = {argv[0]};
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--threads" && i + 1 < argc) o.threads = std::stoi(argv[++i]);
    else if (a == "--quick") o.quick = true;
    else if (a == "--tick-ms" && i + 1 < argc) o.tick_ms = std::stoi(argv[++i]);
    else if (a == "--data" && i + 1 < argc) o.data = argv[++i];
    else if (a == "--volume" && i + 1 < argc) {
      o.volumes.push_back({argv[++i], std::numeric_limits<float>::quiet_NaN()});
      if (!std::filesystem::exists(o.volumes.back().first)) {
        std::fprintf(stderr, "isostream-bench: --volume %s: no such file\n", o.volumes.back().first.c_str());
        return 2;
      }
    } else if (a == "--iso" && i + 1 < argc) {
      if (o.volumes.empty() || !std::isnan(o.volumes.back().second)) {
        std::fprintf(stderr, "isostream-bench: --iso %s must follow a --volume FILE (one --iso per volume)\n", argv[i + 1]);
        return 2;
      }
      char* end = nullptr;
      const float v = std::strtof(argv[++i], &end);
      if (end == argv[i] || *end || !std::isfinite(v)) {
        std::fprintf(stderr, "isostream-bench: --iso %s: not a finite number\n", argv[i]);
        return 2;
      }
      o.volumes.back().second = v;
    }
    else if (a == "--sections" && i + 1 < argc) {
      o.sections.clear();
      std::stringstream ss(argv[++i]);
      for (std::string s; std::getline(ss, s, ',');) o.sections.insert(s);
    } else if (a == "--memory" && i + 1 < argc) o.memory_n = std::stoi(argv[++i]);
    else if (a == "--help" || a == "-h") {
      std::printf("isostream-bench [--threads N] [--quick] [--sections extract,orient,incremental,e2e,stages,paired,durable,curve,cluster] [--memory N] [--data DIR]\n"
                  "  [--volume FILE --iso V ...]   your own volumes as extract and paired cases (repeatable)\n"
                  "  [Google Benchmark flags, e.g. --benchmark_filter=REGEX]\n"
                  "Example: isostream-bench --threads 2 --sections extract\n");
      return 0;
    } else bargs.push_back(argv[i]);
  }
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // summaries interleave with Google Benchmark's output
  // Keep freed memory in the heap (no mmap per large array, no trimming), so
  // "warm" runs of both isostream and VTK reuse pages already touched; the
  // "fresh" runs call malloc_trim(0) before each iteration to hand them back.
  mallopt(M_MMAP_THRESHOLD, 1 << 30);
  mallopt(M_TRIM_THRESHOLD, -1);
  if (o.memory_n) return run_memory(o.memory_n);
  bench::vtk_set_threads(o.threads);
  std::printf("isostream-bench: threads=%d vtk=%s quick=%d\n", o.threads, bench::vtk_available() ? "yes" : "no", int(o.quick));
  if (o.sections.count("extract")) register_extract(o);
  if (o.sections.count("orient")) register_orient(o);
  if (o.sections.count("incremental")) register_incremental(o);
  int bc = int(bargs.size());
  benchmark::Initialize(&bc, bargs.data());
  bool color = true;
  for (char* a : bargs) color &= std::string(a) != "--benchmark_color=false";
  Collector rep(color ? benchmark::ConsoleReporter::OO_Defaults : benchmark::ConsoleReporter::OO_Tabular);
  benchmark::RunSpecifiedBenchmarks(&rep);
  const auto& m = rep.median_ns;  // milliseconds

  std::printf("\n== summary (threads=%d; medians; ratios within this run) ==\n", o.threads);
  for (const auto& [name, ms] : m) {
    if (name.rfind("extract/", 0) != 0) continue;
    const auto p1 = name.find('/', 8), p2 = name.find('/', p1 + 1);
    const std::string grid = name.substr(8, p1 - 8), mode = name.substr(p2 + 1);
    auto v = m.find("vtk/" + grid + "/" + mode);
    std::printf("%-44s %9.2f ms", name.c_str(), ms);
    if (v != m.end()) std::printf("   isostream/VTK = %.2f%s", ms / v->second, ms / v->second <= 1.0 ? "  (target met)" : "");
    std::printf("\n");
  }
  for (const char* f : {"flower", "six-peaks", "marschner-lobb"}) {
    auto l = m.find(std::string("orient/") + f + "/lsn"), s = m.find(std::string("orient/") + f + "/spline");
    auto a = m.find(std::string("orient/") + f + "/auto");
    if (l != m.end() && s != m.end())
      std::printf("orient/%-15s lsn %8.2f ms  spline %8.2f ms  lsn/spline = %.2f (paper 2.6-2.7, target >= 3)\n", f, l->second, s->second, l->second / s->second);
    if (a != m.end() && s != m.end())
      std::printf("orient/%-15s auto %7.2f ms  auto/spline = %.2f on the sparse grid (target <= 1)\n", f, a->second, a->second / s->second);
  }
  for (const auto& [name, ms] : m) {
    if (name.rfind("extract/", 0) != 0 || name.find("/auto/") == std::string::npos) continue;
    auto sp = m.find(name.substr(0, name.find("/auto/")) + "/spline/" + name.substr(name.find("/auto/") + 6));
    if (sp != m.end()) std::printf("%-44s auto/spline = %.2f (target <= 1)\n", name.c_str(), ms / sp->second);
  }
  {
    auto h = m.find("incremental/1brick-5pct/hole"), e = m.find("incremental/1brick-5pct/estimate");
    auto hb = rep.counters.find("incremental/1brick-5pct/hole"), eb = rep.counters.find("incremental/1brick-5pct/estimate");
    if (h != m.end() && e != m.end() && hb != rep.counters.end() && eb != rep.counters.end()) {
      const double hbr = hb->second.at("bricks_per_frame"), ebr = eb->second.at("bricks_per_frame");
      const double refill = eb->second.at("refill_ms");
      std::printf("incremental/1brick at 5 %% dropouts: hole %.3f ms (%.1f bricks), estimate %.3f ms (%.1f bricks)\n",
                  h->second, hbr, e->second, ebr);
      std::printf("  the estimation step: %.3f ms = %.0f %% of the estimate frame (target <= 20 %%); per brick "
                  "re-extracted: hole %.3f ms, estimate %.3f ms (%+.0f %%)\n",
                  refill, 100 * refill / e->second, h->second / hbr, e->second / ebr,
                  100 * ((e->second / ebr) / (h->second / hbr) - 1));
    }
    auto sp = m.find("incremental/1brick-5pct/spatial");
    if (sp != m.end() && e != m.end())
      std::printf("  sample histories (space-time estimation): estimate %.3f ms, spatial only %.3f ms: %.2fx\n",
                  e->second, sp->second, e->second / sp->second);
  }
  if (m.count("incremental/full"))
    for (const char* k : {"1brick", "1pct", "10pct"}) {
      auto it = m.find(std::string("incremental/") + k);
      if (it == m.end()) continue;
      auto c = rep.counters.find(std::string("incremental/") + k);
      const double share = c != rep.counters.end() && c->second.count("vertex_share") ? c->second.at("vertex_share") : 0;
      std::printf("incremental/%-8s %8.3f ms  = 1/%.0f (%.3f) of a full extraction (%.2f ms); it re-extracts %.3f of "
                  "the surface's vertices\n", k, it->second, m.at("incremental/full") / it->second,
                  it->second / m.at("incremental/full"), m.at("incremental/full"), share);
      if (m.count("incremental/full-one-sweep"))
        std::printf("  %-17s = 1/%.0f (%.3f) of a full extraction with the normals in one sweep (%.2f ms)\n", "",
                    m.at("incremental/full-one-sweep") / it->second, it->second / m.at("incremental/full-one-sweep"),
                    m.at("incremental/full-one-sweep"));
    }
  if (m.count("incremental/control-auto") && m.count("incremental/full-one-sweep-auto"))
    std::printf("incremental/control-auto %.3f ms = %.2f x a one-sweep extraction of the whole grid (%.2f ms): "
                "a new isovalue re-extracts every brick\n", m.at("incremental/control-auto"),
                m.at("incremental/control-auto") / m.at("incremental/full-one-sweep-auto"),
                m.at("incremental/full-one-sweep-auto"));
  if (o.sections.count("stages")) run_stages(o);
  if (o.sections.count("paired")) run_paired(o);
  if (o.sections.count("e2e")) {
    const int n = o.quick ? 128 : 256;
    for (int gw : {1, 4}) {
      const double bare = run_bare_transport(o, gw, n, 17540 + gw);
      const E2E r = run_e2e(o, gw, false, n, 17550 + 10 * gw);
      std::printf("e2e throughput: %d gateway(s), 2 subscribers, %d^3 grid: %.0f frames/s, %.1f MB/s (%zu one-brick frames)\n",
                  gw, n, r.frames_per_s, r.mb_per_s, r.frames);
      std::printf("ingest/bare-transport: %d gateway(s): %.2f (daemon %.0f frames/s; bare PUSH/PULL + parse %.0f frames/s, "
                  "same run)\n", gw, r.frames_per_s / bare, r.frames_per_s, bare);
    }
    const E2E r = run_e2e(o, 1, true, n, 17600);
    std::printf("e2e latency at 100 frames/s, one-brick frames, %d^3 grid: median %.2f ms, p99 %.2f ms over %zu frames%s\n",
                n, r.median_ms, r.p99_ms, r.frames, r.p99_ms <= 5 ? "  (target p99 <= 5 ms met)" : "");
  }
  if (o.sections.count("curve")) {
    // The same e2e runs with CURVE + ZAP off and on, alternated, in this process.
    const int n = o.quick ? 128 : 256;
    const CurveSetup keys = make_curve_setup({"lat", "gw0"});
    E2E off_t, on_t, off_l, on_l;
    for (int round = 0; round < 2; ++round) {
      const E2E a = run_e2e(o, 1, false, n, 17800 + 40 * round);
      const E2E b = run_e2e(o, 1, false, n, 17810 + 40 * round, &keys);
      const E2E c = run_e2e(o, 1, true, n, 17820 + 40 * round);
      const E2E d = run_e2e(o, 1, true, n, 17830 + 40 * round, &keys);
      if (round == 0 || a.frames_per_s > off_t.frames_per_s) off_t = a;  // best of two: least disturbed
      if (round == 0 || b.frames_per_s > on_t.frames_per_s) on_t = b;
      if (round == 0 || c.median_ms < off_l.median_ms) off_l = c;
      if (round == 0 || d.median_ms < on_l.median_ms) on_l = d;
    }
    std::printf("curve throughput, 1 gateway, %d^3: off %.0f frames/s (%.1f MB/s), on %.0f frames/s (%.1f MB/s) = %.2f of off\n",
                n, off_t.frames_per_s, off_t.mb_per_s, on_t.frames_per_s, on_t.mb_per_s,
                on_t.frames_per_s / off_t.frames_per_s);
    std::printf("curve latency at 100 frames/s, %d^3: off median %.2f ms p99 %.2f ms, on median %.2f ms p99 %.2f ms "
                "(median %.2fx, p99 %.2fx)\n",
                n, off_l.median_ms, off_l.p99_ms, on_l.median_ms, on_l.p99_ms, on_l.median_ms / off_l.median_ms,
                on_l.p99_ms / off_l.p99_ms);
    std::filesystem::remove_all(keys.dir);
  }
  if (o.sections.count("cluster")) {
    // The single daemon's ZeroMQ path first, in this process, as the baseline.
    const int n = o.quick ? 128 : 256;
    const E2E t = run_e2e(o, 1, false, n, 17900);
    const E2E l = run_e2e(o, 1, true, n, 17910);
    bench::ClusterBenchOptions co;
    co.threads = o.threads;
    co.quick = o.quick;
    co.single_daemon_fps = t.frames_per_s;
    co.single_daemon_median_ms = l.median_ms;
    bench::run_cluster_bench(co);
  }
  if (o.sections.count("durable")) {
    const int n = o.quick ? 128 : 256;
    const char* names[] = {"in memory", "--sync full", "--sync periodic"};
    Durable base;
    for (int m = 0; m < 3; ++m) {
      const Durable r = run_durable(o, StoreMode(m), n, 17700 + 10 * m);
      if (m == 0) base = r;
      std::printf("durable %-16s %d^3: %6.0f acked frames/s (%.2f of in memory), send->ack median %.2f ms, p99 %.2f ms",
                  names[m], n, r.frames_per_s, r.frames_per_s / base.frames_per_s, r.median_ms, r.p99_ms);
      if (m > 0)
        std::printf(", store %.2f bytes/sample, restart: ready %.2f s, first snapshot received %.2f s",
                    r.store_bytes_per_sample, r.ready_s, r.restart_s);
      std::printf("\n");
    }
  }
  return 0;
}
