// mesh_compare.hpp: "same surface" as the tests mean it: the same vertex
// keys at the same positions, the same triangles (as key triples), and
// normals equal up to rounding.
#pragma once
#include <gtest/gtest.h>

#include <array>
#include <map>
#include <set>

#include "isostream/mesh.hpp"

namespace isostream::test {

inline ::testing::AssertionResult same_surface(const Mesh& a, const Mesh& b, double normal_tol = 1e-5) {
  if (a.vertex_count() != b.vertex_count())
    return ::testing::AssertionFailure() << "vertex counts " << a.vertex_count() << " vs " << b.vertex_count();
  if (a.triangle_count() != b.triangle_count())
    return ::testing::AssertionFailure() << "triangle counts " << a.triangle_count() << " vs " << b.triangle_count();
  std::map<std::uint64_t, std::size_t> index;
  for (std::size_t i = 0; i < b.vertex_count(); ++i) index[b.keys[i]] = i;
  for (std::size_t i = 0; i < a.vertex_count(); ++i) {
    auto it = index.find(a.keys[i]);
    if (it == index.end()) return ::testing::AssertionFailure() << "vertex key " << a.keys[i] << " missing";
    const Vec3f p = a.positions[i], q = b.positions[it->second];
    if (p.x != q.x || p.y != q.y || p.z != q.z) return ::testing::AssertionFailure() << "position differs at key " << a.keys[i];
    const Vec3 n = to_d(a.normals[i]), m = to_d(b.normals[it->second]);
    const bool zn = norm(n) == 0, zm = norm(m) == 0;
    if (zn != zm || (!zn && angle_between(n, m) > normal_tol))
      return ::testing::AssertionFailure() << "normal differs at key " << a.keys[i];
  }
  auto tris = [](const Mesh& m) {
    std::multiset<std::array<std::uint64_t, 3>> s;
    for (std::size_t t = 0; t < m.triangle_count(); ++t)
      s.insert({m.keys[m.triangles[3 * t]], m.keys[m.triangles[3 * t + 1]], m.keys[m.triangles[3 * t + 2]]});
    return s;
  };
  if (tris(a) != tris(b)) return ::testing::AssertionFailure() << "triangle sets differ";
  return ::testing::AssertionSuccess();
}

}  // namespace isostream::test
