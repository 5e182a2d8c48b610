// extract_normals.hpp: Marching Cubes and vertex orientation in one call, the
// whole grid at once (the offline pipeline, `isostream extract`, benchmarks).
//
// The spline-type estimators (spline, edge-trilinear; every NormalOptions
// variant) are evaluated inside the extraction sweep: their per-cell term at
// a vertex reads only the eight corners of that cell (ALGORITHMS.md §6.2-6.6), so each cell with a surface adds its term to every vertex on
// its cut edges while its samples are in cache, with the cell case the sweep
// has just computed. On a grid whose samples all have values, a cell only
// records which tetrahedron it chose for each of its vertices (two bits),
// and the last cell swept around an edge computes that vertex's normal from
// the choices and the samples beside the edge: no per-vertex sums and no
// pass over the mesh afterwards. Both forms add the same terms in the same
// order, so the same bits (test_normals checks it). The per-vertex path
// (normals.hpp) gathers a 2x3x3 block and rebuilds four cell cases for every
// vertex instead. All give the same normal up to the order in which the (up
// to four) cell terms are summed; here that order is fixed by the grid, so
// the result does not depend on `threads`.
//
// LSN is evaluated the same way: a cell's virtual triangle at a vertex is
// made of vertices on the cell's own cut edges (ALGORITHMS.md §5.2), so each cell
// with a surface adds its perp to every vertex on its cut edges, in the
// order the per-vertex path sums them, so the same bits. A vertex next to a
// cell that was not swept although it lies in the grid (a corner without a
// class, a hole) is handed to the per-vertex path, which still uses the
// faces that cell shares with the vertex's edge.
//
// Central and auto are evaluated as the sweep creates each vertex, from the
// gradients at its edge's two endpoints (kept per point for a small box, see
// PointGradient): the same arithmetic as the per-vertex path, so the same
// bits. A vertex whose auto normal needs the spline term (no neighbour
// across some axis) or whose blend vanishes is handed to the per-vertex path.
//
// A sweep box (a slab, a brick) whose samples all have values, with the ring
// one step around them for central and auto, is found by word tests before
// its sweep; its visitors then read no validity bits per sample (on a 256^3
// grid those were cache misses). The results are the same either way.
#pragma once
#include <cstdint>
#include <vector>

#include "isostream/cache_line.hpp"
#include "isostream/marching_cubes.hpp"
#include "isostream/normals.hpp"

namespace isostream {

// Per vertex of one z slab: the sums and counts of the cell terms from cells
// below and above the plane of the vertex's lower endpoint (a z edge's cells
// are all "above"), kept apart so that two slabs meeting at a plane combine
// exactly as one sweep would.
struct CellTermSums {
  std::vector<Vec3> below, above;
  std::vector<std::uint8_t> n_below, n_above;
  std::vector<std::uint8_t> undefined;  // an edge endpoint has no value, or f(P) == f(Q)
  // LSN only (counts_cells): the cells swept around the vertex's edge (low
  // four bits) and, of their perps, the degenerate ones (high four bits).
  std::vector<std::uint8_t> seen;
  bool counts_cells = false;
  NormalStats stats;
  void resize(std::size_t n);
  void reserve(std::size_t n);
};

// Central and auto are computed as each vertex is created, from gradients
// at its two edge endpoints. In a small box (a daemon's brick) a grid
// point's gradient is computed once and kept for the other cut edges that
// end there (1.7-1.9 edges per point on the benchmark surfaces), one entry
// per point of two point layers; a box whose two layers take more than
// 256 KiB computes each afresh (extract_normals.cpp says why).
struct PointGradient {
  double g[3];
  std::uint64_t stamp;     // (sweep number << 32) | z of the layer it holds
  std::uint8_t undefined;  // bit d: the estimator's rule gives no term along d
};
// The entries of one worker (two point layers of the box it sweeps), and
// the sweeps it has served, so that stale entries never match a stamp.
struct PointGradientCache {
  std::vector<PointGradient> entries;
  std::uint64_t sweeps = 0;
};

// Spline and edge-trilinear on a grid whose samples all have values: per
// vertex of one z slab, the tetrahedron each of its (up to four) cells chose
// for it, two bits per cell (extract_normals.cpp, SplineLastCell), and the
// vertices the slab's sweep could not finish because some of their cells lie
// outside the slab (or in no cell the sweep visits last).
struct SplineChoices {
  std::vector<std::uint8_t> choices;
  std::vector<std::uint32_t> pending;
  NormalStats stats;
};

// Scratch kept across calls (warm): the extraction's, the sums or choices
// per slab, the point gradients per worker.
struct ExtractNormalsBuffers {
  ExtractBuffers extract;
  std::vector<OwnLines<CellTermSums>> parts;  // filled side by side (cache_line.hpp)
  std::vector<OwnLines<SplineChoices>> choices;
  std::vector<PointGradientCache> point_gradients;
};

// True when extract_box_with_normals computes `opt`'s normals in the sweep
// (central and auto: a vertex's normal reads only samples around its edge,
// so a box's sweep gives exactly the whole grid's values at its vertices).
bool estimated_in_box_sweep(const NormalOptions& opt);

// extract_box(grid, cls, iso, box, out, ws) with out.normals filled as
// estimate_normals(..., out.keys, ..., opt) fills them, bit for bit: in the
// sweep where estimated_in_box_sweep(opt), else per vertex afterwards. The
// daemon's bricks use it. `out` must be empty.
void extract_box_with_normals(const Grid& grid, const Classes& cls, float iso, CellBox box, const NormalOptions& opt,
                              Mesh& out, ExtractWorkspace& ws, PointGradientCache& cache,
                              NormalStats* normal_stats = nullptr);

// out = extract(grid, cls, iso, threads) with out.normals filled as
// estimate_mesh_normals(..., opt, ...) fills them.
void extract_with_normals(const Grid& grid, const Classes& cls, float iso, const NormalOptions& opt, int threads,
                          Mesh& out, ExtractNormalsBuffers& buffers, ExtractStats* extract_stats = nullptr,
                          NormalStats* normal_stats = nullptr);

}  // namespace isostream
