// volume_study.cpp: see volume_study.hpp.
#include "isostream/eval/volume_study.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <sstream>

#include "isostream/eval/streaming.hpp"
#include "isostream/eval/timeline.hpp"
#include "isostream/io/volume_io.hpp"
#include "isostream/parallel.hpp"

namespace isostream::eval {

std::vector<float> volume_study_isovalues(const Grid& g) {
  bool integral = true;
  for (std::size_t i = 0; i < g.size() && integral; ++i)
    if (g.valid.get(i) && g.values[i] != std::floor(g.values[i])) integral = false;
  const std::vector<float> five = isovalues_for(g, 5, integral);
  if (five.size() <= 3) return five;
  return {five.begin() + 1, five.begin() + 4};
}

std::string volume_study_name(const std::string& file) {
  std::string n = std::filesystem::path(file).filename().string();
  for (const char* ext : {".gz", ".nhdr", ".nrrd", ".nii", ".mha", ".mhd", ".raw"}) {
    const std::string e(ext);
    if (n.size() > e.size() && n.compare(n.size() - e.size(), e.size(), e) == 0) n.resize(n.size() - e.size());
  }
  return n;
}

Results run_volume_study(const VolumeStudyConfig& cfg) {
  namespace fs = std::filesystem;
  fs::create_directories(fs::path(cfg.out_dir) / "img");
  struct Input {
    std::string name;
    std::shared_ptr<const Grid> grid;
    std::vector<float> isovalues;
  };
  std::vector<Input> inputs;
  for (const std::string& f : cfg.files) {
    Input in;
    in.name = volume_study_name(f);
    for (int k = 2; std::any_of(inputs.begin(), inputs.end(), [&](const Input& o) { return o.name == in.name; }); ++k)
      in.name = volume_study_name(f) + "-" + std::to_string(k);  // two files of one name stay apart
    in.grid = std::make_shared<const Grid>(load_volume(f).grid);
    in.isovalues = cfg.isovalues.empty() ? volume_study_isovalues(*in.grid) : cfg.isovalues;
    inputs.push_back(std::move(in));
  }
  std::vector<std::function<void(Results&)>> tasks;
  for (const Input& in : inputs)
    for (float iso : in.isovalues)
      for (double p : cfg.dropouts)
        tasks.push_back([&cfg, g = in.grid, name = in.name, iso, p](Results& r) {
          StreamingCase c{name, iso, p, cfg.seed, -1, cfg.oracle};
          streaming_study(*g, c, {{MissingPolicy::Hole, Estimator::Spline}, {cfg.missing, Estimator::Spline},
                                  {cfg.missing, Estimator::Auto}}, r);
        });
  // Streaming over time (timeline.hpp): the volume put in motion, at its
  // middle isovalue.
  if (cfg.timeline)
    for (const Input& in : inputs) {
      if (in.isovalues.empty()) continue;
      for (TimelineCase c : timeline_cases(in.name, in.isovalues[in.isovalues.size() / 2], false)) {
        c.seed = cfg.seed;
        tasks.push_back([g = in.grid, c](Results& r) {
          timeline_study(*gateway::make_volume_source(timeline_crop(*g), c.evolve, c.period_s), c, r);
        });
      }
    }
  std::vector<Results> parts(tasks.size());
  parallel_for(tasks.size(), cfg.jobs, [&](std::size_t i, int) { tasks[i](parts[i]); });
  Results all;
  for (const Results& p : parts) all.merge(p);
  all.write_tsv((fs::path(cfg.out_dir) / "results.tsv").string());

  std::ostringstream md;
  md << "# Streaming setting on the given volumes\n\n`isostream eval --volume`:";
  for (const std::string& f : cfg.files) md << " `" << f << "`";
  md << "; seed " << cfg.seed << ". Every row is in results.tsv.\n";
  for (const Input& in : inputs)
    if (in.isovalues.empty())
      md << "\n" << in.name << ": no isovalue was found inside the data (at most one value besides the "
         << "background); nothing was measured. Name the isovalues with --iso.\n";
  md << streaming_report(all, cfg.out_dir, cfg.missing);
  md << timeline_report(all);
  if (cfg.pictures)
    for (const Input& in : inputs) {
      if (in.isovalues.empty()) continue;
      const float iso = in.isovalues[in.isovalues.size() / 2];
      md << "Picture row (" << in.name << ", isovalue " << iso << ", 5 % dropouts): complete data; holes "
         << "(spline); estimated with spline shading; estimated with auto shading; the same with estimated parts "
         << "tinted blue.\n\n";
      for (const std::string& f : render_streaming_pictures(*in.grid, iso, 0.05, cfg.seed, in.name, cfg.out_dir))
        md << "![" << f << "](" << f << ")\n\n";
    }
  std::ofstream(fs::path(cfg.out_dir) / "RESULTS.md") << md.str();
  return all;
}

}  // namespace isostream::eval
