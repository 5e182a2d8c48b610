// prediction_floor.cpp: see prediction_floor.hpp.
#include "isostream/eval/prediction_floor.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace isostream::eval {

namespace {

std::vector<std::array<int, 3>> predictor_taps() {
  std::vector<std::array<int, 3>> t;
  for (int k = -1; k <= 1; ++k)
    for (int j = -1; j <= 1; ++j)
      for (int i = -1; i <= 1; ++i)
        if (i || j || k) t.push_back({i, j, k});
  for (int a = 0; a < 3; ++a)
    for (int s : {-2, 2}) {
      std::array<int, 3> o{0, 0, 0};
      o[std::size_t(a)] = s;
      t.push_back(o);
    }
  return t;
}

// Reads the taps around (x, y, z) into `phi` (then 1 for the constant);
// false when one is outside the grid or not valid.
bool gather(const Grid& g, const std::vector<std::array<int, 3>>& taps, int x, int y, int z, std::vector<double>& phi) {
  for (std::size_t q = 0; q < taps.size(); ++q) {
    const int i = x + taps[q][0], j = y + taps[q][1], k = z + taps[q][2];
    if (i < 0 || j < 0 || k < 0 || i >= g.dims[0] || j >= g.dims[1] || k >= g.dims[2]) return false;
    const std::size_t p = g.index(i, j, k);
    if (!g.valid.get(p) || !std::isfinite(g.values[p])) return false;
    phi[q] = g.values[p];
  }
  phi[taps.size()] = 1;
  return true;
}

// Solves the symmetric positive (semi)definite system A w = b in place
// (Gaussian elimination with partial pivoting); a singular column gets 0.
std::vector<double> solve(std::vector<double> A, std::vector<double> b) {
  const std::size_t n = b.size();
  for (std::size_t c = 0; c < n; ++c) {
    std::size_t piv = c;
    for (std::size_t r = c + 1; r < n; ++r)
      if (std::abs(A[r * n + c]) > std::abs(A[piv * n + c])) piv = r;
    if (piv != c) {
      for (std::size_t k = 0; k < n; ++k) std::swap(A[c * n + k], A[piv * n + k]);
      std::swap(b[c], b[piv]);
    }
    if (A[c * n + c] == 0) continue;
    for (std::size_t r = c + 1; r < n; ++r) {
      const double f = A[r * n + c] / A[c * n + c];
      for (std::size_t k = c; k < n; ++k) A[r * n + k] -= f * A[c * n + k];
      b[r] -= f * b[c];
    }
  }
  std::vector<double> w(n, 0);
  for (std::size_t c = n; c-- > 0;) {
    if (A[c * n + c] == 0) continue;
    double s = b[c];
    for (std::size_t k = c + 1; k < n; ++k) s -= A[c * n + k] * w[k];
    w[c] = s / A[c * n + c];
  }
  return w;
}

}  // namespace

namespace {

// The normal equations (A w = b, A = sum phi phi^T, b = sum phi f, phi the
// taps then 1) over the `eligible` interior points `use` accepts: a regular
// subset of at most about max_samples of them.
struct Moments {
  std::vector<double> A, b;
  std::size_t samples = 0;
};

template <class Use>
Moments moments(const Grid& complete, const std::vector<std::array<int, 3>>& taps, std::size_t max_samples,
                std::size_t eligible, Use use) {
  const std::size_t n = taps.size() + 1;
  Moments m{std::vector<double>(n * n, 0), std::vector<double>(n, 0), 0};
  std::vector<double> phi(n);
  const std::size_t stride = std::max<std::size_t>(1, eligible / std::max<std::size_t>(1, max_samples));
  // A regular subset: every stride-th interior point in scan order (a stride
  // that is a multiple of a row length would sample one column, so nudge it).
  std::size_t step = stride;
  if (complete.dims[0] > 4 && step > 1 && step % std::size_t(complete.dims[0] - 4) == 0) ++step;
  std::size_t counter = 0;
  for (int z = 2; z + 2 < complete.dims[2]; ++z)
    for (int y = 2; y + 2 < complete.dims[1]; ++y)
      for (int x = 2; x + 2 < complete.dims[0]; ++x) {
        if (!use(x, y, z) || counter++ % step) continue;
        const std::size_t p = complete.index(x, y, z);
        if (!complete.valid.get(p) || !std::isfinite(complete.values[p])) continue;
        if (!gather(complete, taps, x, y, z, phi)) continue;
        const double f = complete.values[p];
        for (std::size_t r = 0; r < n; ++r) {
          m.b[r] += phi[r] * f;
          for (std::size_t c = 0; c < n; ++c) m.A[r * n + c] += phi[r] * phi[c];
        }
        ++m.samples;
      }
  return m;
}

// Solves A w = b with a tiny ridge, which keeps a constant region (all taps
// equal) solvable.
std::vector<double> ridge_solve(std::vector<double> A, std::vector<double> b) {
  const std::size_t n = b.size();
  double trace = 0;
  for (std::size_t r = 0; r < n; ++r) trace += A[r * n + r];
  for (std::size_t r = 0; r < n; ++r) A[r * n + r] += 1e-12 * trace / double(n);
  return solve(std::move(A), std::move(b));
}

std::size_t interior_points(const Grid& g) {
  return std::size_t(std::max(0, g.dims[0] - 4)) * std::max(0, g.dims[1] - 4) * std::max(0, g.dims[2] - 4);
}

// The least-squares fit over the points moments() reads. Leaves the weights
// empty when fewer points than unknowns have all their taps.
template <class Use>
LinearPredictor fit(const Grid& complete, std::size_t max_samples, std::size_t eligible, Use use) {
  LinearPredictor lp;
  lp.taps = predictor_taps();
  Moments m = moments(complete, lp.taps, max_samples, eligible, use);
  lp.samples = m.samples;
  if (lp.samples < lp.taps.size() + 1) return lp;
  lp.weights = ridge_solve(std::move(m.A), std::move(m.b));
  return lp;
}

}  // namespace

LinearPredictor fit_linear_predictor(const Grid& complete, std::size_t max_samples) {
  LinearPredictor lp = fit(complete, max_samples, interior_points(complete), [](int, int, int) { return true; });
  if (lp.weights.empty()) throw std::runtime_error("fit_linear_predictor: the volume has too few interior samples");
  return lp;
}

LinearPredictor fit_surface_predictor(const Grid& complete, const BitMask& surface, std::size_t max_samples) {
  auto use = [&](int x, int y, int z) { return surface.get(complete.index(x, y, z)); };
  std::size_t eligible = 0;
  for (int z = 2; z + 2 < complete.dims[2]; ++z)
    for (int y = 2; y + 2 < complete.dims[1]; ++y)
      for (int x = 2; x + 2 < complete.dims[0]; ++x) eligible += use(x, y, z);
  return fit(complete, max_samples, eligible, use);
}

namespace {

template <class Use>
Grid apply(const LinearPredictor& lp, const Grid& complete, const Grid& dropped, const Grid& fallback, Use use) {
  Grid out = fallback;
  std::vector<double> phi(lp.taps.size() + 1);
  for (int z = 0; z < dropped.dims[2]; ++z)
    for (int y = 0; y < dropped.dims[1]; ++y)
      for (int x = 0; x < dropped.dims[0]; ++x) {
        const std::size_t p = dropped.index(x, y, z);
        if (dropped.valid.get(p) || !use(x, y, z) || !gather(complete, lp.taps, x, y, z, phi)) continue;
        double v = 0;
        for (std::size_t q = 0; q < phi.size(); ++q) v += lp.weights[q] * phi[q];
        out.values[p] = float(v);
        out.valid.set(p, true);
      }
  return out;
}

}  // namespace

Grid apply_linear_predictor(const LinearPredictor& lp, const Grid& complete, const Grid& dropped, const Grid& fallback) {
  return apply(lp, complete, dropped, fallback, [](int, int, int) { return true; });
}

Grid apply_surface_predictor(const LinearPredictor& lp, const BitMask& surface, const Grid& complete, const Grid& dropped,
                             const Grid& fallback) {
  if (lp.weights.empty()) return fallback;
  return apply(lp, complete, dropped, fallback, [&](int x, int y, int z) { return surface.get(complete.index(x, y, z)); });
}

Grid apply_present_tap_predictor(const Grid& complete, const Grid& dropped, const Grid& fallback,
                                 std::size_t max_samples) {
  const auto taps = predictor_taps();
  const std::size_t n = taps.size() + 1;
  const Moments m = moments(complete, taps, max_samples, interior_points(complete), [](int, int, int) { return true; });
  Grid out = fallback;
  if (m.samples < n) return out;
  std::vector<std::size_t> present;
  std::vector<double> A, b;
  for (int z = 2; z + 2 < dropped.dims[2]; ++z)
    for (int y = 2; y + 2 < dropped.dims[1]; ++y)
      for (int x = 2; x + 2 < dropped.dims[0]; ++x) {
        const std::size_t p = dropped.index(x, y, z);
        if (dropped.valid.get(p)) continue;
        present.clear();
        for (std::size_t t = 0; t < taps.size(); ++t) {
          const std::size_t q = dropped.index(x + taps[t][0], y + taps[t][1], z + taps[t][2]);
          if (dropped.valid.get(q) && std::isfinite(dropped.values[q])) present.push_back(t);
        }
        if (present.empty()) continue;
        present.push_back(n - 1);  // the constant
        const std::size_t k = present.size();
        A.resize(k * k);
        b.resize(k);
        for (std::size_t r = 0; r < k; ++r) {
          b[r] = m.b[present[r]];
          for (std::size_t c = 0; c < k; ++c) A[r * k + c] = m.A[present[r] * n + present[c]];
        }
        const std::vector<double> w = ridge_solve(A, b);
        double v = 0;
        for (std::size_t r = 0; r + 1 < k; ++r)
          v += w[r] * double(dropped.values[dropped.index(x + taps[present[r]][0], y + taps[present[r]][1], z + taps[present[r]][2])]);
        v += w[k - 1];
        out.values[p] = float(v);
        out.valid.set(p, true);
      }
  return out;
}

double estimate_residual(const Grid& complete, const Grid& dropped, const Grid& filled) {
  double sum = 0;
  std::size_t n = 0;
  for (std::size_t p = 0; p < complete.size(); ++p) {
    if (dropped.valid.get(p) || !filled.valid.get(p) || !complete.valid.get(p)) continue;
    const double e = double(filled.values[p]) - double(complete.values[p]);
    sum += e * e;
    ++n;
  }
  return n ? std::sqrt(sum / double(n)) : std::nan("");
}

}  // namespace isostream::eval
