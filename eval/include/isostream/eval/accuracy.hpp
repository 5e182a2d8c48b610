// accuracy.hpp: the measurement at the heart of every experiment (ALGORITHMS.md
// §10): per vertex, the angle between an estimator's vector and a
// reference; RMS over the vertices where both are defined, with undefined
// estimates and excluded references counted, never averaged.
#pragma once
#include <array>
#include <cstddef>
#include <string>
#include <vector>

#include "isostream/grid.hpp"
#include "isostream/mc_table.hpp"
#include "isostream/mesh.hpp"
#include "isostream/normals.hpp"

namespace isostream::eval {

struct ErrorStats {
  std::size_t vertices = 0;   // all vertices seen
  std::size_t measured = 0;   // angle taken
  std::size_t undefined = 0;  // estimator gave a zero vector
  std::size_t excluded = 0;   // reference undefined (e.g. CD at the boundary)
  double sum_sq = 0;
  void add(double theta) { ++vertices; ++measured; sum_sq += theta * theta; }
  void merge(const ErrorStats& o);
  double rms() const;  // NaN when nothing was measured
};

// A named estimator configuration.
struct Method {
  std::string name;
  NormalOptions options;
};
Method method(const std::string& name);  // "central", "lsn", "spline", "edge-trilinear", "lsn-raw", ...
std::vector<Method> ablation_methods();

// Reference directions per vertex; a zero vector excludes the vertex.
std::vector<Vec3> reference_central(const Grid& full, float iso, const Mesh& mesh);
std::vector<Vec3> reference_exact(const Grid& grid, float iso, const Mesh& mesh, int field);

// Per-vertex angles (NaN = undefined estimate, -1 = excluded reference).
std::vector<double> angles(const Grid& grid, const Classes& cls, float iso, const Mesh& mesh,
                           const NormalOptions& opt, const std::vector<Vec3>& reference,
                           NormalStats* stats = nullptr);
ErrorStats summarize(const std::vector<double>& theta);

// Case indices of the <= 4 cells around each vertex's edge, for the
// per-case analysis (-1 = no cell or a cell with an unknown corner).
std::vector<std::array<int, 4>> incident_cases(const Grid& grid, const Classes& cls, const Mesh& mesh);

// ALGORITHMS.md §10.4 operationalisation B: a case is at risk when, for some vertex of
// a single +-1 cell, the LSN virtual triangle (with `rule`) diverges from the
// MC mesh normal at that vertex by >= threshold.
std::array<bool, 256> at_risk_cases(LsnFaceRule rule, double threshold_rad);

}  // namespace isostream::eval
