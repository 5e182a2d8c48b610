// accuracy.cpp
#include "isostream/eval/accuracy.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>

#include "isostream/fields.hpp"

namespace isostream::eval {

void ErrorStats::merge(const ErrorStats& o) {
  vertices += o.vertices;
  measured += o.measured;
  undefined += o.undefined;
  excluded += o.excluded;
  sum_sq += o.sum_sq;
}

double ErrorStats::rms() const {
  return measured ? std::sqrt(sum_sq / double(measured)) : std::numeric_limits<double>::quiet_NaN();
}

Method method(const std::string& name) {
  Method m{name, {}};
  auto& o = m.options;
  if (name == "central") o.method = Estimator::Central;
  else if (name == "lsn") o.method = Estimator::Lsn;
  else if (name == "lsn-raw") { o.method = Estimator::Lsn; o.lsn_average = LsnAverage::Raw; }
  else if (name == "lsn-isolate-below") { o.method = Estimator::Lsn; o.lsn_face_rule = LsnFaceRule::IsolateBelow; }
  else if (name == "lsn-asymptotic") { o.method = Estimator::Lsn; o.lsn_face_rule = LsnFaceRule::Asymptotic; }
  else if (name == "spline") o.method = Estimator::Spline;
  else if (name == "spline-eq8") { o.method = Estimator::Spline; o.tet_derivative = TetDerivative::Eq8; }
  else if (name == "spline-tie-average") { o.method = Estimator::Spline; o.tet_tie = TetTie::Average; }
  else if (name == "spline-tie-lower") { o.method = Estimator::Spline; o.tet_tie = TetTie::Lower; }
  else if (name == "spline-unit-average") { o.method = Estimator::Spline; o.tet_unit_average = true; }
  else if (name == "edge-trilinear") o.method = Estimator::EdgeTrilinear;
  else throw std::invalid_argument("unknown method " + name);
  return m;
}

std::vector<Method> ablation_methods() {
  std::vector<Method> out;
  for (const char* n : {"lsn", "lsn-raw", "lsn-isolate-below", "lsn-asymptotic", "spline", "spline-eq8",
                        "spline-tie-average", "spline-tie-lower", "spline-unit-average", "edge-trilinear"})
    out.push_back(method(n));
  return out;
}

std::vector<Vec3> reference_central(const Grid& full, float iso, const Mesh& mesh) {
  const Classes cls = classify(full, iso);
  NormalOptions o;
  o.method = Estimator::Central;
  std::vector<Vec3> ref(mesh.vertex_count());
  for (std::size_t i = 0; i < ref.size(); ++i) ref[i] = estimate_normal(full, cls, iso, mesh.keys[i], o);
  return ref;
}

std::vector<Vec3> reference_exact(const Grid& grid, float iso, const Mesh& mesh, int field) {
  std::vector<Vec3> ref(mesh.vertex_count());
  for (std::size_t i = 0; i < ref.size(); ++i) {
    const Vec3 x = edge_vertex(grid, key_point(mesh.keys[i]), key_axis(mesh.keys[i]), iso);
    ref[i] = field_gradient(Field(field), x);
  }
  return ref;
}

std::vector<double> angles(const Grid& grid, const Classes& cls, float iso, const Mesh& mesh,
                           const NormalOptions& opt, const std::vector<Vec3>& reference, NormalStats* st) {
  std::vector<double> theta(mesh.vertex_count());
  for (std::size_t i = 0; i < theta.size(); ++i) {
    const Vec3 n = estimate_normal(grid, cls, iso, mesh.keys[i], opt, st);
    if (!(norm(reference[i]) > 0)) theta[i] = -1;
    else if (!(norm(n) > 0)) theta[i] = std::numeric_limits<double>::quiet_NaN();
    else theta[i] = angle_between(n, reference[i]);
  }
  return theta;
}

ErrorStats summarize(const std::vector<double>& theta) {
  ErrorStats s;
  for (double t : theta) {
    if (t == -1) { ++s.vertices; ++s.excluded; }
    else if (std::isnan(t)) { ++s.vertices; ++s.undefined; }
    else s.add(t);
  }
  return s;
}

std::vector<std::array<int, 4>> incident_cases(const Grid& g, const Classes& cls, const Mesh& mesh) {
  std::vector<std::array<int, 4>> out(mesh.vertex_count());
  for (std::size_t v = 0; v < out.size(); ++v) {
    const int a = key_axis(mesh.keys[v]), b = (a + 1) % 3, c = (a + 2) % 3;
    const Index3 P = g.coords(key_point(mesh.keys[v]));
    int n = 0;
    out[v].fill(-1);
    for (int u = 0; u < 2; ++u)
      for (int w = 0; w < 2; ++w) {
        Index3 m = P;
        m[b] -= u;
        m[c] -= w;
        if (m[b] < 0 || m[c] < 0 || m[b] + 1 >= g.dims[b] || m[c] + 1 >= g.dims[c]) continue;
        const int cs = cell_case(g, cls, m[0], m[1], m[2]);
        out[v][std::size_t(n++)] = cs < 0 ? -1 : cs;
      }
  }
  return out;
}

std::array<bool, 256> at_risk_cases(LsnFaceRule rule, double threshold) {
  std::array<bool, 256> risk{};
  const McTable& table = mc_table();
  for (int k = 1; k < 255; ++k) {
    // One cell with corner values -1 (below) / +1, iso 0: every vertex at an
    // edge midpoint. The grid is the cell itself, so LSN sees only this cell.
    Grid g = make_grid({2, 2, 2});
    for (int c = 0; c < 8; ++c)
      g.values[g.index(kCorner[c][0], kCorner[c][1], kCorner[c][2])] = ((k >> c) & 1) ? -1.0f : 1.0f;
    const Classes cls = classify(g, 0);
    NormalOptions o;
    o.method = Estimator::Lsn;
    o.lsn_face_rule = rule;
    const McCase& mc = table.cases[k];
    for (int e = 0; e < 12 && !risk[std::size_t(k)]; ++e) {
      if (!(mc.edge_mask & (1u << e))) continue;
      const auto o3 = edge_origin(e);
      const std::uint64_t key = vertex_key(g.index(o3[0], o3[1], o3[2]), edge_axis(e));
      const Vec3 lsn = estimate_normal(g, cls, 0, key, o);
      // MC normal at V in this cell, gradient direction (triangles face decreasing f).
      Vec3 mcn{};
      for (int t = 0; t < mc.ntri; ++t) {
        bool uses = false;
        for (int q = 0; q < 3; ++q) uses |= mc.tri[3 * t + q] == e;
        if (!uses) continue;
        Vec3 p[3];
        for (int q = 0; q < 3; ++q) {
          const int ee = mc.tri[3 * t + q];
          const auto oo = edge_origin(ee);
          p[q] = edge_vertex(g, g.index(oo[0], oo[1], oo[2]), edge_axis(ee), 0);
        }
        mcn += -1.0 * normalized(cross(p[1] - p[0], p[2] - p[0]));
      }
      if (norm(lsn) > 0 && norm(mcn) > 0 && angle_between(lsn, mcn) >= threshold - 1e-12) risk[std::size_t(k)] = true;
    }
  }
  return risk;
}

}  // namespace isostream::eval
