// fields.cpp: formulas of ALGORITHMS.md §9 (Marschner-Lobb and Genus_3 are published;
// Peaks, Six Peaks and Flower are our substitutes, ALGORITHMS.md §9).
#include "isostream/fields.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace isostream {
namespace {

// Forward-mode dual number with a 3-component derivative.
struct Dual {
  double v = 0;
  Vec3 d{};
};
Dual operator+(Dual a, Dual b) { return {a.v + b.v, a.d + b.d}; }
Dual operator-(Dual a, Dual b) { return {a.v - b.v, a.d - b.d}; }
Dual operator-(Dual a) { return {-a.v, -1.0 * a.d}; }
Dual operator*(Dual a, Dual b) { return {a.v * b.v, b.v * a.d + a.v * b.d}; }
Dual operator/(Dual a, Dual b) { return {a.v / b.v, (1.0 / (b.v * b.v)) * (b.v * a.d - a.v * b.d)}; }
Dual operator+(Dual a, double b) { return {a.v + b, a.d}; }
Dual operator+(double b, Dual a) { return {a.v + b, a.d}; }
Dual operator-(Dual a, double b) { return {a.v - b, a.d}; }
Dual operator-(double b, Dual a) { return {b - a.v, -1.0 * a.d}; }
Dual operator*(double b, Dual a) { return {b * a.v, b * a.d}; }
Dual operator/(Dual a, double b) { return {a.v / b, (1.0 / b) * a.d}; }
Dual sin(Dual a) { return {std::sin(a.v), std::cos(a.v) * a.d}; }
Dual cos(Dual a) { return {std::cos(a.v), -std::sin(a.v) * a.d}; }
Dual exp(Dual a) { const double e = std::exp(a.v); return {e, e * a.d}; }
// sqrt with derivative 0 at 0: used only where the outer function is even
// in the root (Marschner-Lobb's radius) or the point is excluded (Flower).
Dual sqrt(Dual a) {
  const double s = std::sqrt(a.v);
  return {s, s > 0 ? (0.5 / s) * a.d : Vec3{}};
}
using std::cos;
using std::exp;
using std::sin;
using std::sqrt;

template <class T> T sq(T x) { return x * x; }

constexpr double kPi = 3.14159265358979323846;

template <class T> T marschner_lobb(T x, T y, T z) {
  const double fM = 6, aML = 0.25;
  const T r = sqrt(x * x + y * y);
  const T rho_r = cos(2 * kPi * fM * cos(kPi * r / 2));
  const T rho = (1 - sin(kPi * z / 2) + aML * (1 + rho_r)) / (2 * (1 + aML));
  return rho - 0.5;
}

template <class T> T genus3(T x, T y, T z) {
  const double rx = 6, ry = 3.5, rz = 4, x0 = 3.9, r = 1.2;
  const T f1 = 1 - sq(x / rx) - sq(y / ry);
  const T f2 = sq(x - x0) + y * y - r * r;
  const T f3 = x * x + y * y - r * r;
  const T f4 = sq(x + x0) + y * y - r * r;
  return std::pow(rz, 4) * (z * z) - f1 * f2 * f3 * f4;
}

template <class T> T peaks(T x, T y, T z) {
  const T A = exp(-(x * x) - sq(y + 1));
  const T B = exp(-(x * x) - y * y);
  const T C = exp(-sq(x + 1) - y * y);
  const T P = 3 * sq(1 - x) * A - 10 * (x / 5 - x * x * x - y * y * y * y * y) * B - C / 3;
  return z - P / 3;
}

template <class T> T six_peaks(T x, T y, T z) {
  const double d = 0.5, s2 = 0.4 * 0.4, tau = 0.6;
  T sum = 0 * x;
  for (int k = 0; k < 3; ++k)
    for (int s = -1; s <= 1; s += 2) {
      const double cx = k == 0 ? s * d : 0, cy = k == 1 ? s * d : 0, cz = k == 2 ? s * d : 0;
      sum = sum + exp(-(sq(x - cx) + sq(y - cy) + sq(z - cz)) / s2);
    }
  return sum - tau;
}

template <class T> T flower(T x, T y, T z) {
  const double r0 = 0.6, a = 0.25;
  const T rho = sqrt(x * x + y * y + z * z);
  if constexpr (std::is_same_v<T, double>) {
    if (rho == 0) return -r0;
  } else {
    if (rho.v == 0) return T{-r0, {}};
  }
  const T q = x * x * x * x * x - 10 * x * x * x * y * y + 5 * x * y * y * y * y;
  const T rho5 = rho * rho * rho * rho * rho;
  return rho - r0 - a * q / rho5;
}

template <class T> T sphere(T x, T y, T z) { return sqrt(x * x + y * y + z * z) - 0.7; }

template <class T> T eval(Field f, T x, T y, T z) {
  switch (f) {
    case Field::MarschnerLobb: return marschner_lobb(x, y, z);
    case Field::Genus3: return genus3(x, y, z);
    case Field::Peaks: return peaks(x, y, z);
    case Field::SixPeaks: return six_peaks(x, y, z);
    case Field::Flower: return flower(x, y, z);
    case Field::Sphere: return sphere(x, y, z);
  }
  return x;
}

}  // namespace

const std::vector<FieldInfo>& fields() {
  static const std::vector<FieldInfo> all = {
      {Field::MarschnerLobb, "marschner-lobb", {-1, -1, -1}, {1, 1, 1},
       "Marschner & Lobb 1994, f_M = 6, alpha = 0.25, minus 0.5"},
      {Field::Genus3, "genus3", {-6.5, -4, -2.5}, {6.5, 4, 2.5}, "Hartmann's genus-3 polynomial"},
      {Field::Peaks, "peaks", {-3, -3, -3}, {3, 3, 3}, "substitute: z - peaks(x, y)/3"},
      {Field::SixPeaks, "six-peaks", {-1, -1, -1}, {1, 1, 1}, "substitute: six Gaussian lobes"},
      {Field::Flower, "flower", {-1, -1, -1}, {1, 1, 1}, "substitute: 5-petal star surface"},
      {Field::Sphere, "sphere", {-1, -1, -1}, {1, 1, 1}, "distance to the origin minus 0.7"},
  };
  return all;
}

std::optional<Field> parse_field(std::string_view name) {
  for (const auto& f : fields())
    if (f.name == name) return f.id;
  return std::nullopt;
}

const FieldInfo& field_info(Field f) {
  for (const auto& i : fields())
    if (i.id == f) return i;
  throw std::invalid_argument("unknown field");
}

double field_value(Field f, Vec3 p) { return eval<double>(f, p.x, p.y, p.z); }

Vec3 field_gradient(Field f, Vec3 p) {
  const Dual x{p.x, {1, 0, 0}}, y{p.y, {0, 1, 0}}, z{p.z, {0, 0, 1}};
  return eval<Dual>(f, x, y, z).d;
}

Grid field_geometry(Field f, int n) {
  if (n < 2) throw std::invalid_argument("sample_field: n must be at least 2");
  const FieldInfo& info = field_info(f);
  double longest = 0;
  for (int a = 0; a < 3; ++a) longest = std::max(longest, info.hi[a] - info.lo[a]);
  const double h = longest / (n - 1);
  Index3 dims;
  std::array<double, 3> origin;
  for (int a = 0; a < 3; ++a) {
    const double ext = info.hi[a] - info.lo[a];
    dims[a] = int(std::floor(ext / h + 1e-9)) + 1;
    origin[a] = 0.5 * (info.lo[a] + info.hi[a]) - 0.5 * (dims[a] - 1) * h;
  }
  return make_grid(dims, {h, h, h}, origin);
}

Grid sample_field(Field f, int n) {
  Grid g = field_geometry(f, n);
  const Index3 dims = g.dims;
  for (int k = 0; k < dims[2]; ++k)
    for (int j = 0; j < dims[1]; ++j)
      for (int i = 0; i < dims[0]; ++i)
        g.values[g.index(i, j, k)] = float(field_value(f, g.position(i, j, k)));
  return g;
}

float quantize_u8(Grid& g, float iso) {
  float lo = std::numeric_limits<float>::max(), hi = std::numeric_limits<float>::lowest();
  for (float v : g.values) { lo = std::min(lo, v); hi = std::max(hi, v); }
  const double range = double(hi) - double(lo);
  auto q = [&](double v) {
    return range > 0 ? std::round(255.0 * std::clamp((v - lo) / range, 0.0, 1.0)) : 0.0;
  };
  for (float& v : g.values) v = float(q(v));
  return float(q(iso));
}

}  // namespace isostream
