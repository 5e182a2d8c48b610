// streaming.cpp: see streaming.hpp.
#include "isostream/eval/streaming.hpp"

#include <cmath>
#include <sstream>
#include <unordered_map>

#include "isostream/fields.hpp"
#include "isostream/sparse.hpp"
#include "isostream/surface.hpp"

namespace iso::eval {

double surface_area(const Mesh& m) {
  double a = 0;
  for (std::size_t t = 0; t + 2 < m.triangles.size(); t += 3) {
    const Vec3 p = to_d(m.positions[m.triangles[t]]), q = to_d(m.positions[m.triangles[t + 1]]),
               r = to_d(m.positions[m.triangles[t + 2]]);
    a += 0.5 * norm(cross(q - p, r - p));
  }
  return a;
}

void streaming_study(const Grid& complete, const StreamingCase& c, MissingPolicy policy, Estimator est,
                     Results& out) {
  std::ostringstream ps;
  ps << "iso=" << c.iso << ";p=" << c.p;
  const std::string param = ps.str();
  const std::string method = std::string(missing_policy_name(policy)) + "/" + std::string(estimator_name(est));

  // The complete data: its mesh and central differences at every crossing.
  const Classes full_cls = classify(complete, c.iso);
  const Mesh ref = extract(complete, full_cls, c.iso);
  NormalOptions cd;
  cd.method = Estimator::Central;
  std::unordered_map<std::uint64_t, std::size_t> ref_index;
  ref_index.reserve(ref.vertex_count());
  for (std::size_t i = 0; i < ref.vertex_count(); ++i) ref_index.emplace(ref.keys[i], i);

  // The streamed data: D2 dropouts, then the policy and the estimator.
  const Grid dropped = dropout_d2(complete, c.p, c.seed);
  SurfaceOptions so;
  so.missing = policy;
  so.normals.method = est;
  SurfaceStats st;
  const Mesh m = extract_surface(dropped, c.iso, so, &st);

  std::size_t common = 0, inferred = 0;
  double disp = 0;
  ErrorStats vs_cd, vs_cd_inferred, vs_exact, cd_exact;
  for (std::size_t i = 0; i < m.vertex_count(); ++i) {
    const Vec3 n = to_d(m.normals[i]);
    const bool flagged = m.flagged(i, kVertexInferred);
    inferred += flagged;
    if (c.field >= 0) {
      const Vec3 g = field_gradient(Field(c.field), to_d(m.positions[i]));
      if (norm(g) > 0) {
        if (norm(n) > 0) vs_exact.add(angle_between(n, g));
        else { ++vs_exact.vertices; ++vs_exact.undefined; }
      }
    }
    auto it = ref_index.find(m.keys[i]);
    if (it == ref_index.end()) continue;
    ++common;
    const int axis = key_axis(m.keys[i]);
    disp += std::abs(to_d(m.positions[i])[axis] - to_d(ref.positions[it->second])[axis]) / complete.spacing[axis];
    const Vec3 r = estimate_normal(complete, full_cls, c.iso, m.keys[i], cd);
    if (!(norm(r) > 0)) {
      ++vs_cd.excluded;
      continue;
    }
    if (!(norm(n) > 0)) {
      ++vs_cd.vertices;
      ++vs_cd.undefined;
      continue;
    }
    vs_cd.add(angle_between(n, r));
    if (flagged) vs_cd_inferred.add(angle_between(n, r));
  }
  if (c.field >= 0)
    for (std::size_t i = 0; i < ref.vertex_count(); ++i) {
      const Vec3 g = field_gradient(Field(c.field), to_d(ref.positions[i]));
      const Vec3 r = estimate_normal(complete, full_cls, c.iso, ref.keys[i], cd);
      if (norm(g) > 0 && norm(r) > 0) cd_exact.add(angle_between(r, g));
    }

  auto add = [&](const char* metric, double v) { out.add({"streaming", c.dataset, param, method, metric, v}); };
  const double ref_area = surface_area(ref);
  add("area_kept", ref_area > 0 ? surface_area(m) / ref_area : std::nan(""));
  add("crossings_kept", ref.vertex_count() ? double(common) / double(ref.vertex_count()) : std::nan(""));
  add("extra_crossings", ref.vertex_count() ? double(m.vertex_count() - common) / double(ref.vertex_count()) : 0);
  add("displacement_voxels", common ? disp / double(common) : std::nan(""));
  add("rms_vs_cd", vs_cd.rms());
  add("rms_vs_cd_inferred", vs_cd_inferred.rms());
  add("undefined", double(vs_cd.undefined + (c.field >= 0 ? vs_exact.undefined : 0)));
  add("vertices", double(m.vertex_count()));
  add("inferred_vertices", double(inferred));
  add("estimated_samples", double(st.estimated));
  add("missing_samples", double(st.missing));
  add("hole_cells", double(st.extract.hole_cells));
  if (c.field >= 0) {
    add("rms_vs_exact", vs_exact.rms());
    add("cd_complete_rms_vs_exact", cd_exact.rms());
  }
}

}  // namespace iso::eval
