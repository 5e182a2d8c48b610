// mesh.cpp: merging mesh fragments by vertex key, degenerate-triangle count.
#include "isostream/mesh.hpp"

#include <unordered_map>

namespace isostream {

void append_merged(Mesh& into, const Mesh& part) {
  std::unordered_map<std::uint64_t, std::uint32_t> index;
  index.reserve(into.keys.size() + part.keys.size());
  for (std::size_t i = 0; i < into.keys.size(); ++i) index.emplace(into.keys[i], std::uint32_t(i));
  std::vector<std::uint32_t> remap(part.keys.size());
  const bool with_normals = part.normals.size() == part.keys.size();
  const bool with_flags = !part.flags.empty() || !into.flags.empty();
  if (with_flags) into.flags.resize(into.keys.size(), 0);
  for (std::size_t i = 0; i < part.keys.size(); ++i) {
    auto [it, fresh] = index.emplace(part.keys[i], std::uint32_t(into.keys.size()));
    if (fresh) {
      into.keys.push_back(part.keys[i]);
      into.positions.push_back(part.positions[i]);
      if (with_normals) into.normals.push_back(part.normals[i]);
      if (with_flags) into.flags.push_back(i < part.flags.size() ? part.flags[i] : 0);
    }
    remap[i] = it->second;
  }
  for (std::uint32_t v : part.triangles) into.triangles.push_back(remap[v]);
}

std::size_t count_degenerate(const Mesh& mesh, double h) {
  const double eps = 1e-12 * h * h;
  std::size_t n = 0;
  for (std::size_t t = 0; t + 2 < mesh.triangles.size(); t += 3) {
    const Vec3 a = to_d(mesh.positions[mesh.triangles[t]]);
    const Vec3 b = to_d(mesh.positions[mesh.triangles[t + 1]]);
    const Vec3 c = to_d(mesh.positions[mesh.triangles[t + 2]]);
    if (norm(cross(b - a, c - a)) <= eps) ++n;
  }
  return n;
}

}  // namespace isostream
