// isostream eval: reproduce the paper's experiments and write the report.
#include <filesystem>
#include <map>
#include <iostream>
#include <memory>

#include "commands.hpp"
#include "isostream/eval/experiments.hpp"
#include "isostream/parallel.hpp"

namespace iso::cli {

void add_eval(CLI::App& app) {
  auto cfg = std::make_shared<eval::EvalConfig>();
  cfg->data_dir = "../shared/data";
  cfg->jobs = hardware_threads();
  CLI::App* cmd = app.add_subcommand("eval", "reproduce the paper's Tables 1-5, dropout/noise studies, ablations, pictures");
  cmd->footer(
      "Writes OUT/results.tsv, OUT/RESULTS.md and OUT/img/*. Examples:\n"
      "  isostream eval --data ../shared/data --out docs       (regenerates docs/RESULTS.md)\n"
      "  isostream eval --quick --out /tmp/eval                (small version, seconds)");
  cmd->add_option("--data", cfg->data_dir, "folder with the shared volumes")->capture_default_str();
  cmd->add_option("--out", cfg->out_dir, "output folder")->capture_default_str();
  cmd->add_flag("--quick", cfg->quick, "small version: N = 32 fields, one small volume, 5 isovalues");
  cmd->add_option("--jobs", cfg->jobs, "parallel tasks")->capture_default_str()->check(CLI::Range(1, 256));
  cmd->add_option("--isovalues", cfg->isovalues, "isovalues per real volume")->capture_default_str()->check(CLI::Range(1, 1000));
  cmd->add_option("--seed", cfg->seed, "seed of the dropout and noise models")->capture_default_str();
  cmd->add_option("--missing", cfg->missing, "streaming section: the policy compared with holes (estimate; hold acts as estimate offline)")
      ->transform(CLI::CheckedTransformer(std::map<std::string, MissingPolicy>{
          {"hole", MissingPolicy::Hole}, {"hold", MissingPolicy::Hold}, {"estimate", MissingPolicy::Estimate}}));
  cmd->add_flag("--no-streaming{false}", cfg->streaming, "skip the streaming (dropouts without holes) section");
  cmd->callback([cfg] {
    eval::run_all(*cfg);
    std::cerr << "eval: wrote " << (std::filesystem::path(cfg->out_dir) / "RESULTS.md").string() << "\n";
  });
}

}  // namespace iso::cli
