// estimator_options.hpp: the estimator flags shared by extract, eval and the
// daemon (one definition, so names and defaults cannot drift).
#pragma once
#include <CLI/CLI.hpp>

#include <map>
#include <string>

#include "isostream/normals.hpp"

namespace isostream::cli {

inline void add_estimator_options(CLI::App& app, NormalOptions& o, std::string& normals) {
  app.add_option("--normals", normals, "orientation estimator")
      ->check(CLI::IsMember(estimator_names()))
      ->capture_default_str();
  app.add_option("--lsn-face-rule", o.lsn_face_rule, "LSN rule on ambiguous faces (ablation)")
      ->transform(CLI::CheckedTransformer(std::map<std::string, LsnFaceRule>{
          {"isolate-above", LsnFaceRule::IsolateAbove}, {"isolate-below", LsnFaceRule::IsolateBelow},
          {"asymptotic", LsnFaceRule::Asymptotic}}));
  app.add_option("--lsn-average", o.lsn_average, "LSN perp averaging: unit (default) or raw")
      ->transform(CLI::CheckedTransformer(std::map<std::string, LsnAverage>{
          {"unit", LsnAverage::Unit}, {"raw", LsnAverage::Raw}}));
  app.add_option("--tet-derivative", o.tet_derivative, "spline derivative: exact (Eq. 7) or eq8 (ablation)")
      ->transform(CLI::CheckedTransformer(std::map<std::string, TetDerivative>{
          {"exact", TetDerivative::Exact}, {"eq8", TetDerivative::Eq8}}));
  app.add_option("--tet-tie", o.tet_tie, "spline tie rule: nearest (default), average, lower")
      ->transform(CLI::CheckedTransformer(std::map<std::string, TetTie>{
          {"nearest", TetTie::Nearest}, {"average", TetTie::Average}, {"lower", TetTie::Lower}}));
  app.add_flag("--tet-unit-average", o.tet_unit_average, "normalise per-cell spline gradients before the mean");
  app.add_flag("--one-sided", o.central_one_sided, "central: one-sided differences at the volume boundary");
}

inline void finish_estimator_options(NormalOptions& o, const std::string& normals) {
  o.method = *parse_estimator(normals);
}

}  // namespace isostream::cli
