// kriging.hpp: the value of a missing sample predicted from the values around
// it, by universal kriging on 32 neighbouring taps.
//
// Taps: the 26 samples of the 3x3x3 block around the point and the 6 at
// distance 2 on the axes (Chebyshev reach 2, the reach of one fill round,
// missing.hpp). Model: the power variogram gamma(h) = |h|^1.9, h the
// physical offset (grid spacing), with a linear drift (1, x, y, z). The
// weights w of the present taps S solve
//     [ G_SS  F_S ] [ w  ]   [ g_S ]      G_ij = gamma(t_i - t_j), g_i = gamma(t_i),
//     [ F_S^T  0  ] [ mu ] = [ f_0 ]      F_i = (1, t_i),        f_0 = (1, 0, 0, 0),
// so a linear field is reproduced exactly whenever the point lies in the
// affine span of S, and among such unbiased rules the weights minimise the
// prediction variance under the model. An exponent just below 2 makes the
// model smooth (close to polynomial interpolation) yet conditionally
// negative definite, so every system is regular for distinct taps. The
// model reads no statistics of the data: an estimate depends on its taps
// only, which keeps the daemon's incremental estimates equal to a
// whole-grid pass (no global state to keep in step). docs/ALGORITHMS.md
// ("Missing samples") has the measurements that chose it over the axis
// stencils it replaced and over variograms fitted to each volume.
//
// Cost. The full system (32 taps + 4 drift terms) is inverted once per
// model; with the taps M absent (m of them) the weights of the rest follow
// from that inverse P and x = P b by a Schur complement,
//     (K_SS)^-1 = P_SS - P_SM (P_MM)^-1 P_MS   =>   x_S = x_S - P_SM (P_MM)^-1 x_M,
// an m x m solve instead of a (36 - m)^2 one; few taps present solve their
// own (|S| + 4) system instead. The weights of every mask with at most two
// taps absent (529 masks, 135 KB) are kept from construction: at 5 %
// dropouts four estimates in five have such a mask, and one dot product
// gives them.
#pragma once
#include <array>
#include <cstdint>
#include <vector>

namespace isostream {

inline constexpr int kKrigingTaps = 32;
inline constexpr double kVariogramExponent = 1.9;

// The tap offsets, in the order of the `present` bits below: the 3x3x3 block
// without its centre (x fastest), then -2 and +2 on x, y, z.
const std::array<std::array<int, 3>, kKrigingTaps>& kriging_taps();

class KrigingModel {
 public:
  // Any spacing is accepted: a value that is not a positive number counts
  // as 1, and the axes are scaled so the widest is 1 and none is below 1e-3
  // (closer taps would all but coincide).
  explicit KrigingModel(const std::array<double, 3>& spacing);

  // The estimate from the taps whose bit is set in `present` (bit q = tap q
  // has a value, values[q]; the other entries of `values`, all 32 of which
  // must be initialised, are ignored). False when no tap
  // is present. The result lies within the present values' range widened by
  // that range on each side (a guard: kriging may extrapolate a little past
  // its taps, never far), so it is finite for finite inputs.
  bool estimate(std::uint32_t present, const double* values, double& out) const;

  // The weights the estimate applies (one per tap, 0 where absent); for tests
  // and for reading the rule. False when no tap is present.
  bool weights(std::uint32_t present, std::array<double, kKrigingTaps>& w) const;

 private:
  bool solve_reduced(std::uint32_t present, std::array<double, kKrigingTaps>& w) const;
  static std::size_t lag_index(int dx, int dy, int dz) { return std::size_t(((dz + 4) * 9 + (dy + 4)) * 9 + (dx + 4)); }
  double gamma(const std::array<int, 3>& a, const std::array<int, 3>& b) const {
    return gamma_[lag_index(a[0] - b[0], a[1] - b[1], a[2] - b[2])];
  }

  std::array<double, 3> spacing_;
  static constexpr int kN = kKrigingTaps + 4;
  std::vector<double> inverse_;             // P = K^-1, kN x kN, row-major
  std::array<double, kN> full_solution_{};  // x = P b
  // weights() of the masks with 0, 1 or 2 taps absent, 32 each, in the
  // order of few_absent_index().
  std::vector<double> few_absent_weights_;
  static int few_absent_index(std::uint32_t absent);  // -1 for 3 or more
  std::array<double, 9 * 9 * 9> gamma_{};   // the variogram at every lag between two taps
};

}  // namespace isostream
