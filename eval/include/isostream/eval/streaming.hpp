// streaming.hpp: the product's setting (issue "dropouts without holes"):
// D2 dropouts on a complete volume, extracted with a missing-sample policy
// and an estimator, measured against the complete data: surface area and
// edge crossings kept, displacement of the crossings kept, RMS angle to
// central differences on the complete grid (and, for analytic fields, to
// the exact gradient, beside CD's own error on the complete grid).
#pragma once
#include <array>
#include <functional>
#include <string>
#include <unordered_map>
#include <vector>

#include "isostream/eval/experiments.hpp"
#include "isostream/marching_cubes.hpp"
#include "isostream/missing.hpp"
#include "isostream/normals.hpp"

namespace isostream::eval {

struct StreamingCase {
  std::string dataset;
  float iso = 0;
  double p = 0.05;              // D2 dropout probability
  std::uint64_t seed = 7;
  int field = -1;               // an analytic Field, or -1 for a real volume
  bool oracle = true;           // also measure the prediction floor (prediction_floor.hpp)
};

// The method name of the prediction-floor rows: the oracle linear predictor
// in place of our fill, auto normals.
inline constexpr const char* kOracleMethod = "oracle/auto";
// The surface oracle's (prediction_floor.hpp: fitted on the samples on the
// complete data's surface at the case's isovalue, applied to the lost ones
// among them; the other lost samples keep the oracle's value).
inline constexpr const char* kSurfaceOracleMethod = "oracle-surface/auto";

struct StreamingMethod {
  MissingPolicy policy;
  Estimator estimator;
};

// Each (policy, estimator) on one case, sharing the complete-data mesh and
// reference; rows under experiment "streaming", method "<policy>/<estimator>"
// (and kOracleMethod when c.oracle), param "iso=..;p=..".
void streaming_study(const Grid& complete, const StreamingCase& c, const std::vector<StreamingMethod>& methods,
                     Results& out);

// Area of a triangle mesh (world units).
double surface_area(const Mesh& m);

// The complete data's surface at an isovalue, as the streaming metrics
// measure against: its mesh, central differences on the complete grid at
// each crossing, the crossings by vertex key, its area.
struct SurfaceReference {
  Classes classes;
  Mesh mesh;
  std::vector<Vec3> cd;
  std::unordered_map<std::uint64_t, std::size_t> index;
  double area = 0;
  std::array<double, 3> spacing{1, 1, 1};
};
SurfaceReference surface_reference(const Grid& complete, float iso);

// A surface measured against the reference: area and crossings kept (the
// complete surface's intersected edges that `m` has), crossings it adds,
// mean displacement of the kept crossings along their edge (voxels), RMS
// angle to complete-data CD at the kept crossings (all, and those flagged
// inferred), undefined normals among them, flagged vertices.
struct SurfaceScore {
  double area_kept = 0, crossings_kept = 0, extra_crossings = 0, displacement_voxels = 0;
  double rms_vs_cd = 0, rms_vs_cd_inferred = 0;
  std::size_t undefined = 0, inferred = 0;
};
// `each_common`, if given, is called with every vertex of `m` that is a kept
// crossing with a defined normal and reference.
SurfaceScore score_surface(const SurfaceReference& ref, const Mesh& m,
                           const std::function<void(std::size_t)>& each_common = {});

// The methods the streaming section compares: holes with spline normals
// (the behaviour before estimation) first, then `ours` with spline and auto.
std::vector<std::string> streaming_methods(MissingPolicy ours = MissingPolicy::Estimate);

// The report section: per dataset and p, each metric averaged over the
// dataset's isovalues, beside the targets; SVG plots against p written to
// out_dir/img. Returns Markdown.
std::string streaming_report(const Results& r, const std::string& out_dir, MissingPolicy ours = MissingPolicy::Estimate);

// One picture row for a volume: complete data, holes (hole/spline), and
// estimated with spline and with auto shading (estimated parts tinted).
std::vector<std::string> render_streaming_pictures(const Grid& complete, float iso, double p, std::uint64_t seed,
                                                   const std::string& label, const std::string& out_dir);

}  // namespace isostream::eval
