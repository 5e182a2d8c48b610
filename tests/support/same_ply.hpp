// same_ply.hpp: do two PLY files hold the same surface? For the tests that
// compare a live subscriber's mesh with an offline extraction.
#pragma once
#include <gtest/gtest.h>

#include <array>
#include <map>
#include <set>
#include <string>

#include "isostream/io/mesh_io.hpp"
#include "isostream/vec.hpp"

namespace isostream::test {

// Same surface from two PLY files: identical triangle sets (as position
// triples) and the same normal at every position, up to rounding.
inline ::testing::AssertionResult same_ply(const std::string& a_path, const std::string& b_path) {
  const Mesh a = read_ply(a_path), b = read_ply(b_path);
  if (a.triangle_count() == 0) return ::testing::AssertionFailure() << a_path << " is empty";
  using P = std::array<float, 3>;
  auto pos = [](const Mesh& m, std::uint32_t i) { return P{m.positions[i].x, m.positions[i].y, m.positions[i].z}; };
  auto tris = [&](const Mesh& m) {
    std::multiset<std::array<P, 3>> s;
    for (std::size_t t = 0; t < m.triangle_count(); ++t)
      s.insert({pos(m, m.triangles[3 * t]), pos(m, m.triangles[3 * t + 1]), pos(m, m.triangles[3 * t + 2])});
    return s;
  };
  if (a.triangle_count() != b.triangle_count())
    return ::testing::AssertionFailure() << "triangles " << a.triangle_count() << " vs " << b.triangle_count();
  if (tris(a) != tris(b)) return ::testing::AssertionFailure() << "triangle sets differ";
  std::map<P, Vec3> na;
  for (std::size_t i = 0; i < a.vertex_count(); ++i) na[pos(a, std::uint32_t(i))] = to_d(a.normals[i]);
  for (std::size_t i = 0; i < b.vertex_count(); ++i) {
    const Vec3 n = na[pos(b, std::uint32_t(i))], m = to_d(b.normals[i]);
    if ((norm(n) == 0) != (norm(m) == 0) || (norm(n) > 0 && angle_between(n, m) > 1e-5))
      return ::testing::AssertionFailure() << "normal differs at vertex " << i;
  }
  return ::testing::AssertionSuccess();
}

}  // namespace isostream::test
