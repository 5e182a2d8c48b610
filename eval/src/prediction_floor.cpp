// prediction_floor.cpp: see prediction_floor.hpp.
#include "isostream/eval/prediction_floor.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace iso::eval {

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

// The least-squares fit over the `eligible` interior points `use` accepts
// (a regular subset of at most about max_samples of them). Leaves the
// weights empty when fewer points than unknowns have all their taps.
template <class Use>
LinearPredictor fit(const Grid& complete, std::size_t max_samples, std::size_t eligible, Use use) {
  LinearPredictor lp;
  lp.taps = predictor_taps();
  const std::size_t n = lp.taps.size() + 1;
  std::vector<double> A(n * n, 0), b(n, 0), phi(n);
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
        if (!gather(complete, lp.taps, x, y, z, phi)) continue;
        const double f = complete.values[p];
        for (std::size_t r = 0; r < n; ++r) {
          b[r] += phi[r] * f;
          for (std::size_t c = 0; c < n; ++c) A[r * n + c] += phi[r] * phi[c];
        }
        ++lp.samples;
      }
  if (lp.samples < n) return lp;
  // A tiny ridge keeps a constant region (all taps equal) solvable.
  double trace = 0;
  for (std::size_t r = 0; r < n; ++r) trace += A[r * n + r];
  for (std::size_t r = 0; r < n; ++r) A[r * n + r] += 1e-12 * trace / double(n);
  lp.weights = solve(std::move(A), std::move(b));
  return lp;
}

}  // namespace

LinearPredictor fit_linear_predictor(const Grid& complete, std::size_t max_samples) {
  const std::size_t interior = std::size_t(std::max(0, complete.dims[0] - 4)) * std::max(0, complete.dims[1] - 4) *
                               std::max(0, complete.dims[2] - 4);
  LinearPredictor lp = fit(complete, max_samples, interior, [](int, int, int) { return true; });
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

}  // namespace iso::eval
