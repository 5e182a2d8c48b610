// vec.hpp: the two small vector types used everywhere (double for geometry,
// float for storage and the wire). Plain aggregates, no hidden state.
#pragma once
#include <cmath>

namespace isostream {

struct Vec3 {
  double x = 0, y = 0, z = 0;
  double& operator[](int a) { return a == 0 ? x : (a == 1 ? y : z); }
  double operator[](int a) const { return a == 0 ? x : (a == 1 ? y : z); }
};

inline Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline Vec3 operator*(double s, Vec3 a) { return {s * a.x, s * a.y, s * a.z}; }
inline Vec3& operator+=(Vec3& a, Vec3 b) { a.x += b.x; a.y += b.y; a.z += b.z; return a; }
inline double dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline Vec3 cross(Vec3 a, Vec3 b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
inline double norm(Vec3 a) { return std::sqrt(dot(a, a)); }
inline Vec3 normalized(Vec3 a) {
  const double n = norm(a);
  return n > 0 ? (1.0 / n) * a : Vec3{};
}
// Angle between two directions in [0, pi]; atan2 form is exact near 0 and pi.
inline double angle_between(Vec3 a, Vec3 b) { return std::atan2(norm(cross(a, b)), dot(a, b)); }

struct Vec3f {
  float x = 0, y = 0, z = 0;
};
inline Vec3f to_f(Vec3 a) { return {float(a.x), float(a.y), float(a.z)}; }
inline Vec3 to_d(Vec3f a) { return {a.x, a.y, a.z}; }
// A direction as floats that cannot overflow: a non-finite vector becomes
// zero ("undefined"), one beyond float's range is scaled down first.
// Always inlined: it runs once per vertex, and GCC kept it out of line.
[[gnu::always_inline]] inline Vec3f direction_to_f(Vec3 a) {
  if (!std::isfinite(a.x) || !std::isfinite(a.y) || !std::isfinite(a.z)) return {};
  // Finite here, so plain comparisons give fmax's result (fmax is a library call per vertex).
  const double ax = std::fabs(a.x), ay = std::fabs(a.y), az = std::fabs(a.z);
  const double m = ax > ay ? (ax > az ? ax : az) : (ay > az ? ay : az);
  if (m > 1e30) a = (1e30 / m) * a;
  return to_f(a);
}

}  // namespace isostream
