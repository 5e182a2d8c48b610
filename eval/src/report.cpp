// report.cpp: tables, sentences computed from the results, plots, pictures.
#include "isostream/eval/report.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <set>
#include <sstream>

#include "isostream/marching_cubes.hpp"
#include "isostream/io/render.hpp"
#include "isostream/sparse.hpp"

namespace isostream::eval {

std::string format_number(double v, int precision) {
  if (std::isnan(v)) return "–";
  std::ostringstream s;
  s.precision(precision);
  s << v;
  return s.str();
}

namespace {

std::string num(double v, int prec = 4) { return format_number(v, prec); }

double param_value(const std::string& p) {
  const auto eq = p.find('=');
  return std::stod(p.substr(eq + 1));
}

// Mean over params of the per-param rms for (experiment, dataset, method).
double mean_rms(const Results& r, const std::string& e, const std::string& d, const std::string& m, int* count = nullptr) {
  double sum = 0;
  int n = 0;
  for (const Row& row : r.rows())
    if (row.experiment == e && row.dataset == d && row.method == m && row.metric == "rms" && !std::isnan(row.value)) {
      sum += row.value;
      ++n;
    }
  if (count) *count = n;
  return n ? sum / n : std::nan("");
}

std::vector<std::string> datasets(const Results& r, const std::string& e) {
  std::vector<std::string> out;
  for (const Row& row : r.rows())
    if (row.experiment == e && std::find(out.begin(), out.end(), row.dataset) == out.end()) out.push_back(row.dataset);
  return out;
}

std::vector<std::string> params(const Results& r, const std::string& e, const std::string& d) {
  std::vector<std::string> out;
  for (const Row& row : r.rows())
    if (row.experiment == e && row.dataset == d && std::find(out.begin(), out.end(), row.param) == out.end())
      out.push_back(row.param);
  return out;
}

}  // namespace

std::string sweep_svg(const Results& r, const std::string& e, const std::string& d, const std::string& title,
                      const std::string& xlabel) {
  return sweep_svg(r, e, d, title, xlabel, estimator_names(), "rms", "RMS angular error (rad)");
}

std::string sweep_svg(const Results& r, const std::string& e, const std::string& d, const std::string& title,
                      const std::string& xlabel, const std::vector<std::string>& methods, const std::string& metric,
                      const std::string& ylabel) {
  const char* colors[] = {"#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02"};
  std::map<std::string, std::vector<std::pair<double, double>>> lines;
  double xmax = 0, ymax = 0, xmin = 1e300;
  for (const Row& row : r.rows()) {
    if (row.experiment != e || row.dataset != d || row.metric != metric || std::isnan(row.value)) continue;
    // Only the lines drawn set the axes: another method's rows would squash them.
    if (std::find(methods.begin(), methods.end(), row.method) == methods.end()) continue;
    const double x = param_value(row.param);
    lines[row.method].push_back({x, row.value});
    xmax = std::max(xmax, x);
    xmin = std::min(xmin, x);
    ymax = std::max(ymax, row.value);
  }
  const double W = 560, H = 340, L = 60, R = 150, T = 30, B = 45;
  const bool logx = xmin > 0 && xmax / xmin > 20;
  auto X = [&](double x) {
    const double a = logx ? std::log10(xmin) : 0, b = logx ? std::log10(xmax) : xmax;
    const double v = logx ? std::log10(x) : x;
    return L + (W - L - R) * (b > a ? (v - a) / (b - a) : 0);
  };
  auto Y = [&](double y) { return H - B - (H - T - B) * (ymax > 0 ? y / (ymax * 1.05) : 0); };
  std::ostringstream s;
  s << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << W << "\" height=\"" << H
    << "\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
    << "<text x=\"" << W / 2 << "\" y=\"18\" text-anchor=\"middle\" font-size=\"14\">" << title << "</text>\n"
    << "<line x1=\"" << L << "\" y1=\"" << H - B << "\" x2=\"" << W - R << "\" y2=\"" << H - B << "\" stroke=\"black\"/>\n"
    << "<line x1=\"" << L << "\" y1=\"" << T << "\" x2=\"" << L << "\" y2=\"" << H - B << "\" stroke=\"black\"/>\n"
    << "<text x=\"" << (L + W - R) / 2 << "\" y=\"" << H - 10 << "\" text-anchor=\"middle\">" << xlabel << "</text>\n"
    << "<text x=\"15\" y=\"" << (T + H - B) / 2 << "\" transform=\"rotate(-90 15 " << (T + H - B) / 2
    << ")\" text-anchor=\"middle\">" << ylabel << "</text>\n";
  for (int i = 0; i <= 4; ++i) {
    const double y = ymax * 1.05 * i / 4;
    s << "<text x=\"" << L - 5 << "\" y=\"" << Y(y) + 4 << "\" text-anchor=\"end\">" << num(y, 2) << "</text>\n";
  }
  std::set<double> xs;
  for (auto& [m, pts] : lines) for (auto& p : pts) xs.insert(p.first);
  for (double x : xs) s << "<text x=\"" << X(x) << "\" y=\"" << H - B + 15 << "\" text-anchor=\"middle\">" << num(x, 3) << "</text>\n";
  int k = 0;
  for (const std::string& m : methods) {
    auto it = lines.find(m);
    if (it == lines.end() || k >= 6) continue;
    auto pts = it->second;
    std::sort(pts.begin(), pts.end());
    s << "<polyline fill=\"none\" stroke=\"" << colors[k] << "\" stroke-width=\"2\" points=\"";
    for (auto& p : pts) s << X(p.first) << "," << Y(p.second) << " ";
    s << "\"/>\n";
    for (auto& p : pts) s << "<circle cx=\"" << X(p.first) << "\" cy=\"" << Y(p.second) << "\" r=\"3\" fill=\"" << colors[k] << "\"/>\n";
    s << "<text x=\"" << W - R + 10 << "\" y=\"" << T + 20 + 18 * k << "\" fill=\"" << colors[k] << "\">" << m << "</text>\n";
    ++k;
  }
  s << "</svg>\n";
  return s.str();
}

std::vector<std::string> render_pictures(const Grid& g, float iso, const std::string& label, const std::string& out_dir) {
  namespace fs = std::filesystem;
  fs::create_directories(fs::path(out_dir) / "img");
  const Classes cls = classify(g, iso);
  Mesh full = extract(g, cls, iso);
  const SparseGrid sp = sparse_convert(g, iso);
  RenderOptions ro;
  ro.width = 420;
  ro.height = 360;
  ro.camera.azimuth_deg = -60;
  ro.camera.elevation_deg = 35;
  std::vector<Image> shaded, errors;
  const std::vector<Vec3> ref = reference_central(g, iso, full);
  for (const char* m : {"central", "lsn", "spline"}) {
    Mesh mm = full;
    const bool sparse = std::string(m) != "central";
    NormalOptions opt = method(m).options;
    opt.central_one_sided = true;  // a picture, not a measurement: no undefined rim at the volume boundary
    estimate_mesh_normals(sparse ? sp.grid : g, sparse ? sp.classes : cls, iso, mm, opt);
    shaded.push_back(render_mesh(mm, ro));
    if (sparse) {
      std::vector<Vec3> colors(mm.vertex_count());
      for (std::size_t i = 0; i < colors.size(); ++i) {
        const Vec3 n = to_d(mm.normals[i]);
        const double t = norm(n) > 0 && norm(ref[i]) > 0 ? angle_between(n, ref[i]) / 0.5 : 0;
        colors[i] = colormap(t);
      }
      RenderOptions eo = ro;
      eo.vertex_colors = &colors;
      errors.push_back(render_mesh(mm, eo));
    }
  }
  const std::string a = "img/" + label + "-estimators.png", b = "img/" + label + "-error.png";
  write_png(side_by_side(shaded), (fs::path(out_dir) / a).string());
  write_png(side_by_side(errors), (fs::path(out_dir) / b).string());
  return {a, b};
}

std::vector<std::string> render_undefined_picture(const Grid& g8, float iso, const std::string& out_dir) {
  namespace fs = std::filesystem;
  fs::create_directories(fs::path(out_dir) / "img");
  const SparseGrid sp = sparse_convert(g8, iso);
  Mesh m = extract(sp.grid, sp.classes, iso);
  RenderOptions ro;
  ro.width = 420;
  ro.height = 360;
  std::vector<Image> panels;
  for (const char* name : {"lsn", "spline"}) {
    Mesh mm = m;
    estimate_mesh_normals(sp.grid, sp.classes, iso, mm, method(name).options);
    panels.push_back(render_mesh(mm, ro));
  }
  const std::string a = "img/undefined-lsn-vs-spline.png";
  write_png(side_by_side(panels), (fs::path(out_dir) / a).string());
  return {a};
}

std::string markdown_report(const Results& r, const EvalConfig& cfg, double seconds) {
  std::ostringstream o;
  o << "# Results: the paper's experiments on our data\n\n"
    << "Regenerate with `build/client/isostream eval --data DATA" << (cfg.quick ? " --quick" : "")
    << " --out " << cfg.out_dir << "` (after `deploy/test.sh` or `deploy/demo.sh` has built it); this run took "
    << num(seconds, 3) << " s with " << cfg.jobs << " job(s) on a 2-core machine; raw numbers in `results.tsv`. "
    << "Protocol: docs/ALGORITHMS.md §10. Angles are in radians; RMS is over the vertices where "
    << "both the estimate and the reference are defined; undefined estimates are counted, not averaged. "
    << "The paper's numbers (Wood & Newman, Tables 1–5) are quoted beside ours; only Lobster is a common "
    << "dataset (ours is downsampled to 120×120×34), three of the analytic fields are substitutes, so "
    << "only the relative comparisons carry over.\n\n";

  // ---- Table 1
  o << "## Table 1 analogue: mean RMS error against central differences, real volumes\n\n"
    << "Sparse grid (only the endpoints of intersected edges kept); reference: CD on the full grid; mean "
    << "of the per-isovalue RMS.\n\n| volume | isovalues | spline (ours) | LSN | edge-trilinear | CD undefined on sparse grid |\n|---|---|---|---|---|---|\n";
  int spline_wins = 0, vols = 0;
  for (const std::string& d : datasets(r, "real")) {
    int n = 0;
    const double s = mean_rms(r, "real", d, "spline", &n), l = mean_rms(r, "real", d, "lsn"),
                 t = mean_rms(r, "real", d, "edge-trilinear");
    double undef = 0, verts = 0;
    for (const Row& row : r.rows())
      if (row.experiment == "real" && row.dataset == d) {
        if (row.method == "central-sparse" && row.metric == "undefined") undef += row.value;
        if (row.method == "spline" && row.metric == "vertices") verts += row.value;
      }
    o << "| " << d << " | " << n << " | " << num(s) << " | " << num(l) << " | " << num(t) << " | "
      << num(verts > 0 ? 100 * undef / verts : std::nan(""), 3) << " % |\n";
    ++vols;
    spline_wins += s < l;
  }
  o << "\nPaper (Ours / LSN): Foot 0.531 / 0.547, Frog 0.569 / 0.589, **Lobster 0.369 / 0.375**, MRA 0.639 / "
       "0.653, Piggy bank 0.876 / 0.898, Backpack 0.561 / 0.568, Sheep heart 0.313 / 0.315, Engine 0.204 / 0.187.\n\n"
    << "*Where and why it differs:* the spline beats LSN on " << spline_wins << " of " << vols
    << " volumes here, against 7 of 8 in the paper; absolute errors differ because the volumes and "
       "resolutions differ (our Lobster is about 2.5× coarser per axis, which raises every error).\n\n";

  // ---- Table 2
  o << "## Table 2 analogue: individual isosurfaces\n\n| volume | isovalue | vertices | spline (ours) | LSN |\n|---|---|---|---|---|\n";
  for (const std::string& d : datasets(r, "real")) {
    const auto ps = params(r, "real", d);
    for (std::size_t i = 0; i < ps.size(); i += std::max<std::size_t>(1, ps.size() / 3))
      o << "| " << d << " | " << ps[i].substr(4) << " | " << num(r.get("real", d, ps[i], "spline", "vertices"), 7)
        << " | " << num(r.get("real", d, ps[i], "spline", "rms")) << " | " << num(r.get("real", d, ps[i], "lsn", "rms")) << " |\n";
  }
  o << "\nPaper, Lobster (Ours / LSN): 50: 0.318 / 0.316, 65: 0.329 / 0.332, 80: 0.336 / 0.338.\n\n"
    << "*Where and why it differs:* per-isosurface differences between the two estimators are small in both, "
       "a few per cent, and the sign can flip from one isovalue to the next, as in the paper's Lobster rows.\n\n";

  // ---- Table 3
  o << "## Table 3 analogue: analytic fields against the exact gradient\n\n"
    << "Zero level set; CD on the full grid, the others on the sparse grid; boundary vertices excluded for all.\n\n"
    << "| field | N | vertices | spline (ours) | LSN | CD | edge-trilinear | boundary excluded |\n|---|---|---|---|---|---|---|---|\n";
  int cd_best = 0, fields_n = 0;
  for (const std::string& d : datasets(r, "field"))
    for (const std::string& p : params(r, "field", d)) {
      const double s = r.get("field", d, p, "spline", "rms"), l = r.get("field", d, p, "lsn", "rms"),
                   c = r.get("field", d, p, "central", "rms");
      o << "| " << d << " | " << p.substr(2) << " | " << num(r.get("field", d, p, "spline", "vertices"), 8) << " | "
        << num(s) << " | " << num(l) << " | " << num(c) << " | " << num(r.get("field", d, p, "edge-trilinear", "rms"))
        << " | " << num(r.get("field", d, p, "all", "boundary_excluded"), 8) << " |\n";
      ++fields_n;
      cd_best += c < s && c < l;
    }
  o << "\nPaper (Ours / LSN / CD): Mar-Lobb 0.0545 / 0.0616 / 0.0718, Six Peaks 0.0139 / 0.0534 / 0.0179, "
       "Genus_3 0.00622 / 0.00506 / 0.000265, Flower 0.0261 / 0.0261 / 0.0183, Peaks 0.0372 / 0.0235 / 0.0218.\n\n"
    << "*Where and why it differs:* CD, which sees the full grid, is best in " << cd_best << " of " << fields_n
    << " rows here, as the paper's text says it should be; the paper's own Six Peaks and Mar-Lobb rows break "
       "that pattern, probably because of their (unknown) resolutions and field definitions (our Six Peaks, "
       "Flower and Peaks are substitutes).\n\n";

  // ---- Table 4
  o << "## Table 4 analogue: at-risk cases (ALGORITHMS.md §10.4, operationalisation B)\n\n";
  const auto risk = at_risk_cases(LsnFaceRule::IsolateAbove, M_PI / 2);
  const auto risk_matched = at_risk_cases(LsnFaceRule::IsolateBelow, M_PI / 2);
  o << "At-risk cases: " << std::count(risk.begin(), risk.end(), true) << " of 256 with the default LSN face rule ("
    << std::count(risk_matched.begin(), risk_matched.end(), true) << " with the rule matched to the table); the "
       "paper reports 146, which no single-cell protocol we tried reproduces.\n\n"
    << "| volume | spline (ours) | LSN |\n|---|---|---|\n";
  for (const std::string& d : datasets(r, "at-risk"))
    o << "| " << d << " | " << num(mean_rms(r, "at-risk", d, "spline")) << " | " << num(mean_rms(r, "at-risk", d, "lsn")) << " |\n";
  o << "\nPaper (Ours / LSN): MRA 0.639 / 0.651, Foot 0.922 / 0.933, Frog 0.652 / 0.689, Lobster 0.479 / 0.478.\n\n"
    << "*Where and why it differs:* our at-risk set is a different (smaller) set of cases than the paper's, so "
       "these vertices are a different subset; the comparison that carries over is the sign of spline − LSN.\n\n";

  // ---- Table 5
  o << "## Table 5 analogue: undefined orientations\n\n| dataset | isovalue | vertices | LSN undefined | % | spline undefined |\n|---|---|---|---|---|---|\n";
  for (const std::string& d : datasets(r, "undefined"))
    for (const std::string& p : params(r, "undefined", d)) {
      const double v = r.get("undefined", d, p, "lsn", "vertices"), u = r.get("undefined", d, p, "lsn", "undefined");
      o << "| " << d << " | " << p.substr(4) << " | " << num(v, 8) << " | " << num(u, 8) << " | "
        << num(v > 0 ? 100 * u / v : std::nan(""), 3) << " | " << num(r.get("undefined", d, p, "spline", "undefined"), 8) << " |\n";
    }
  o << "\nPaper: Foot 12204 of 278894 (4.36 %), Frog 1263 of 101841 (1.24 %), Lobster 2946 of 149250 (1.97 %), "
       "Engine 4704 of 637854 (0.74 %), Mar-Lobb 0 of 603343, Six Peaks 8 of 2004650.\n\n"
    << "*Where and why it differs:* as in the paper, LSN fails only where grid values equal the isovalue "
       "(8-bit data and quantised fields) and the spline never does; the rates depend on each volume's histogram "
       "at the isovalue.\n\n";

  // ---- per class
  o << "## Per-base-topology breakdown (ALGORITHMS.md §10.3), all real volumes and isovalues\n\n"
    << "A vertex counts once for each of its cells' rotation classes.\n\n| class | incidences | spline (ours) | LSN |\n|---|---|---|---|\n";
  std::map<std::string, std::map<std::string, std::pair<double, double>>> cls;  // label -> method -> (sum_sq, count)
  for (const Row& row : r.rows()) {
    if (row.experiment != "class") continue;
    const std::string label = row.dataset.substr(row.dataset.rfind('/') + 1);
    auto& acc = cls[label][row.method];
    (row.metric == "sum_sq" ? acc.first : acc.second) += row.value;
  }
  for (int c = 0; c < kRotationClasses; ++c) {
    const std::string label = rotation_class_label(c);
    if (!cls.count(label)) continue;
    auto rms = [&](const char* m) { auto& a = cls[label][m]; return a.second ? std::sqrt(a.first / a.second) : std::nan(""); };
    o << "| " << label << " | " << num(cls[label]["spline"].second, 9) << " | " << num(rms("spline")) << " | " << num(rms("lsn")) << " |\n";
  }
  o << "\nPaper: the spline is much better on its cases 7, 10, 12, 13, 15, 19 and LSN better on case 8; "
       "its case numbering is unknown (ALGORITHMS.md §2.4), so only the pattern can be compared.\n\n";

  // ---- beyond
  o << "## Beyond the paper: dropouts and noise (ALGORITHMS.md §10.5)\n\n";
  for (const char* e : {"dropout-d1", "dropout-d2", "noise"}) {
    o << "### " << e << "\n\n| field | parameter | triangles | hole cells | CD | LSN | spline | edge-trilinear | undefined CD / LSN / spline |\n|---|---|---|---|---|---|---|---|---|\n";
    for (const std::string& d : datasets(r, e))
      for (const std::string& p : params(r, e, d))
        o << "| " << d << " | " << p << " | " << num(r.get(e, d, p, "all", "triangles"), 8) << " | "
          << num(r.get(e, d, p, "all", "hole_cells"), 8) << " | " << num(r.get(e, d, p, "central", "rms")) << " | "
          << num(r.get(e, d, p, "lsn", "rms")) << " | " << num(r.get(e, d, p, "spline", "rms")) << " | "
          << num(r.get(e, d, p, "edge-trilinear", "rms")) << " | " << num(r.get(e, d, p, "central", "undefined"), 8)
          << " / " << num(r.get(e, d, p, "lsn", "undefined"), 8) << " / " << num(r.get(e, d, p, "spline", "undefined"), 8) << " |\n";
    o << "\n";
    for (const std::string& d : datasets(r, e)) o << "![" << e << " " << d << "](img/" << e << "-" << d << ".svg)\n";
    o << "\n";
  }
  o << "D1 drops only non-support samples: the mesh does not change, LSN (which reads only vertex positions and "
       "classes) is unaffected, the spline falls back to the other apex where its tetrahedron lost a corner "
       "(ALGORITHMS.md §6.6) and stays defined, and CD becomes undefined at more and more vertices. D2 drops any sample, which "
       "removes cells (holes) and leaves every estimator only the cells that remain.\n\n";

  // ---- ablations
  o << "## Ablations (sparse grid, exact reference)\n\n| field | " ;
  const auto am = ablation_methods();
  for (const auto& m : am) o << m.name << " | ";
  o << "\n|---|";
  for (std::size_t i = 0; i < am.size(); ++i) o << "---|";
  o << "\n";
  for (const std::string& d : datasets(r, "ablation")) {
    const auto ps = params(r, "ablation", d);
    o << "| " << d << " " << ps.front() << " | ";
    for (const auto& m : am) o << num(r.get("ablation", d, ps.front(), m.name, "rms")) << " | ";
    o << "\n";
  }
  o << "\nDefaults: `lsn` = unit averaging with the isolate-above face rule; `spline` = exact derivative (Eq. 7), "
       "nearest-apex tie rule, raw mean over cells.\n";
  return o.str();
}

}  // namespace isostream::eval
