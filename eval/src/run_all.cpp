// run_all.cpp: the task list of a full (or --quick) evaluation, run on a
// thread pool with progress on stderr.
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <mutex>

#include "isostream/eval/experiments.hpp"
#include "isostream/eval/report.hpp"
#include "isostream/eval/streaming.hpp"
#include "isostream/eval/timeline.hpp"
#include "isostream/parallel.hpp"
#include "isostream/io/volume_io.hpp"

namespace isostream::eval {

namespace {

struct Volume8 {
  std::string name, file;
  bool eight_bit;                // values 0..255 (Table 5 uses isovalue 40)
  std::array<float, 3> stream;   // streaming-section isovalues (shared/data README's suggestions)
};

const Volume8 kVolumes[] = {
    {"lobster", "lobster_kvs_120x120x34_uint8.nhdr", true, {40, 60, 128}},
    {"teapot", "boston_teapot_256x256x178_uint8.nhdr", true, {30, 50, 150}},
    {"mri-head", "mri_head_vispy_256x256x256_uint8.nhdr", true, {25, 40, 90}},
    {"lidc2-chest", "lidc2_chest_ct_256x256x133_uint8.nhdr", true, {20, 40, 150}},
    {"headsq", "headsq_quarter_64x64x93_int16.nhdr", false, {500, 800, 1150}},
    {"head-mr", "HeadMRVolume_48x62x42_uint8.nhdr", true, {30, 50, 100}},
    {"itk-t1", "itk_KmeansTest_T1_128x128x62_int16.nii.gz", true, {30, 40, 90}},
};

const std::vector<double> kStreamingP = {0.01, 0.05, 0.1, 0.2};

using Task = std::function<void(Results&)>;

}  // namespace

Results run_all(const EvalConfig& cfg) {
  namespace fs = std::filesystem;
  using Clock = std::chrono::steady_clock;
  const auto t0 = Clock::now();
  fs::create_directories(fs::path(cfg.out_dir) / "img");
  std::vector<Task> tasks;
  std::vector<std::shared_ptr<const Grid>> keep;

  // Real volumes: Tables 1, 2, 4, 5 and the per-class analysis.
  const auto risk = at_risk_cases(LsnFaceRule::IsolateAbove, M_PI / 2);
  std::shared_ptr<const Grid> picture_volume, undefined_volume;
  for (const Volume8& v : kVolumes) {
    if (cfg.quick && v.name != "head-mr") continue;
    const fs::path path = fs::path(cfg.data_dir) / v.file;
    if (!fs::exists(path)) {
      std::cerr << "eval: skipping " << v.name << ": " << path << " not found\n";
      continue;
    }
    auto g = std::make_shared<const Grid>(load_volume(path.string()).grid);
    keep.push_back(g);
    if (v.name == (cfg.quick ? "head-mr" : "lobster")) picture_volume = g;
    if (v.name == "head-mr") undefined_volume = g;  // the highest LSN failure rate at isovalue 40
    for (float iso : isovalues_for(*g, cfg.quick ? 5 : cfg.isovalues, true))
      tasks.push_back([g, iso, risk, name = v.name](Results& r) { real_volume_iso(name, *g, iso, risk, r); });
    if (v.eight_bit) tasks.push_back([g, name = v.name](Results& r) { undefined_counts(name, *g, 40, r); });
    if (cfg.streaming)
      for (const auto& c : timeline_cases(v.name, v.stream[1], cfg.quick))
        tasks.push_back([g, c](Results& r) { timeline_study(*gateway::make_volume_source(timeline_crop(*g), c.evolve, c.period_s), c, r); });
    if (cfg.streaming && !cfg.quick)
      for (const auto& c : timeline_cases(v.name, v.stream[1], false)) {
        if (c.p != 0.05) continue;
        tasks.push_back([g, c](Results& r) {
          TimelineCase h = c;
          h.sweeps = 96;
          history_age_study(*gateway::make_volume_source(timeline_crop(*g), h.evolve, h.period_s), h, r);
        });
      }
    if (cfg.streaming)
      for (float iso : v.stream) {
        if (cfg.quick && iso != v.stream[0]) continue;
        for (double p : cfg.quick ? std::vector<double>{0.05, 0.2} : kStreamingP)
          tasks.push_back([g, iso, p, name = v.name, ours = cfg.missing](Results& r) {
            const StreamingCase c{name, iso, p, 7, -1};
            streaming_study(*g, c, {{MissingPolicy::Hole, Estimator::Spline}, {ours, Estimator::Spline}, {ours, Estimator::Auto}}, r);
          });
      }
  }

  const std::vector<Field> table3 = {Field::MarschnerLobb, Field::SixPeaks, Field::Genus3, Field::Flower, Field::Peaks};
  const std::vector<int> sizes = cfg.quick ? std::vector<int>{32} : std::vector<int>{64, 128, 256};
  const int mid = cfg.quick ? 32 : 128;
  for (Field f : table3) {
    for (int n : sizes) tasks.push_back([f, n](Results& r) { field_accuracy(f, n, r); });
    const int nu = cfg.quick ? 32 : 256;
    tasks.push_back([f, nu](Results& r) { undefined_counts(std::string(field_info(f).name), sample_field(f, nu), 0, r); });
    tasks.push_back([f, mid](Results& r) {
      Grid g = sample_field(f, mid);
      const float iso = quantize_u8(g, 0);
      undefined_counts(std::string(field_info(f).name) + "-u8", g, iso, r);
    });
    tasks.push_back([f, mid](Results& r) { ablation_study(f, mid, r); });
  }
  if (cfg.streaming)
    for (Field f : table3) {
      if (cfg.quick && f != Field::SixPeaks && f != Field::MarschnerLobb) continue;
      for (double p : cfg.quick ? std::vector<double>{0.05, 0.2} : kStreamingP)
        tasks.push_back([f, mid, p, ours = cfg.missing](Results& r) {
          const StreamingCase c{std::string(field_info(f).name), 0, p, 7, int(f)};
          const Grid g = sample_field(f, mid);
          streaming_study(g, c, {{MissingPolicy::Hole, Estimator::Spline}, {ours, Estimator::Spline}, {ours, Estimator::Auto}}, r);
        });
    }
  if (cfg.streaming)
    for (Field f : {Field::MarschnerLobb, Field::SixPeaks}) {
      const int n = cfg.quick ? 32 : 64;
      for (const auto& c : timeline_cases(std::string(field_info(f).name), 0, cfg.quick))
        tasks.push_back([f, n, c](Results& r) { timeline_study(*gateway::make_field_source(f, n, c.evolve, c.period_s), c, r); });
    }
  for (Field f : {Field::MarschnerLobb, Field::SixPeaks}) {
    for (double p : {0.01, 0.05, 0.1, 0.2, 0.5, 1.0})
      tasks.push_back([f, mid, p, s = cfg.seed](Results& r) { dropout_study(f, mid, false, p, s, r); });
    for (double p : {0.01, 0.05, 0.1, 0.2, 0.5})
      tasks.push_back([f, mid, p, s = cfg.seed](Results& r) { dropout_study(f, mid, true, p, s, r); });
    for (double k : {0.0025, 0.005, 0.01, 0.02, 0.05})
      tasks.push_back([f, mid, k, s = cfg.seed](Results& r) { noise_study(f, mid, k, s, r); });
  }

  Results all;
  std::mutex mu;
  std::atomic<std::size_t> done{0};
  std::vector<Results> parts(tasks.size());
  parallel_for(tasks.size(), cfg.jobs, [&](std::size_t i, int) {
    tasks[i](parts[i]);
    const std::size_t d = ++done;
    const double el = std::chrono::duration<double>(Clock::now() - t0).count();
    std::lock_guard lock(mu);
    std::fprintf(stderr, "\r[eval] %zu/%zu tasks, %.0f s elapsed, ~%.0f s left   ", d, tasks.size(), el,
                 el / double(d) * double(tasks.size() - d));
  });
  std::fprintf(stderr, "\n");
  for (auto& p : parts) all.merge(p);

  std::vector<std::string> images;
  if (picture_volume) {
    const float iso = cfg.quick ? 40.f : 60.f;
    for (auto& f : render_pictures(*picture_volume, iso, cfg.quick ? "head-mr" : "lobster", cfg.out_dir)) images.push_back(f);
  }
  if (undefined_volume)
    for (auto& f : render_undefined_picture(*undefined_volume, 40, cfg.out_dir)) images.push_back(f);
  for (const char* e : {"dropout-d1", "dropout-d2", "noise"})
    for (Field f : {Field::MarschnerLobb, Field::SixPeaks}) {
      const std::string d(field_info(f).name);
      std::ofstream(fs::path(cfg.out_dir) / "img" / (std::string(e) + "-" + d + ".svg"))
          << sweep_svg(all, e, d, std::string(e) + ": " + d + " (N=" + std::to_string(mid) + ")",
                       std::string(e) == "noise" ? "noise sigma, % of range" : "dropout probability p");
    }
  all.write_tsv((fs::path(cfg.out_dir) / "results.tsv").string());
  const double secs = std::chrono::duration<double>(Clock::now() - t0).count();
  std::string md = markdown_report(all, cfg, secs);
  md += streaming_report(all, cfg.out_dir, cfg.missing);
  md += timeline_report(all);
  if (cfg.streaming && picture_volume) {
    const float iso = cfg.quick ? 40.f : 60.f;
    md += "Picture row (" + std::string(cfg.quick ? "head-mr" : "lobster") + ", isovalue " +
          std::to_string(int(iso)) + ", 5 % dropouts): complete data; holes (spline); estimated with spline "
          "shading; estimated with auto shading; the same with estimated parts tinted blue (as `isostream watch` "
          "shows them).\n\n";
    for (auto& f : render_streaming_pictures(*picture_volume, iso, 0.05, 7, cfg.quick ? "head-mr" : "lobster", cfg.out_dir))
      md += "![" + f + "](" + f + ")\n\n";
  }
  md += "\n## Pictures\n\n";
  for (const auto& img : images) md += "![" + img + "](" + img + ")\n\n";
  md += "Estimator panels, left to right: CD on the full grid, LSN and spline on the sparse grid; error maps: "
        "LSN then spline, angle to CD from 0 (dark) to 0.5 rad (yellow). CD is drawn with one-sided differences at "
        "the volume boundary. The undefined picture shows the 8-bit head-mr volume at isovalue 40 (Table 5): LSN's "
        "undefined normals in magenta (left); the spline (right) has none.\n";
  std::ofstream(fs::path(cfg.out_dir) / "RESULTS.md") << md;
  return all;
}

}  // namespace isostream::eval
