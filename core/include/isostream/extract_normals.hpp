// extract_normals.hpp: Marching Cubes and vertex orientation in one call, the
// whole grid at once (the offline pipeline, `isostream extract`, benchmarks).
//
// The spline-type estimators (spline, edge-trilinear; every NormalOptions
// variant) are evaluated inside the extraction sweep: their per-cell term at
// a vertex reads only the eight corners of that cell (spec algorithms.md
// §6.2-6.6), so each cell with a surface adds its term to every vertex on
// its cut edges while its samples are in cache, with the cell case the sweep
// has just computed. The per-vertex path (normals.hpp) gathers a 2x3x3 block
// and rebuilds four cell cases for every vertex instead. Both give the same
// normal up to the order in which the (up to four) cell terms are summed;
// here that order is fixed by the grid, so the result does not depend on
// `threads`. Other estimators run extract() then estimate_mesh_normals().
#pragma once
#include <cstdint>
#include <vector>

#include "isostream/marching_cubes.hpp"
#include "isostream/normals.hpp"

namespace iso {

// Per vertex of one z slab: the sums and counts of the cell terms from cells
// below and above the plane of the vertex's lower endpoint (a z edge's cells
// are all "above"), kept apart so that two slabs meeting at a plane combine
// exactly as one sweep would.
struct CellTermSums {
  std::vector<Vec3> below, above;
  std::vector<std::uint8_t> n_below, n_above;
  std::vector<std::uint8_t> undefined;  // an edge endpoint has no value, or f(P) == f(Q)
  NormalStats stats;
  void resize(std::size_t n);
};

// Scratch kept across calls (warm): the extraction's, and the sums per slab.
struct ExtractNormalsBuffers {
  ExtractBuffers extract;
  std::vector<CellTermSums> parts;
};

// True when `opt` selects an estimator computed inside the sweep.
bool estimated_in_sweep(const NormalOptions& opt);

// out = extract(grid, cls, iso, threads) with out.normals filled as
// estimate_mesh_normals(..., opt, ...) fills them.
void extract_with_normals(const Grid& grid, const Classes& cls, float iso, const NormalOptions& opt, int threads,
                          Mesh& out, ExtractNormalsBuffers& buffers, ExtractStats* extract_stats = nullptr,
                          NormalStats* normal_stats = nullptr);

}  // namespace iso
