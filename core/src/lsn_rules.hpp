// lsn_rules.hpp (private to core/src): the parts of Locally Supported Normals
// (spec §5.2) that the per-vertex estimator (normals.cpp's lsn()) and the
// extraction sweep's per-cell terms (extract_normals.cpp's LsnCellTerms)
// share. Both must give the same bits, so the rules live here once:
//   - face_neighbour: on a face containing the vertex's edge P -> Q, which of
//     the face's other edges holds W (step 1), from the corners' classes;
//   - isolates_above: whether an ambiguous face cuts off the not-below
//     corner, under the options' face rule (the asymptotic one from values);
//   - master_perp: the perps summed below and above P's point layer combined
//     and averaged (step 4), in the order the sweep meets the cells.
#pragma once
#include "isostream/normals.hpp"

namespace isostream::detail {

// The face's edge holding W: from P to P + d, from Q to Q + d, or the far
// edge from P + d to Q + d.
enum class FaceEdge { NearP, NearQ, Far };

// Classes of the face's corners P, Q (the vertex's edge) and Pd, Qd (across
// it); `isolate_above` decides an ambiguous face (all four edges cut).
inline FaceEdge face_neighbour(bool bP, bool bQ, bool bPd, bool bQd, bool isolate_above) {
  const bool ip = bP != bPd, iq = bQ != bQd, ifar = bPd != bQd;
  if (ip && iq && ifar) {
    const bool useP = isolate_above ? !bP : bP;  // cut off whichever of P, Q is isolated
    return useP ? FaceEdge::NearP : FaceEdge::NearQ;
  }
  if (ip) return FaceEdge::NearP;
  if (iq) return FaceEdge::NearQ;
  return FaceEdge::Far;
}

// The face rule on an ambiguous face with values fP, fQ and (0 where it has
// none) vPd, vQd: isolate_above unless the rule says otherwise; asymptotic
// compares the bilinear saddle value with the isovalue.
inline bool isolates_above(LsnFaceRule rule, double fP, double fQ, double vPd, double vQd, float iso) {
  if (rule == LsnFaceRule::IsolateBelow) return false;
  if (rule == LsnFaceRule::Asymptotic) {
    const double den = fP + vQd - fQ - vPd;
    if (den != 0) return (fP * vQd - fQ * vPd) / den < iso;
  }
  return true;
}

// The vertex's normal from its perps summed below (nb cells) and above (na
// cells) P's point layer, each group from zero; degenerate perps count as
// cells but add nothing.
inline Vec3 master_perp(const Vec3& below, const Vec3& above, int nb, int na, LsnAverage average) {
  const Vec3 sum = nb && na ? below + above : (nb ? below : above);
  if (average == LsnAverage::Unit) return normalized(sum);
  const int n = nb + na;
  return n ? (1.0 / n) * sum : Vec3{};
}

}  // namespace isostream::detail
