// isostream eval: reproduce the paper's experiments and write the report.
#include <filesystem>
#include <map>
#include <iostream>
#include <memory>

#include "commands.hpp"
#include "isostream/eval/experiments.hpp"
#include "isostream/eval/volume_study.hpp"
#include "isostream/parallel.hpp"

namespace isostream::cli {

void add_eval(CLI::App& app) {
  auto cfg = std::make_shared<eval::EvalConfig>();
  cfg->data_dir = "../shared/data";
  cfg->jobs = hardware_threads();
  CLI::App* cmd = app.add_subcommand("eval", "reproduce the paper's Tables 1-5, dropout/noise studies, ablations, pictures");
  cmd->footer(
      "Writes OUT/results.tsv, OUT/RESULTS.md and OUT/img/*. Examples:\n"
      "  isostream eval --data DATA --out docs                (DATA: the test volumes; regenerates docs/RESULTS.md)\n"
      "  isostream eval --quick --out /tmp/eval                (small version, seconds)\n"
      "  isostream eval --volume scan.nrrd --iso 40 --out /tmp/scan   (the streaming tables for your own volume)");
  cmd->add_option("--data", cfg->data_dir, "folder of the test volumes (the CT and MRI scans docs/RESULTS.md names)")->capture_default_str();
  cmd->add_option("--out", cfg->out_dir, "output folder")->capture_default_str();
  cmd->add_flag("--quick", cfg->quick, "small version: N = 32 fields, one small volume, 5 isovalues");
  cmd->add_option("--jobs", cfg->jobs, "parallel tasks")->capture_default_str()->check(CLI::Range(1, 256));
  cmd->add_option("--isovalues", cfg->isovalues, "isovalues per real volume")->capture_default_str()->check(CLI::Range(1, 1000));
  cmd->add_option("--seed", cfg->seed, "seed of the dropout and noise models")->capture_default_str();
  cmd->add_option("--missing", cfg->missing, "streaming section: the policy compared with holes (estimate; hold acts as estimate offline)")
      ->transform(CLI::CheckedTransformer(std::map<std::string, MissingPolicy>{
          {"hole", MissingPolicy::Hole}, {"hold", MissingPolicy::Hold}, {"estimate", MissingPolicy::Estimate}}));
  cmd->add_flag("--no-streaming{false}", cfg->streaming, "skip the streaming (dropouts without holes) section");
  // Any volume, not only the shared ones: the streaming section alone.
  auto vol = std::make_shared<eval::VolumeStudyConfig>();
  cmd->add_option("--volume", vol->files,
                  "measure only the streaming setting on this volume file (repeatable; any format extract reads)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--iso", vol->isovalues, "with --volume: the isovalues (default: three inside the data)");
  cmd->add_option("--dropouts", vol->dropouts, "with --volume: the D2 dropout probabilities")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1.0));
  cmd->add_flag("--no-oracle{false}", vol->oracle, "with --volume: skip the prediction floor (faster)");
  cmd->add_flag("--no-timeline{false}", vol->timeline,
                "with --volume: skip streaming over time (the volume in motion, sent as frames with faults)");
  cmd->callback([cmd, cfg, vol] {
    if (!vol->files.empty()) {
      vol->out_dir = cfg->out_dir;
      vol->jobs = cfg->jobs;
      vol->missing = cfg->missing;
      if (cmd->count("--seed")) vol->seed = cfg->seed;
      eval::run_volume_study(*vol);
    } else {
      if (cmd->count("--iso") || cmd->count("--dropouts")) throw CLI::ValidationError("--iso and --dropouts need --volume");
      eval::run_all(*cfg);
    }
    std::cerr << "eval: wrote " << (std::filesystem::path(cfg->out_dir) / "RESULTS.md").string() << "\n";
  });
}

}  // namespace isostream::cli
