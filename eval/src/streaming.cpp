// streaming.cpp: see streaming.hpp.
#include "isostream/eval/streaming.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <filesystem>
#include <functional>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <tuple>
#include <unordered_map>

#include "isostream/eval/prediction_floor.hpp"
#include "isostream/eval/report.hpp"
#include "isostream/fields.hpp"
#include "isostream/io/render.hpp"
#include "isostream/sparse.hpp"
#include "isostream/surface.hpp"

namespace isostream::eval {

double surface_area(const Mesh& m) {
  double a = 0;
  for (std::size_t t = 0; t + 2 < m.triangles.size(); t += 3) {
    const Vec3 p = to_d(m.positions[m.triangles[t]]), q = to_d(m.positions[m.triangles[t + 1]]),
               r = to_d(m.positions[m.triangles[t + 2]]);
    a += 0.5 * norm(cross(q - p, r - p));
  }
  return a;
}

SurfaceReference surface_reference(const Grid& complete, float iso) {
  SurfaceReference r;
  r.classes = classify(complete, iso);
  r.mesh = extract(complete, r.classes, iso);
  r.cd = reference_central(complete, iso, r.mesh);
  r.index.reserve(r.mesh.vertex_count());
  for (std::size_t i = 0; i < r.mesh.vertex_count(); ++i) r.index.emplace(r.mesh.keys[i], i);
  r.area = surface_area(r.mesh);
  r.spacing = complete.spacing;
  return r;
}

SurfaceScore score_surface(const SurfaceReference& ref, const Mesh& m, const std::function<void(std::size_t)>& each_common) {
  SurfaceScore sc;
  std::size_t common = 0;
  double disp = 0;
  ErrorStats vs_cd, vs_cd_inferred;
  for (std::size_t i = 0; i < m.vertex_count(); ++i) {
    const Vec3 n = to_d(m.normals[i]);
    const bool flagged = m.flagged(i, kVertexInferred);
    sc.inferred += flagged;
    auto it = ref.index.find(m.keys[i]);
    if (it == ref.index.end()) continue;
    ++common;
    const int axis = key_axis(m.keys[i]);
    disp += std::abs(to_d(m.positions[i])[axis] - to_d(ref.mesh.positions[it->second])[axis]) / ref.spacing[axis];
    const Vec3& r = ref.cd[it->second];
    if (!(norm(r) > 0)) continue;
    if (!(norm(n) > 0)) {
      ++vs_cd.vertices;
      ++vs_cd.undefined;
      continue;
    }
    vs_cd.add(angle_between(n, r));
    if (flagged) vs_cd_inferred.add(angle_between(n, r));
    if (each_common) each_common(i);
  }
  const double nref = double(ref.mesh.vertex_count());
  sc.area_kept = ref.area > 0 ? surface_area(m) / ref.area : std::nan("");
  sc.crossings_kept = nref > 0 ? double(common) / nref : std::nan("");
  sc.extra_crossings = nref > 0 ? double(m.vertex_count() - common) / nref : 0;
  sc.displacement_voxels = common ? disp / double(common) : std::nan("");
  sc.rms_vs_cd = vs_cd.rms();
  sc.rms_vs_cd_inferred = vs_cd_inferred.rms();
  sc.undefined = vs_cd.undefined;
  return sc;
}

void streaming_study(const Grid& complete, const StreamingCase& c, const std::vector<StreamingMethod>& methods,
                     Results& out) {
  std::ostringstream ps;
  ps << "iso=" << c.iso << ";p=" << c.p;
  const std::string param = ps.str();

  // Once per case: the complete data's mesh, central differences at every
  // crossing (the reference), CD's own error on analytic fields, and the
  // dropped grid every method starts from.
  const SurfaceReference ref = surface_reference(complete, c.iso);
  ErrorStats cd_exact;
  if (c.field >= 0)
    for (std::size_t i = 0; i < ref.mesh.vertex_count(); ++i) {
      const Vec3 g = field_gradient(Field(c.field), to_d(ref.mesh.positions[i]));
      if (norm(g) > 0 && norm(ref.cd[i]) > 0) cd_exact.add(angle_between(ref.cd[i], g));
    }
  const Grid dropped = dropout_d2(complete, c.p, c.seed);

  // Our fill of the dropped grid, for the residual of the estimated samples
  // (extract_surface below fills it again, the same way).
  const Grid ours_filled = fill_missing(dropped, SurfaceOptions{}.estimate_radius);
  const double ours_residual = estimate_residual(complete, dropped, ours_filled);

  auto record = [&](const std::string& method, const Mesh& m, const SurfaceStats& st, double residual) {
    // vs_exact_where_cd: auto against the exact gradient at the vertices where
    // CD on the complete grid is defined, the set cd_exact is taken over (CD
    // has no value on the volume's boundary layer, where auto is one-sided).
    ErrorStats vs_exact, vs_exact_where_cd;
    if (c.field >= 0)
      for (std::size_t i = 0; i < m.vertex_count(); ++i) {
        const Vec3 g = field_gradient(Field(c.field), to_d(m.positions[i]));
        if (!(norm(g) > 0)) continue;
        if (norm(to_d(m.normals[i])) > 0) vs_exact.add(angle_between(to_d(m.normals[i]), g));
        else { ++vs_exact.vertices; ++vs_exact.undefined; }
      }
    const SurfaceScore sc = score_surface(ref, m, [&](std::size_t i) {
      if (c.field < 0) return;
      const Vec3 g = field_gradient(Field(c.field), to_d(m.positions[i]));
      if (norm(g) > 0) vs_exact_where_cd.add(angle_between(to_d(m.normals[i]), g));
    });
    auto add = [&](const char* metric, double v) { out.add({"streaming", c.dataset, param, method, metric, v}); };
    add("area_kept", sc.area_kept);
    add("crossings_kept", sc.crossings_kept);
    add("extra_crossings", sc.extra_crossings);
    add("displacement_voxels", sc.displacement_voxels);
    add("rms_vs_cd", sc.rms_vs_cd);
    add("rms_vs_cd_inferred", sc.rms_vs_cd_inferred);
    add("undefined", double(sc.undefined + (c.field >= 0 ? vs_exact.undefined : 0)));
    add("vertices", double(m.vertex_count()));
    add("inferred_vertices", double(sc.inferred));
    add("estimated_samples", double(st.estimated));
    add("missing_samples", double(st.missing));
    add("hole_cells", double(st.extract.hole_cells));
    if (!std::isnan(residual)) add("estimate_residual", residual);
    if (c.field >= 0) {
      add("rms_vs_exact", vs_exact.rms());
      add("rms_vs_exact_where_cd", vs_exact_where_cd.rms());
      add("cd_complete_rms_vs_exact", cd_exact.rms());
    }
  };

  for (const auto& [policy, est] : methods) {
    const std::string method = std::string(missing_policy_name(policy)) + "/" + std::string(estimator_name(est));
    SurfaceOptions so;
    so.missing = policy;
    so.normals.method = est;
    SurfaceStats st;
    const Mesh m = extract_surface(dropped, c.iso, so, &st);
    record(method, m, st, policy == MissingPolicy::Hole ? std::nan("") : ours_residual);
  }

  // The prediction floor (prediction_floor.hpp): the oracle linear predictor,
  // reading the true neighbours, in place of our fill; shaded with auto.
  if (c.oracle) {
    auto shade = [&](const char* method, const Grid& g) {
      SurfaceStats st;
      const Classes cls = classify(g, c.iso);
      Mesh m = extract(g, cls, c.iso, 1, &st.extract);
      NormalOptions no;
      no.method = Estimator::Auto;
      estimate_mesh_normals(g, cls, c.iso, m, no);
      st.missing = g.size() - g.valid.count();
      record(method, m, st, estimate_residual(complete, dropped, g));
    };
    const Grid g = apply_linear_predictor(fit_linear_predictor(complete), complete, dropped, ours_filled);
    shade(kOracleMethod, g);
    // The surface oracle: the fit that knows which samples decide the
    // crossings at this isovalue, on those samples only.
    const BitMask surface = support_points(complete, ref.classes);
    const LinearPredictor lp = fit_surface_predictor(complete, surface);
    if (!lp.weights.empty()) shade(kSurfaceOracleMethod, apply_surface_predictor(lp, surface, complete, dropped, g));
  }
}

std::vector<std::string> streaming_methods(MissingPolicy ours) {
  const std::string o(missing_policy_name(ours));
  return {"hole/spline", o + "/spline", o + "/auto"};
}

namespace {

std::string num(double v, int prec = 3) { return format_number(v, prec); }

double p_of(const std::string& param) { return std::stod(param.substr(param.find(";p=") + 3)); }

// (dataset, p, method, metric) -> mean over isovalues, and the worst.
struct Agg {
  double sum = 0, worst_low = 1e300, worst_high = -1e300;
  int n = 0;
  double mean() const { return n ? sum / n : std::nan(""); }
};

}  // namespace

std::string streaming_report(const Results& r, const std::string& out_dir, MissingPolicy ours) {
  namespace fs = std::filesystem;
  const std::vector<std::string> methods = streaming_methods(ours);
  const std::string& est_spline = methods[1];
  const std::string& est_auto = methods[2];
  std::map<std::tuple<std::string, double, std::string, std::string>, Agg> agg;
  std::map<std::string, std::set<std::string>> isos;
  std::vector<std::string> datasets;
  for (const Row& row : r.rows()) {
    if (row.experiment != "streaming" || std::isnan(row.value)) continue;
    Agg& a = agg[{row.dataset, p_of(row.param), row.method, row.metric}];
    a.sum += row.value;
    a.worst_low = std::min(a.worst_low, row.value);
    a.worst_high = std::max(a.worst_high, row.value);
    ++a.n;
    if (std::find(datasets.begin(), datasets.end(), row.dataset) == datasets.end()) datasets.push_back(row.dataset);
    isos[row.dataset].insert(row.param.substr(0, row.param.find(';')));
  }
  if (datasets.empty()) return "";
  auto get = [&](const std::string& d, double p, const std::string& m, const std::string& k) {
    auto it = agg.find({d, p, m, k});
    return it == agg.end() ? std::nan("") : it->second.mean();
  };
  std::ostringstream o;
  o << "\n## Streaming setting: dropouts without holes\n\n"
       "D2 dropouts (each sample lost independently with probability p, seed 7) on the **complete** volume, "
       "extracted three ways and measured against the complete data: `hole/spline` is the behaviour before "
       "missing-sample estimation (a cell with a missing corner is a hole; spline normals), `estimate/spline` and "
       "`estimate/auto` fill missing samples (`--missing estimate`, radius 2) and shade with the spline or with "
       "`auto`. *Area* and *crossings* are the fractions of the complete surface's area and intersected edges kept "
       "(an estimate can also add crossings, so area can exceed 1); *disp.* is the mean displacement of the kept "
       "crossings along their edge, in voxels; *RMS* is the angle to central differences on the complete grid at "
       "the kept crossings; *exact* (analytic fields) is auto's angle to the exact gradient, over all its vertices "
       "and over those where CD on the complete grid is defined (CD has no value in the volume's boundary layer, "
       "where auto is one-sided, so only the second is a like-for-like comparison), beside CD's on the complete "
       "grid. *Prediction floor*: the residual (RMS of estimate minus true value over the estimated samples, in "
       "data units), crossings and auto RMS of our fill beside an oracle: the least-squares linear predictor from "
       "32 neighbours, fitted on the complete volume itself and handed the neighbours' true values even where they "
       "dropped out too. No linear rule reading any part of that neighbourhood has a smaller residual, so what the "
       "oracle still loses is the part of the data a lost sample's neighbours do not predict, not the rule's. "
       "The *surface oracle* is the same fit over only the samples on the complete surface at the isovalue (those "
       "with a 6-neighbour on the other side, the only ones whose loss can change a crossing), applied to the lost "
       "ones among them: it knows the isovalue and which samples decide the crossings, so it bounds a linear rule "
       "on them more tightly than the volume-wide fit, whose squared error is mostly that of flat regions. "
       "Each number is the mean over the dataset's isovalues (listed); `isostream eval` writes "
       "every row to results.tsv.\n\n"
       "Targets: area and crossings kept >= 0.99 at p <= 5 %, >= 0.97 at 20 %; displacement <= 0.05 voxel at 5 %; "
       "auto RMS <= 0.05 rad at 5 %, <= 0.12 at 20 %; 0 undefined; on analytic fields auto vs exact <= 1.5 x CD's.\n\n";
  std::set<double> ps;
  for (auto& [k, a] : agg) ps.insert(std::get<1>(k));
  for (const std::string& d : datasets) {
    const bool field = !std::isnan(get(d, *ps.begin(), est_auto, "rms_vs_exact"));
    o << "### " << d << "\n\nIsovalues:";
    for (const std::string& i : isos[d]) o << " " << i.substr(4);
    o << "\n\n| p | area hole | area est. | crossings hole | crossings est. | disp. est. | RMS hole/spline | "
         "RMS est./spline | RMS est./auto | auto undefined |"
      << (field ? " auto vs exact | auto vs exact where CD is defined | CD complete vs exact |" : "")
      << "\n|---|---|---|---|---|---|---|---|---|---|" << (field ? "---|---|---|" : "") << "\n";
    for (double p : ps) {
      if (std::isnan(get(d, p, est_auto, "area_kept"))) continue;
      o << "| " << num(100 * p) << " % | " << num(get(d, p, "hole/spline", "area_kept")) << " | "
        << num(get(d, p, est_auto, "area_kept")) << " | " << num(get(d, p, "hole/spline", "crossings_kept"))
        << " | " << num(get(d, p, est_auto, "crossings_kept")) << " | "
        << num(get(d, p, est_auto, "displacement_voxels"), 2) << " | "
        << num(get(d, p, "hole/spline", "rms_vs_cd")) << " | " << num(get(d, p, est_spline, "rms_vs_cd"))
        << " | **" << num(get(d, p, est_auto, "rms_vs_cd")) << "** | "
        << num(get(d, p, est_auto, "undefined")) << " |";
      if (field)
        o << " " << num(get(d, p, est_auto, "rms_vs_exact")) << " | "
          << num(get(d, p, est_auto, "rms_vs_exact_where_cd")) << " | "
          << num(get(d, p, est_auto, "cd_complete_rms_vs_exact")) << " |";
      o << "\n";
    }
    if (!std::isnan(get(d, *ps.rbegin(), kOracleMethod, "crossings_kept"))) {
      o << "\nPrediction floor:\n\n| p | residual ours | residual oracle | crossings ours | crossings oracle | "
           "crossings surface oracle | RMS auto ours | RMS auto oracle | RMS auto surface oracle |\n"
           "|---|---|---|---|---|---|---|---|---|\n";
      for (double p : ps) {
        if (std::isnan(get(d, p, kOracleMethod, "crossings_kept"))) continue;
        o << "| " << num(100 * p) << " % | " << num(get(d, p, est_auto, "estimate_residual")) << " | "
          << num(get(d, p, kOracleMethod, "estimate_residual")) << " | " << num(get(d, p, est_auto, "crossings_kept"))
          << " | " << num(get(d, p, kOracleMethod, "crossings_kept")) << " | "
          << num(get(d, p, kSurfaceOracleMethod, "crossings_kept")) << " | " << num(get(d, p, est_auto, "rms_vs_cd"))
          << " | " << num(get(d, p, kOracleMethod, "rms_vs_cd")) << " | "
          << num(get(d, p, kSurfaceOracleMethod, "rms_vs_cd")) << " |\n";
      }
    }
    // Plots against p: crossings kept and RMS vs CD.
    Results line;
    for (auto& [k, a] : agg) {
      if (std::get<0>(k) != d) continue;
      line.add({"s", d, "p=" + num(std::get<1>(k), 6), std::get<2>(k), std::get<3>(k), a.mean()});
    }
    std::string slug = d;
    for (char& ch : slug)
      if (!std::isalnum(static_cast<unsigned char>(ch))) ch = '-';
    std::vector<std::string> plotted = methods;
    plotted.push_back(kOracleMethod);  // the prediction floor, where measured
    const std::string f1 = "img/streaming-crossings-" + slug + ".svg", f2 = "img/streaming-rms-" + slug + ".svg";
    std::ofstream(fs::path(out_dir) / f1) << sweep_svg(line, "s", d, d + ": crossings kept", "dropout probability p",
                                                       plotted, "crossings_kept", "fraction kept");
    std::ofstream(fs::path(out_dir) / f2) << sweep_svg(line, "s", d, d + ": RMS angle vs complete-data CD",
                                                       "dropout probability p", plotted, "rms_vs_cd",
                                                       "RMS angle (rad)");
    o << "\n![" << f1 << "](" << f1 << ") ![" << f2 << "](" << f2 << ")\n\n";
  }
  return o.str();
}

std::vector<std::string> render_streaming_pictures(const Grid& complete, float iso, double p, std::uint64_t seed,
                                                   const std::string& label, const std::string& out_dir) {
  namespace fs = std::filesystem;
  fs::create_directories(fs::path(out_dir) / "img");
  RenderOptions ro;
  ro.width = 320;
  ro.height = 280;
  ro.camera.azimuth_deg = -60;
  ro.camera.elevation_deg = 35;
  const Grid dropped = dropout_d2(complete, p, seed);
  std::vector<Image> row;
  SurfaceOptions so;
  so.normals.method = Estimator::Auto;
  so.normals.central_one_sided = true;  // a picture: no undefined rim at the volume boundary
  row.push_back(render_mesh(extract_surface(complete, iso, so), ro));
  SurfaceOptions holes = so;
  holes.missing = MissingPolicy::Hole;
  holes.normals.method = Estimator::Spline;
  row.push_back(render_mesh(extract_surface(dropped, iso, holes), ro));
  SurfaceOptions est_spline = so;
  est_spline.normals.method = Estimator::Spline;
  RenderOptions plain = ro;
  plain.show_inferred = false;
  row.push_back(render_mesh(extract_surface(dropped, iso, est_spline), plain));
  row.push_back(render_mesh(extract_surface(dropped, iso, so), plain));
  row.push_back(render_mesh(extract_surface(dropped, iso, so), ro));
  const std::string file = "img/streaming-" + label + ".png";
  write_png(side_by_side(row), (fs::path(out_dir) / file).string());
  return {file};
}

}  // namespace isostream::eval
