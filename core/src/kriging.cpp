// kriging.cpp: the universal-kriging estimate of kriging.hpp.
#include "isostream/kriging.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <stdexcept>

namespace isostream {

namespace {

constexpr std::array<std::array<int, 3>, kKrigingTaps> make_taps() {
  std::array<std::array<int, 3>, kKrigingTaps> t{};
  int n = 0;
  for (int k = -1; k <= 1; ++k)
    for (int j = -1; j <= 1; ++j)
      for (int i = -1; i <= 1; ++i)
        if (i || j || k) t[std::size_t(n++)] = {i, j, k};
  for (int a = 0; a < 3; ++a)
    for (int s : {-2, 2}) {
      std::array<int, 3> o{0, 0, 0};
      o[std::size_t(a)] = s;
      t[std::size_t(n++)] = o;
    }
  return t;
}

constexpr auto kTaps = make_taps();
constexpr std::uint32_t kAllTaps = 0xFFFFFFFFu;
static_assert(kKrigingTaps == 32, "the present mask is one 32-bit word");

// Solves A x = b in place (b becomes x) by Gaussian elimination with partial
// pivoting; false when a pivot is negligible against the matrix's largest
// entry (the system is singular for the taps given).
bool solve_dense(double* A, int n, double* b) {
  double scale = 0;
  for (int i = 0; i < n * n; ++i) scale = std::max(scale, std::abs(A[i]));
  if (!(scale > 0)) return false;
  const double tiny = 1e-11 * scale;
  for (int c = 0; c < n; ++c) {
    int piv = c;
    for (int r = c + 1; r < n; ++r)
      if (std::abs(A[r * n + c]) > std::abs(A[piv * n + c])) piv = r;
    if (!(std::abs(A[piv * n + c]) > tiny)) return false;
    if (piv != c) {
      for (int k = 0; k < n; ++k) std::swap(A[c * n + k], A[piv * n + k]);
      std::swap(b[c], b[piv]);
    }
    const double inv = 1.0 / A[c * n + c];
    for (int r = c + 1; r < n; ++r) {
      const double f = A[r * n + c] * inv;
      if (f == 0) continue;
      for (int k = c; k < n; ++k) A[r * n + k] -= f * A[c * n + k];
      b[r] -= f * b[c];
    }
  }
  for (int c = n - 1; c >= 0; --c) {
    double s = b[c];
    for (int k = c + 1; k < n; ++k) s -= A[c * n + k] * b[k];
    b[c] = s / A[c * n + c];
  }
  return true;
}

// Solves A u = b in place (u holds b, becomes the solution) for A = P_MM, a
// principal block of the inverse's tap part. That block is negative
// semidefinite (P_SS = Z (Z^T G Z)^-1 Z^T, Z spanning the weights orthogonal to
// the drift, on which a conditionally negative definite variogram's G is
// negative definite), so -A has a Cholesky factor whenever A is regular; the
// factor is cheaper than pivoting elimination for the few absent taps of a
// typical estimate. False when a pivot is negligible against -A's largest
// diagonal entry (A singular: the caller solves the reduced system instead).
bool solve_negative_definite(double* A, int m, double* u) {
  double scale = 0;
  for (int i = 0; i < m; ++i) scale = std::max(scale, -A[i * m + i]);
  if (!(scale > 0)) return false;
  const double tiny = 1e-11 * scale;
  // L (lower, in A) with L L^T = -A.
  for (int j = 0; j < m; ++j) {
    double d = -A[j * m + j];
    for (int k = 0; k < j; ++k) d -= A[j * m + k] * A[j * m + k];
    if (!(d > tiny)) return false;
    const double l = std::sqrt(d);
    A[j * m + j] = l;
    for (int i = j + 1; i < m; ++i) {
      double e = -A[i * m + j];
      for (int k = 0; k < j; ++k) e -= A[i * m + k] * A[j * m + k];
      A[i * m + j] = e / l;
    }
  }
  // -A u = -b: L y = -b, then L^T u = y.
  for (int i = 0; i < m; ++i) {
    double y = -u[i];
    for (int k = 0; k < i; ++k) y -= A[i * m + k] * u[k];
    u[i] = y / A[i * m + i];
  }
  for (int i = m - 1; i >= 0; --i) {
    double x = u[i];
    for (int k = i + 1; k < m; ++k) x -= A[k * m + i] * u[k];
    u[i] = x / A[i * m + i];
  }
  return true;
}

// Which drift axes the present taps determine: an axis joins when the taps'
// offsets, on the axes chosen so far plus it, still span as many dimensions
// (exact integer arithmetic on n * sum(t t^T) - sum(t) sum(t)^T).
int drift_axes(std::uint32_t present, std::array<int, 3>& axes) {
  long long n = 0, s[3] = {0, 0, 0}, ss[3][3] = {{0}};
  for (int q = 0; q < kKrigingTaps; ++q) {
    if (!((present >> q) & 1u)) continue;
    ++n;
    for (int a = 0; a < 3; ++a) {
      s[a] += kTaps[std::size_t(q)][std::size_t(a)];
      for (int b = 0; b < 3; ++b) ss[a][b] += kTaps[std::size_t(q)][std::size_t(a)] * kTaps[std::size_t(q)][std::size_t(b)];
    }
  }
  long long C[3][3];
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) C[a][b] = n * ss[a][b] - s[a] * s[b];
  int d = 0;
  for (int a = 0; a < 3; ++a) {
    axes[std::size_t(d)] = a;
    const int k = d + 1;
    const int a0 = axes[0], a1 = axes[1];
    long long det;
    if (k == 1) det = C[a0][a0];
    else if (k == 2) det = C[a0][a0] * C[a1][a1] - C[a0][a1] * C[a1][a0];
    else
      det = C[0][0] * (C[1][1] * C[2][2] - C[1][2] * C[2][1]) - C[0][1] * (C[1][0] * C[2][2] - C[1][2] * C[2][0]) +
            C[0][2] * (C[1][0] * C[2][1] - C[1][1] * C[2][0]);
    if (det > 0) d = k;
  }
  return d;
}

// gamma(h) = |h|^1.9, h the physical offset between taps a and b.
double variogram(const std::array<int, 3>& a, const std::array<int, 3>& b, const std::array<double, 3>& spacing) {
  double h2 = 0;
  for (int k = 0; k < 3; ++k) {
    const double d = double(a[std::size_t(k)] - b[std::size_t(k)]) * spacing[std::size_t(k)];
    h2 += d * d;
  }
  return h2 > 0 ? std::pow(h2, 0.5 * kVariogramExponent) : 0.0;
}

}  // namespace

const std::array<std::array<int, 3>, kKrigingTaps>& kriging_taps() { return kTaps; }

KrigingModel::KrigingModel(const std::array<double, 3>& spacing) : spacing_(spacing) {
  const std::array<int, 3> origin{0, 0, 0};
  // The variogram's scale does not change the weights, only the axes' ratio
  // does; a spacing that is not a positive number counts as 1.
  for (double& s : spacing_)
    if (!(s > 0) || !std::isfinite(s)) s = 1;
  // Axes more than 1000 times closer than the widest would make taps all but
  // coincide (a near-singular system); beyond that ratio they count as 1000.
  const double m = std::max({spacing_[0], spacing_[1], spacing_[2]});
  for (double& s : spacing_) s = std::max(s / m, 1e-3);
  for (int dz = -4; dz <= 4; ++dz)
    for (int dy = -4; dy <= 4; ++dy)
      for (int dx = -4; dx <= 4; ++dx) gamma_[lag_index(dx, dy, dz)] = variogram({dx, dy, dz}, origin, spacing_);
  // K and its inverse, column by column (K e_j solved for every j).
  std::vector<double> K(std::size_t(kN) * kN, 0.0);
  for (int i = 0; i < kKrigingTaps; ++i) {
    for (int j = 0; j < kKrigingTaps; ++j) K[std::size_t(i * kN + j)] = gamma(kTaps[std::size_t(i)], kTaps[std::size_t(j)]);
    for (int k = 0; k < 4; ++k) {
      const double f = k == 0 ? 1.0 : double(kTaps[std::size_t(i)][std::size_t(k - 1)]);
      K[std::size_t(i * kN + kKrigingTaps + k)] = f;
      K[std::size_t((kKrigingTaps + k) * kN + i)] = f;
    }
  }
  inverse_.assign(std::size_t(kN) * kN, 0.0);
  for (int j = 0; j < kN; ++j) {
    std::vector<double> A = K;
    std::array<double, kN> e{};
    e[std::size_t(j)] = 1;
    if (!solve_dense(A.data(), kN, e.data())) throw std::logic_error("kriging: the full tap system is singular");
    for (int i = 0; i < kN; ++i) inverse_[std::size_t(i * kN + j)] = e[std::size_t(i)];
  }
  // K is symmetric, so is its inverse; the solves above leave it so only to
  // rounding. Exactly symmetric, a row of P is its column, which estimate()
  // reads contiguously.
  for (int i = 0; i < kN; ++i)
    for (int j = i + 1; j < kN; ++j) {
      const double a = 0.5 * (inverse_[std::size_t(i * kN + j)] + inverse_[std::size_t(j * kN + i)]);
      inverse_[std::size_t(i * kN + j)] = inverse_[std::size_t(j * kN + i)] = a;
    }
  std::array<double, kN> b{};
  for (int i = 0; i < kKrigingTaps; ++i) b[std::size_t(i)] = gamma(kTaps[std::size_t(i)], origin);
  b[kKrigingTaps] = 1;  // the drift at the point: (1, 0, 0, 0)
  for (int i = 0; i < kN; ++i) {
    double s = 0;
    for (int k = 0; k < kN; ++k) s += inverse_[std::size_t(i * kN + k)] * b[std::size_t(k)];
    full_solution_[std::size_t(i)] = s;
  }
  constexpr int kFewMasks = 1 + kKrigingTaps + kKrigingTaps * (kKrigingTaps - 1) / 2;
  few_absent_weights_.assign(std::size_t(kFewMasks) * kKrigingTaps, 0.0);
  auto keep = [&](std::uint32_t absent) {
    std::array<double, kKrigingTaps> w{};
    if (!weights(~absent & kAllTaps, w)) throw std::logic_error("kriging: a mask with two taps absent is singular");
    std::copy(w.begin(), w.end(), few_absent_weights_.begin() + std::ptrdiff_t(few_absent_index(absent)) * kKrigingTaps);
  };
  keep(0);
  for (int i = 0; i < kKrigingTaps; ++i) {
    keep(1u << i);
    for (int j = i + 1; j < kKrigingTaps; ++j) keep((1u << i) | (1u << j));
  }
}

int KrigingModel::few_absent_index(std::uint32_t absent) {
  const int m = std::popcount(absent);
  if (m == 0) return 0;
  const int i = std::countr_zero(absent);
  if (m == 1) return 1 + i;
  if (m > 2) return -1;
  // Pairs i < j in order: (0,1) (0,2) ... (0,31) (1,2) ...
  const int j = std::countr_zero(absent & (absent - 1));
  return 1 + kKrigingTaps + i * (2 * kKrigingTaps - i - 1) / 2 + (j - i - 1);
}

bool KrigingModel::solve_reduced(std::uint32_t present, std::array<double, kKrigingTaps>& w) const {
  int S[kKrigingTaps], ns = 0;
  for (int q = 0; q < kKrigingTaps; ++q)
    if ((present >> q) & 1u) S[ns++] = q;
  std::array<int, 3> axes{};
  const int d = 1 + drift_axes(present, axes);
  const int n = ns + d;
  double A[kN * kN], b[kN];
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) {
      double v = 0;
      if (i < ns && j < ns) v = gamma(kTaps[std::size_t(S[i])], kTaps[std::size_t(S[j])]);
      else if (i < ns || j < ns) {
        const int t = i < ns ? S[i] : S[j], k = (i < ns ? j : i) - ns;
        v = k == 0 ? 1.0 : double(kTaps[std::size_t(t)][std::size_t(axes[std::size_t(k - 1)])]);
      }
      A[i * n + j] = v;
    }
    b[i] = i < ns ? gamma(kTaps[std::size_t(S[i])], {0, 0, 0}) : (i == ns ? 1.0 : 0.0);
  }
  if (!solve_dense(A, n, b)) return false;
  w.fill(0);
  for (int i = 0; i < ns; ++i) w[std::size_t(S[i])] = b[i];
  return true;
}

bool KrigingModel::weights(std::uint32_t present, std::array<double, kKrigingTaps>& w) const {
  if (present == 0) return false;
  const std::uint32_t absent = ~present & kAllTaps;
  const int m = std::popcount(absent);
  // The Schur path needs the reduced system regular with the full drift,
  // which holds whenever 13 or more taps are present: no plane holds more
  // than 12 of them (the plane x = 0 holds 8 of the block and 4 axis taps).
  if (m <= 16) {
    int M[16];
    int k = 0;
    for (int q = 0; q < kKrigingTaps; ++q)
      if ((absent >> q) & 1u) M[k++] = q;
    double A[16 * 16], u[16];
    for (int i = 0; i < m; ++i) {
      for (int j = 0; j < m; ++j) A[i * m + j] = inverse_[std::size_t(M[i] * kN + M[j])];
      u[i] = full_solution_[std::size_t(M[i])];
    }
    if (m == 0 || solve_negative_definite(A, m, u)) {
      for (int q = 0; q < kKrigingTaps; ++q) {
        if (!((present >> q) & 1u)) {
          w[std::size_t(q)] = 0;
          continue;
        }
        double s = full_solution_[std::size_t(q)];
        for (int i = 0; i < m; ++i) s -= inverse_[std::size_t(q * kN + M[i])] * u[i];
        w[std::size_t(q)] = s;
      }
      return true;
    }
  }
  return solve_reduced(present, w);
}

bool KrigingModel::estimate(std::uint32_t present, const double* values, double& out) const {
  if (present == 0) return false;
  // The taps' values with the absent ones zeroed, and the range guard.
  // Four lanes each, as in dot() below: one chain of 32 dependent min/max
  // steps cost more than the dot products.
  alignas(32) double v[kKrigingTaps];
  double lo4[4] = {INFINITY, INFINITY, INFINITY, INFINITY}, hi4[4] = {-INFINITY, -INFINITY, -INFINITY, -INFINITY};
  for (int q = 0; q < kKrigingTaps; q += 4)
    for (int l = 0; l < 4; ++l) {
      const bool has = (present >> (q + l)) & 1u;
      v[q + l] = has ? values[q + l] : 0.0;
      lo4[l] = std::min(lo4[l], has ? values[q + l] : INFINITY);
      hi4[l] = std::max(hi4[l], has ? values[q + l] : -INFINITY);
    }
  const double lo = std::min(std::min(lo4[0], lo4[1]), std::min(lo4[2], lo4[3]));
  const double hi = std::max(std::max(hi4[0], hi4[1]), std::max(hi4[2], hi4[3]));
  // Four running sums: independent chains (and SIMD lanes) instead of one
  // chain of 32 dependent additions.
  auto dot = [&v](const double* row) {
    double a[4] = {0, 0, 0, 0};
    for (int q = 0; q < kKrigingTaps; q += 4)
      for (int l = 0; l < 4; ++l) a[l] += row[q + l] * v[q + l];
    return (a[0] + a[1]) + (a[2] + a[3]);
  };
  // The weights of weights() applied without forming them: with u the
  // m x m solve of the Schur path, sum_S w_q v_q = x . v - sum_i u_i (P_{M_i} . v)
  // (v is 0 off S, and P is symmetric): 32-wide dot products, no per-tap
  // branch. With at most two taps absent, the kept weights need one.
  double s = 0;
  bool done = false;
  const std::uint32_t absent = ~present & kAllTaps;
  const int m = std::popcount(absent);
  if (const int few = few_absent_index(absent); few >= 0) {
    s = dot(&few_absent_weights_[std::size_t(few) * kKrigingTaps]);
    done = true;
  } else if (m <= 16) {
    int M[16];
    int k = 0;
    for (std::uint32_t bits = absent; bits; bits &= bits - 1) M[k++] = std::countr_zero(bits);
    double A[16 * 16], u[16];
    for (int i = 0; i < m; ++i) {
      for (int j = 0; j < m; ++j) A[i * m + j] = inverse_[std::size_t(M[i] * kN + M[j])];
      u[i] = full_solution_[std::size_t(M[i])];
    }
    if (m == 0 || solve_negative_definite(A, m, u)) {
      s = dot(full_solution_.data());
      for (int i = 0; i < m; ++i) s -= u[i] * dot(&inverse_[std::size_t(M[i] * kN)]);
      done = true;
    }
  }
  if (!done) {
    std::array<double, kKrigingTaps> w;
    if (!solve_reduced(present, w)) return false;
    s = 0;
    for (int q = 0; q < kKrigingTaps; ++q) s += w[std::size_t(q)] * v[q];
  }
  const double span = hi - lo;
  out = std::clamp(s, lo - span, hi + span);
  return true;
}

}  // namespace isostream
