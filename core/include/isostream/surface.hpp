// surface.hpp: the offline pipeline in one call, the same steps the daemon
// runs per brick: missing samples filled by the policy (missing.hpp),
// classification, Marching Cubes, orientation, and the per-vertex flags that
// say which vertices rest on samples that were not measured.
#pragma once
#include "isostream/marching_cubes.hpp"
#include "isostream/missing.hpp"
#include "isostream/normals.hpp"

namespace isostream {

struct SurfaceOptions {
  MissingPolicy missing = MissingPolicy::Estimate;  // Hold acts as Estimate offline (no history)
  int estimate_radius = kDefaultEstimateRadius;
  NormalOptions normals{Estimator::Auto};
  bool unit_normals = false;  // normalise every normal (zero stays zero)
  int threads = 1;
  // Per sample of the data, its packed history (sample_history.hpp), or
  // null: a daemon's state extracted offline (isostream extract --state-dir).
  const std::uint32_t* history = nullptr;
};

struct SurfaceStats {
  ExtractStats extract;
  NormalStats normals;
  std::size_t estimated = 0;  // samples given a value by the fill
  std::size_t missing = 0;    // samples with no value after it
};

// Sets kVertexInferred on every vertex of `mesh` whose edge has an endpoint
// set in `inferred` or in `also` (flags stay empty when none is).
void flag_inferred_vertices(Mesh& mesh, const Grid& grid, const BitMask& inferred, const BitMask* also = nullptr);

Mesh extract_surface(const Grid& data, float iso, const SurfaceOptions& options, SurfaceStats* stats = nullptr);

}  // namespace isostream
