// experiments.cpp: the protocol of ALGORITHMS.md §10 (see experiments.hpp).
#include "isostream/eval/experiments.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <limits>
#include <sstream>

#include "isostream/marching_cubes.hpp"
#include "isostream/sparse.hpp"

namespace isostream::eval {

void Results::add(Row r) { rows_.push_back(std::move(r)); }
void Results::merge(const Results& o) { rows_.insert(rows_.end(), o.rows_.begin(), o.rows_.end()); }

double Results::get(const std::string& e, const std::string& d, const std::string& p, const std::string& m,
                    const std::string& k) const {
  for (const Row& r : rows_)
    if (r.experiment == e && r.dataset == d && r.param == p && r.method == m && r.metric == k) return r.value;
  return std::numeric_limits<double>::quiet_NaN();
}

std::vector<Row> Results::select(const std::string& e, const std::string& k) const {
  std::vector<Row> out;
  for (const Row& r : rows_)
    if (r.experiment == e && r.metric == k) out.push_back(r);
  return out;
}

void Results::write_tsv(const std::string& path) const {
  std::ofstream o(path);
  o << "experiment\tdataset\tparam\tmethod\tmetric\tvalue\n" << std::setprecision(9);
  for (const Row& r : rows_)
    o << r.experiment << '\t' << r.dataset << '\t' << r.param << '\t' << r.method << '\t' << r.metric << '\t' << r.value << '\n';
  if (!o) throw std::runtime_error(path + ": write failed");
}

namespace {

std::string fmt(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

void record(Results& out, const std::string& e, const std::string& d, const std::string& p, const std::string& m,
            const ErrorStats& s) {
  out.add({e, d, p, m, "rms", s.rms()});
  out.add({e, d, p, m, "vertices", double(s.vertices)});
  out.add({e, d, p, m, "undefined", double(s.undefined)});
  out.add({e, d, p, m, "excluded", double(s.excluded)});
}

const char* kSparseMethods[] = {"lsn", "spline", "edge-trilinear"};

}  // namespace

bool real_volume_iso(const std::string& name, const Grid& g, float iso, const std::array<bool, 256>& at_risk,
                     Results& out, std::size_t min_vertices) {
  const Classes full_cls = classify(g, iso);
  const Mesh mesh = extract(g, full_cls, iso);
  if (mesh.vertex_count() < min_vertices) return false;
  const std::vector<Vec3> ref = reference_central(g, iso, mesh);
  const SparseGrid sp = sparse_convert(g, iso);
  const auto cases = incident_cases(g, full_cls, mesh);
  const McTable& table = mc_table();
  const std::string p = "iso=" + fmt(iso);
  // Motivation statistic: how often CD itself is undefined on the sparse grid.
  {
    NormalStats st;
    for (auto key : mesh.keys) estimate_normal(sp.grid, sp.classes, iso, key, method("central").options, &st);
    out.add({"real", name, p, "central-sparse", "undefined", double(st.undefined)});
  }
  for (const char* mname : kSparseMethods) {
    const Method m = method(mname);
    const auto theta = angles(sp.grid, sp.classes, iso, mesh, m.options, ref);
    record(out, "real", name, p, m.name, summarize(theta));
    ErrorStats risk;
    std::array<ErrorStats, kRotationClasses> per_class{};
    for (std::size_t v = 0; v < theta.size(); ++v) {
      if (theta[v] < 0 || std::isnan(theta[v])) continue;
      bool in_risk = false;
      for (int c : cases[v]) {
        if (c < 0) continue;
        per_class[table.cases[std::size_t(c)].rotation_class].add(theta[v]);
        in_risk |= at_risk[std::size_t(c)];
      }
      if (in_risk) risk.add(theta[v]);
    }
    out.add({"at-risk", name, p, m.name, "rms", risk.rms()});
    out.add({"at-risk", name, p, m.name, "vertices", double(risk.measured)});
    for (int c = 0; c < kRotationClasses; ++c) {
      if (!per_class[std::size_t(c)].measured) continue;
      out.add({"class", name + "/" + rotation_class_label(c), p, m.name, "sum_sq", per_class[std::size_t(c)].sum_sq});
      out.add({"class", name + "/" + rotation_class_label(c), p, m.name, "count", double(per_class[std::size_t(c)].measured)});
    }
  }
  return true;
}

void field_accuracy(Field f, int n, Results& out, const std::string& experiment) {
  const Grid g = sample_field(f, n);
  const Classes cls = classify(g, 0);
  const Mesh mesh = extract(g, cls, 0);
  std::vector<Vec3> ref = reference_exact(g, 0, mesh, int(f));
  // Boundary vertices (where CD on the full grid is undefined) are excluded
  // for every method, so all are compared on the same vertex set.
  const Method cd = method("central");
  std::size_t boundary = 0;
  for (std::size_t i = 0; i < mesh.vertex_count(); ++i)
    if (!(norm(estimate_normal(g, cls, 0, mesh.keys[i], cd.options)) > 0)) { ref[i] = {}; ++boundary; }
  const std::string ds(field_info(f).name), p = "n=" + std::to_string(n);
  record(out, experiment, ds, p, "central", summarize(angles(g, cls, 0, mesh, cd.options, ref)));
  out.add({experiment, ds, p, "all", "boundary_excluded", double(boundary)});
  const SparseGrid sp = sparse_convert(g, 0);
  for (const char* mname : kSparseMethods) {
    const Method m = method(mname);
    record(out, experiment, ds, p, m.name, summarize(angles(sp.grid, sp.classes, 0, mesh, m.options, ref)));
  }
}

void undefined_counts(const std::string& name, const Grid& g, float iso, Results& out) {
  const SparseGrid sp = sparse_convert(g, iso);
  const Mesh mesh = extract(sp.grid, sp.classes, iso);
  const std::string p = "iso=" + fmt(iso);
  for (const char* mname : {"lsn", "spline", "edge-trilinear"}) {
    NormalStats st;
    for (auto key : mesh.keys) estimate_normal(sp.grid, sp.classes, iso, key, method(mname).options, &st);
    out.add({"undefined", name, p, mname, "undefined", double(st.undefined)});
    out.add({"undefined", name, p, mname, "vertices", double(mesh.vertex_count())});
  }
}

void dropout_study(Field f, int n, bool d2, double p, std::uint64_t seed, Results& out) {
  const Grid full = sample_field(f, n);
  const std::string e = d2 ? "dropout-d2" : "dropout-d1", ds(field_info(f).name), param = "p=" + fmt(p);
  Grid grid;
  Classes cls;
  if (d2) {
    grid = dropout_d2(full, p, seed);
    cls = classify(grid, 0);
  } else {
    SparseGrid sp = dropout_d1(full, 0, p, seed);
    grid = std::move(sp.grid);
    cls = std::move(sp.classes);
  }
  ExtractStats es;
  const Mesh mesh = extract(grid, cls, 0, 1, &es);
  const std::vector<Vec3> ref = reference_exact(grid, 0, mesh, int(f));
  out.add({e, ds, param, "all", "hole_cells", double(es.hole_cells)});
  out.add({e, ds, param, "all", "triangles", double(mesh.triangle_count())});
  for (const char* mname : {"central", "lsn", "spline", "edge-trilinear"}) {
    const Method m = method(mname);
    record(out, e, ds, param, m.name, summarize(angles(grid, cls, 0, mesh, m.options, ref)));
  }
}

void noise_study(Field f, int n, double fraction, std::uint64_t seed, Results& out) {
  const Grid noisy = add_noise(sample_field(f, n), fraction, seed);
  const std::string ds(field_info(f).name), param = "k=" + fmt(fraction * 100) + "%";
  const Classes cls = classify(noisy, 0);
  const Mesh mesh = extract(noisy, cls, 0);
  const std::vector<Vec3> ref = reference_exact(noisy, 0, mesh, int(f));  // clean field's exact gradient
  record(out, "noise", ds, param, "central", summarize(angles(noisy, cls, 0, mesh, method("central").options, ref)));
  const SparseGrid sp = sparse_convert(noisy, 0);
  for (const char* mname : kSparseMethods) {
    const Method m = method(mname);
    record(out, "noise", ds, param, m.name, summarize(angles(sp.grid, sp.classes, 0, mesh, m.options, ref)));
  }
}

void ablation_study(Field f, int n, Results& out) {
  const Grid g = sample_field(f, n);
  const SparseGrid sp = sparse_convert(g, 0);
  const Mesh mesh = extract(sp.grid, sp.classes, 0);
  const std::vector<Vec3> ref = reference_exact(g, 0, mesh, int(f));
  const std::string ds(field_info(f).name), p = "n=" + std::to_string(n);
  for (const Method& m : ablation_methods())
    record(out, "ablation", ds, p, m.name, summarize(angles(sp.grid, sp.classes, 0, mesh, m.options, ref)));
}

std::vector<float> isovalues_for(const Grid& g, int count, bool integer_data) {
  std::vector<float> v;
  float lo = std::numeric_limits<float>::max();
  for (std::size_t i = 0; i < g.size(); ++i)
    if (g.valid.get(i)) lo = std::min(lo, g.values[i]);
  for (std::size_t i = 0; i < g.size(); ++i)
    if (g.valid.get(i) && g.values[i] > lo) v.push_back(g.values[i]);  // non-background
  if (v.empty()) return {};
  std::sort(v.begin(), v.end());
  const double p5 = v[v.size() * 5 / 100], p95 = v[std::min(v.size() - 1, v.size() * 95 / 100)];
  std::vector<float> out;
  for (int i = 0; i < count; ++i) {
    double x = count > 1 ? p5 + (p95 - p5) * i / (count - 1) : p5;
    if (integer_data) x = std::round(x);
    if (out.empty() || float(x) != out.back()) out.push_back(float(x));
  }
  return out;
}

}  // namespace isostream::eval
