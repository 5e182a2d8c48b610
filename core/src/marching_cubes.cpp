// marching_cubes.cpp: Marching Cubes (Lorensen & Cline, SIGGRAPH 1987) over a
// grid whose samples may be missing, with the 256-case table derived in
// mc_table.cpp (ALGORITHMS.md §2).
//
// The algorithm. A cell's 8 corner classes (below the isovalue or not) form
// its case; the table gives its triangles as triples of cut cell edges. Every
// cut grid edge holds one vertex, placed by linear interpolation (§1.2) and
// keyed by (lower endpoint, axis), so neighbouring cells, bricks and slabs
// share vertices exactly. A cell with a corner of unknown class is skipped:
// a hole, counted when its known corners disagree.
//
// extract_box sweeps cell layers in z with rolling per-layer edge tables.
// Classes are read as bit words, one word per 64 points of a row: for the
// four point rows around a cell row, word operations give every cell's
// "all corners known", "some corner below" and "some corner above" bits at
// once (the next corner along x is the word shifted by one), so rows and
// runs of 64 cells without a surface cost a few instructions, and only the
// cells with a surface are visited (in x order, by their set bits). The
// vertex ids of the x/y edges of both point layers and of the z edges
// between them live in flat arrays reused across layers and never cleared
// between them: an entry older than the layers a table now serves has an id
// below their first, so no per-vertex allocation or clear happens.
//
// extract (whole grid) runs in three passes on `threads` workers: z slabs
// extracted independently, the vertices two slabs share on their common
// plane matched up, then every slab stitched into its place of the output.
#include "isostream/marching_cubes.hpp"

#include <algorithm>

#include "mc_sweep.hpp"

namespace isostream {

CellBox all_cells(const Grid& grid) {
  return {{0, 0, 0}, {std::max(0, grid.dims[0] - 1), std::max(0, grid.dims[1] - 1),
                      std::max(0, grid.dims[2] - 1)}};
}

CellBox clamp_cells(const Grid& grid, CellBox box) {
  const CellBox all = all_cells(grid);
  for (int a = 0; a < 3; ++a) {
    box.lo[a] = std::clamp(box.lo[a], 0, all.hi[a]);
    box.hi[a] = std::clamp(box.hi[a], box.lo[a], all.hi[a]);
  }
  return box;
}

void ExtractStats::add(const ExtractStats& o) {
  active_cells += o.active_cells;
  hole_cells += o.hole_cells;
}

void extract_box(const Grid& grid, const Classes& cls, float iso, CellBox box, Mesh& out,
                 ExtractWorkspace& ws, ExtractStats* stats) {
  detail::sweep_cells(grid, cls, iso, box, out, ws, stats, detail::NoCellVisitor{});
}

void extract(const Grid& grid, const Classes& cls, float iso, int threads, Mesh& result, ExtractBuffers& buf,
             ExtractStats* stats) {
  const CellBox all = all_cells(grid);
  const int slabs = all.empty() ? 1 : detail::slab_count(threads, all.hi[2]);
  buf.workspaces.resize(std::size_t(std::max(1, threads)));
  if (slabs == 1) {
    result.clear();
    if (all.empty()) return;
    detail::reserve_for_sweep(grid, cls, all, result, false);
    extract_box(grid, cls, iso, all, result, buf.workspaces[0], stats);
    return;
  }
  detail::extract_slabs(grid, cls, iso, threads, slabs, buf, false, [](std::size_t, int, const CellBox&) { return detail::NoCellVisitor{}; });
  detail::find_shared_plane_vertices(grid, threads, slabs, buf);
  detail::stitch_slabs(threads, slabs, buf, result);
  if (stats)
    for (auto& st : buf.stats) stats->add(st);
}

Mesh extract(const Grid& grid, const Classes& cls, float iso, int threads, ExtractStats* stats) {
  Mesh m;
  ExtractBuffers buf;
  extract(grid, cls, iso, threads, m, buf, stats);
  return m;
}

}  // namespace isostream
