// experiments.hpp: the experiments of ALGORITHMS.md §10 (the paper's Tables 1-5 and
// the dropout / noise studies it leaves as future work). Each experiment
// appends rows (experiment, dataset, parameter, method, metric, value) to a
// Results table; report.hpp turns the table into the Markdown report.
#pragma once
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <vector>

#include "isostream/eval/accuracy.hpp"
#include "isostream/fields.hpp"
#include "isostream/missing.hpp"

namespace isostream::eval {

struct Row {
  std::string experiment, dataset, param, method, metric;
  double value = 0;
};

class Results {
 public:
  void add(Row r);
  void merge(const Results& o);
  const std::vector<Row>& rows() const { return rows_; }
  // Value of the first matching row, NaN if none.
  double get(const std::string& experiment, const std::string& dataset, const std::string& param,
             const std::string& method, const std::string& metric) const;
  std::vector<Row> select(const std::string& experiment, const std::string& metric) const;
  void write_tsv(const std::string& path) const;

 private:
  std::vector<Row> rows_;
};

// Table 1/2/4 and the per-class analysis on one real volume at one isovalue:
// LSN and spline (and edge-trilinear) on the sparse grid against central
// differences on the full grid. Returns false if the surface has fewer than
// `min_vertices` vertices (then nothing is recorded).
bool real_volume_iso(const std::string& name, const Grid& g, float iso, const std::array<bool, 256>& at_risk,
                     Results& out, std::size_t min_vertices = 1000);

// Table 3: one analytic field at resolution n: central on the full grid,
// the others on the sparse grid, all against the exact gradient.
void field_accuracy(Field f, int n, Results& out, const std::string& experiment = "field");

// Table 5: undefined LSN (and spline) normals at one isovalue.
void undefined_counts(const std::string& name, const Grid& g, float iso, Results& out);

// Dropout models D1 / D2 (ALGORITHMS.md §10.5) and additive noise on an analytic field.
void dropout_study(Field f, int n, bool d2, double p, std::uint64_t seed, Results& out);
void noise_study(Field f, int n, double fraction, std::uint64_t seed, Results& out);

// Ablations: every method variant on a field.
void ablation_study(Field f, int n, Results& out);

// Isovalues for a real volume (ALGORITHMS.md §10.1): `count` integers (or floats) evenly
// spaced between the 5th and 95th percentile of the non-background values.
std::vector<float> isovalues_for(const Grid& g, int count, bool integer_data);

struct EvalConfig {
  std::string data_dir;
  std::string out_dir = "eval-out";
  bool quick = false;
  int jobs = 2;
  int isovalues = 50;
  std::uint64_t seed = 1;
  MissingPolicy missing = MissingPolicy::Estimate;  // the streaming section's policy beside holes
  bool streaming = true;                            // run the streaming section
};

// Everything above over the configured datasets, on `jobs` threads, with
// progress on stderr; writes results.tsv, RESULTS.md and the pictures.
Results run_all(const EvalConfig& cfg);

}  // namespace isostream::eval
