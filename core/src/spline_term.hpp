// spline_term.hpp (private to core/src): one cell's tetrahedral-spline term
// at a vertex, the part that the per-vertex estimator (normals.cpp) and the
// per-cell terms of the extraction sweep (extract_normals.cpp) share. The two
// gather the cell's samples differently (a 2x3x3 neighbourhood around the
// edge vs the cell's eight corners), so each supplies the samples; the rules
// live here once:
//   - apex_difference: a transverse one-sided difference of the corner
//     tetrahedron with apex A, and §6.6's fallback to the other apex when the
//     sample beside A has no value;
//   - combine_tet_gradients: the options' use of the tetrahedra the MC table
//     names — one apex, both blended by t (edge-trilinear) or averaged on a
//     tie (--tet-tie average), the tie rule, and the literal Eq. 8 damping.
// Everything is always inlined: returned out of line, the arrays go through
// memory and stall on store forwarding (the hottest cost in both callers).
#pragma once
#include <array>

#include "isostream/mc_table.hpp"
#include "isostream/normals.hpp"

namespace isostream::detail {

// s (f_beside - f_apex) when the sample beside the apex has a value; else
// the same difference at the other apex (§6.6), counted as a fallback; else
// 0 (no transverse information on that side of the cell). Unscaled: the
// caller divides by the spacing.
[[gnu::always_inline]] inline double apex_difference(int s, bool has_beside, double f_beside, double f_apex,
                                                     bool has_other_beside, double f_other_beside, double f_other_apex,
                                                     NormalStats* st, bool& fell_back) {
  if (has_beside) return s * (f_beside - f_apex);
  fell_back = true;
  if (st) ++st->axis_fallbacks;
  return has_other_beside ? s * (f_other_beside - f_other_apex) : 0.0;
}

// The cell's term for a vertex at parameter t on an edge along axis A, given
// the table's choice `ch` and tet(ia), the gradient of the corner
// tetrahedron with apex P (ia = 0) or Q (ia = 1).
template <int A, class TetGradient>
[[gnu::always_inline]] inline std::array<double, 3> combine_tet_gradients(const NormalOptions& opt, TetChoice ch, double t,
                                                                          NormalStats* st, TetGradient&& tet) {
  constexpr int B = (A + 1) % 3, C = (A + 2) % 3;
  std::array<double, 3> gr;
  const bool both = opt.method == Estimator::EdgeTrilinear || (ch == TetChoice::Tie && opt.tet_tie == TetTie::Average);
  if (ch == TetChoice::Tie && st) ++st->ties;
  if (both) {
    const std::array<double, 3> gP = tet(0);
    const std::array<double, 3> gQ = tet(1);
    const double wq = opt.method == Estimator::EdgeTrilinear ? t : 0.5;
    for (int k = 0; k < 3; ++k) gr[std::size_t(k)] = (1 - wq) * gP[std::size_t(k)] + wq * gQ[std::size_t(k)];
  } else {
    if (ch == TetChoice::Tie) ch = (opt.tet_tie == TetTie::Lower || t <= 0.5) ? TetChoice::P : TetChoice::Q;
    const bool atP = ch == TetChoice::P;
    gr = tet(atP ? 0 : 1);
    if (opt.tet_derivative == TetDerivative::Eq8 && opt.method == Estimator::Spline) {
      // Literal Eq. 8: transverse terms damped by (1 - t_apex), factor 1/2.
      const double damp = 1 - (atP ? t : 1 - t);
      gr[B] *= damp;
      gr[C] *= damp;
      for (double& y : gr) y = 0.5 * y;
    }
  }
  return gr;
}

}  // namespace isostream::detail
