// normals.hpp: orientation estimators for Marching Cubes vertices on a
// (possibly sparse) grid. Each returns a gradient-direction vector in
// physical units per vertex key; a zero vector means "undefined".
//
//  central        §4   central differences, interpolated along the edge
//  lsn            §5   Nielson's Locally Supported Normals (reconstruction)
//  spline         §6   Wood & Newman tetrahedral-spline normal (default)
//  edge-trilinear §6.5 per-cell trilinear gradient at the vertex from the
//                      two candidate tetrahedra, with the spline fallback
//  auto           isostream's default: per edge endpoint and axis, the
//                 central difference where both neighbours have a value,
//                 one-sided where one has, the tetrahedral-spline term where
//                 neither has; blended along the edge. Always defined where
//                 the surface is (see normals.cpp).
#pragma once
#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "isostream/grid.hpp"
#include "isostream/vec.hpp"

namespace isostream {

enum class Estimator { Central, Lsn, Spline, EdgeTrilinear, Auto };
// Every estimator, in the order the docs and --help list them.
inline constexpr std::array<Estimator, 5> kEstimators = {Estimator::Auto, Estimator::Central, Estimator::Lsn,
                                                         Estimator::Spline, Estimator::EdgeTrilinear};
enum class LsnFaceRule { IsolateAbove, IsolateBelow, Asymptotic };
enum class LsnAverage { Unit, Raw };
enum class TetDerivative { Exact, Eq8 };
enum class TetTie { Nearest, Average, Lower };

struct NormalOptions {
  Estimator method = Estimator::Spline;  // the paper's; programs default to Auto
  LsnFaceRule lsn_face_rule = LsnFaceRule::IsolateAbove;
  LsnAverage lsn_average = LsnAverage::Unit;
  TetDerivative tet_derivative = TetDerivative::Exact;
  TetTie tet_tie = TetTie::Nearest;
  bool tet_unit_average = false;    // normalise per-cell gradients before the mean
  bool central_one_sided = false;   // one-sided differences at the volume boundary
};

struct NormalStats {
  std::size_t vertices = 0;
  std::size_t undefined = 0;        // zero-length results
  std::size_t cell_incidences = 0;  // (vertex, cell) pairs used
  std::size_t ties = 0;             // spline: tie rule applied
  std::size_t apex_fallbacks = 0;   // spline: incidences needing >= 1 axis fallback
  std::size_t axis_fallbacks = 0;   // spline: transverse terms taken from the other apex
  std::size_t zero_perps = 0;       // lsn: degenerate virtual triangles
  std::size_t spline_terms = 0;     // auto: axis terms taken from the spline (neither neighbour had a value)
  void add(const NormalStats& o);
};

// One vertex. `stats` may be null.
Vec3 estimate_normal(const Grid& grid, const Classes& cls, float iso, std::uint64_t key,
                     const NormalOptions& opt, NormalStats* stats = nullptr);

// All vertices: out[i] for keys[i].
void estimate_normals(const Grid& grid, const Classes& cls, float iso,
                      std::span<const std::uint64_t> keys, std::span<Vec3f> out,
                      const NormalOptions& opt, NormalStats* stats = nullptr);

// Fills mesh.normals for every vertex, in parallel over `threads` threads.
struct Mesh;
void estimate_mesh_normals(const Grid& grid, const Classes& cls, float iso, Mesh& mesh,
                           const NormalOptions& opt, int threads = 1, NormalStats* stats = nullptr);

std::string_view estimator_name(Estimator e);
std::optional<Estimator> parse_estimator(std::string_view name);
std::vector<std::string> estimator_names();  // of kEstimators, for option checks

}  // namespace isostream
