// marching_cubes.hpp: Marching Cubes over a box of cells or the whole grid
// (ALGORITHMS.md §1.2, §2). One vertex per intersected grid edge, keyed
// by (grid point, axis) and placed by linear interpolation; degenerate
// triangles are kept. A cell with an unknown corner is skipped (a hole).
#pragma once
#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "isostream/cache_line.hpp"
#include "isostream/grid.hpp"
#include "isostream/mc_table.hpp"
#include "isostream/mesh.hpp"

namespace isostream {

// Cells [lo, hi) by their minimum corner; cell (i,j,k) spans points i..i+1.
struct CellBox {
  Index3 lo{0, 0, 0};
  Index3 hi{0, 0, 0};
  bool empty() const { return hi[0] <= lo[0] || hi[1] <= lo[1] || hi[2] <= lo[2]; }
};
CellBox all_cells(const Grid& grid);
CellBox clamp_cells(const Grid& grid, CellBox box);

struct ExtractStats {
  std::size_t active_cells = 0;  // cells with triangles
  std::size_t hole_cells = 0;    // unknown corner while the known corners disagree
  void add(const ExtractStats& o);
};

// Reusable scratch arrays; keep one per thread to avoid allocation per call.
struct ExtractWorkspace {
  std::vector<std::int32_t> xe[2], ye[2], ze;      // vertex id per edge (current if >= the layer's first id)
  std::vector<std::uint64_t> known[2], below[2];   // class bits of two point layers, per row
};

// Appends the triangles of the cells in `box` to `out` (vertices created on
// first use). Normals are not computed here (see normals.hpp).
void extract_box(const Grid& grid, const Classes& cls, float iso, CellBox box, Mesh& out,
                 ExtractWorkspace& ws, ExtractStats* stats = nullptr);

// Per-call scratch of the whole-grid extraction; keep one alive across calls
// (the daemon, benchmarks) so no memory is touched for the first time.
struct ExtractBuffers {
  std::vector<OwnLines<Mesh>> parts;  // filled side by side by the workers (cache_line.hpp)
  std::vector<ExtractWorkspace> workspaces;
  std::vector<ExtractStats> stats;
  // Per slab, after the plane search: local[s][v] for its first split
  // vertices (where the ones it shares with the slab below are), own index
  // or ~index in the previous slab; vertex v >= split is own vertex v -
  // shift (so shift is also the number it shares).
  struct SlabOwnership {
    std::size_t split = 0, shift = 0;
  };
  std::vector<std::vector<std::int64_t>> local;
  std::vector<SlabOwnership> ownership;
  std::vector<std::vector<std::int32_t>> plane_ids;  // per worker: a slab plane's x/y edges -> vertex, -1 = none
};

// Whole grid, split into z slabs over `threads` threads and merged into `out`
// (overwritten; its capacity is reused).
void extract(const Grid& grid, const Classes& cls, float iso, int threads, Mesh& out, ExtractBuffers& buffers,
             ExtractStats* stats = nullptr);
Mesh extract(const Grid& grid, const Classes& cls, float iso, int threads = 1,
             ExtractStats* stats = nullptr);

}  // namespace isostream
