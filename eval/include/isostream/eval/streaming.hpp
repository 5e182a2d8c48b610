// streaming.hpp: the product's setting (issue "dropouts without holes"):
// D2 dropouts on a complete volume, extracted with a missing-sample policy
// and an estimator, measured against the complete data: surface area and
// edge crossings kept, displacement of the crossings kept, RMS angle to
// central differences on the complete grid (and, for analytic fields, to
// the exact gradient, beside CD's own error on the complete grid).
#pragma once
#include <string>

#include "isostream/eval/experiments.hpp"
#include "isostream/missing.hpp"
#include "isostream/normals.hpp"

namespace iso::eval {

struct StreamingCase {
  std::string dataset;
  float iso = 0;
  double p = 0.05;              // D2 dropout probability
  std::uint64_t seed = 7;
  int field = -1;               // an analytic Field, or -1 for a real volume
};

// One (policy, estimator) on one case; rows under experiment "streaming",
// method "<policy>/<estimator>", param "iso=..;p=..".
void streaming_study(const Grid& complete, const StreamingCase& c, MissingPolicy policy, Estimator est,
                     Results& out);

// Area of a triangle mesh (world units).
double surface_area(const Mesh& m);

}  // namespace iso::eval
