// surface.cpp: see surface.hpp.
#include "isostream/surface.hpp"

#include "isostream/extract_normals.hpp"

namespace isostream {

void flag_inferred_vertices(Mesh& mesh, const Grid& grid, const BitMask& inferred, const BitMask* also) {
  mesh.flags.clear();
  bool any = false;
  std::vector<std::uint8_t> flags(mesh.keys.size(), 0);
  for (std::size_t v = 0; v < mesh.keys.size(); ++v) {
    const std::size_t p0 = key_point(mesh.keys[v]);
    const std::size_t p1 = p0 + grid.stride(key_axis(mesh.keys[v]));
    if (inferred.get(p0) || inferred.get(p1) || (also && (also->get(p0) || also->get(p1)))) {
      flags[v] = kVertexInferred;
      any = true;
    }
  }
  if (any) mesh.flags = std::move(flags);
}

Mesh extract_surface(const Grid& data, float iso, const SurfaceOptions& o, SurfaceStats* stats) {
  SurfaceStats local;
  SurfaceStats& st = stats ? *stats : local;
  const bool fill = o.missing != MissingPolicy::Hole;
  BitMask estimated;
  Grid filled;
  if (fill) filled = fill_missing(data, o.estimate_radius, &estimated, o.threads, o.history);
  const Grid& g = fill ? filled : data;
  const Classes cls = classify(g, iso);
  Mesh mesh;
  ExtractNormalsBuffers buffers;
  extract_with_normals(g, cls, iso, o.normals, o.threads, mesh, buffers, &st.extract, &st.normals);
  if (o.unit_normals)
    for (Vec3f& n : mesh.normals) n = to_f(normalized(to_d(n)));
  if (fill) {
    flag_inferred_vertices(mesh, g, estimated);
    st.estimated = estimated.count();
  }
  st.missing = g.size() - g.valid.count();
  return mesh;
}

}  // namespace isostream
