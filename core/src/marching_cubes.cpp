// marching_cubes.cpp: Marching Cubes (Lorensen & Cline, SIGGRAPH 1987) over a
// grid whose samples may be missing, with the 256-case table derived in
// mc_table.cpp (spec algorithms.md §2).
//
// The algorithm. A cell's 8 corner classes (below the isovalue or not) form
// its case; the table gives its triangles as triples of cut cell edges. Every
// cut grid edge holds one vertex, placed by linear interpolation (§1.2) and
// keyed by (lower endpoint, axis), so neighbouring cells, bricks and slabs
// share vertices exactly. A cell with a corner of unknown class is skipped:
// a hole, counted when its known corners disagree.
//
// extract_box sweeps cell layers in z with rolling per-layer edge tables:
// each layer reads two point layers of classification codes; the vertex ids
// of the x/y edges of both point layers and of the z edges between them live
// in flat arrays reused across layers, so no per-vertex allocation happens;
// rows whose cells are all inside or all outside are skipped by word tests.
//
// extract (whole grid) runs in three passes on `threads` workers: z slabs
// extracted independently, the vertices two slabs share on their common
// plane matched up, then every slab stitched into its place of the output.
#include "isostream/marching_cubes.hpp"

#include <algorithm>
#include <unordered_map>

#include "isostream/parallel.hpp"

namespace iso {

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

namespace {

constexpr std::uint8_t kBelow = 1, kUnknown = 2, kMixed = 0xff;

// Codes of one point layer of the box, and per row the code every point of
// the row shares (kMixed if they differ), so uniform rows can be skipped.
void fill_codes(const Grid& grid, const Classes& cls, const CellBox& b, int z, std::vector<std::uint8_t>& code,
                std::vector<std::uint8_t>& row_code) {
  const int px = b.hi[0] - b.lo[0] + 1, py = b.hi[1] - b.lo[1] + 1;
  const std::uint64_t* K = cls.known.words().data();
  const std::uint64_t* B = cls.below.words().data();
  for (int j = 0; j < py; ++j) {
    const std::size_t p0 = grid.index(b.lo[0], b.lo[1] + j, z);
    std::uint8_t* row = code.data() + std::size_t(j) * px;
    std::uint8_t first = 0, diff = 0;
    for (int i = 0; i < px; ++i) {
      const std::size_t p = p0 + std::size_t(i);
      const std::uint64_t k = (K[p >> 6] >> (p & 63)) & 1u, bl = (B[p >> 6] >> (p & 63)) & 1u;
      const std::uint8_t c = k ? std::uint8_t(bl) : kUnknown;
      row[i] = c;
      if (i == 0) first = c;
      diff |= std::uint8_t(c ^ first);
    }
    row_code[std::size_t(j)] = diff ? kMixed : first;
  }
}

}  // namespace

void extract_box(const Grid& grid, const Classes& cls, float iso, CellBox box, Mesh& out,
                 ExtractWorkspace& ws, ExtractStats* stats) {
  box = clamp_cells(grid, box);
  if (box.empty()) return;
  const McTable& table = mc_table();
  const int cx = box.hi[0] - box.lo[0], cy = box.hi[1] - box.lo[1];
  const int px = cx + 1, py = cy + 1;
  for (int l = 0; l < 2; ++l) {
    ws.code[l].resize(std::size_t(px) * py);
    ws.row[l].resize(std::size_t(py));
    ws.xe[l].resize(std::size_t(cx) * py);
    ws.ye[l].resize(std::size_t(px) * cy);
  }
  ws.ze.resize(std::size_t(px) * py);
  fill_codes(grid, cls, box, box.lo[2], ws.code[0], ws.row[0]);
  std::fill(ws.xe[0].begin(), ws.xe[0].end(), -1);
  std::fill(ws.ye[0].begin(), ws.ye[0].end(), -1);

  // Per local edge: which id table it lives in (0 x-bottom, 1 x-top, 2
  // y-bottom, 3 y-top, 4 z), and its offset from the cell's entry there.
  int edge_table[12], edge_delta[12];
  for (int e = 0; e < 12; ++e) {
    const auto o = edge_origin(e);
    const int axis = edge_axis(e);
    if (axis == 0) { edge_table[e] = o[2]; edge_delta[e] = o[1] * cx; }
    else if (axis == 1) { edge_table[e] = 2 + o[2]; edge_delta[e] = o[0]; }
    else { edge_table[e] = 4; edge_delta[e] = o[1] * px + o[0]; }
  }
  const float* values = grid.values.data();
  const std::size_t strides[3] = {grid.stride(0), grid.stride(1), grid.stride(2)};

  ExtractStats local;
  for (int k = box.lo[2]; k < box.hi[2]; ++k) {
    const int bot = (k - box.lo[2]) & 1, top = bot ^ 1;
    fill_codes(grid, cls, box, k + 1, ws.code[top], ws.row[top]);
    std::fill(ws.xe[top].begin(), ws.xe[top].end(), -1);
    std::fill(ws.ye[top].begin(), ws.ye[top].end(), -1);
    std::fill(ws.ze.begin(), ws.ze.end(), -1);
    const std::uint8_t* cb = ws.code[bot].data();
    const std::uint8_t* ct = ws.code[top].data();
    const std::uint8_t* rb = ws.row[bot].data();
    const std::uint8_t* rt = ws.row[top].data();
    std::int32_t* tables[5] = {ws.xe[bot].data(), ws.xe[top].data(), ws.ye[bot].data(), ws.ye[top].data(),
                               ws.ze.data()};

    for (int j = 0; j < cy; ++j) {
      // Four uniform rows with one code: no cell of this row has a surface.
      const std::uint8_t r = rb[j];
      if (r != kMixed && rb[j + 1] == r && rt[j] == r && rt[j + 1] == r) continue;
      const std::uint8_t* b0 = cb + std::size_t(j) * px;
      const std::uint8_t* b1 = b0 + px;
      const std::uint8_t* t0 = ct + std::size_t(j) * px;
      const std::uint8_t* t1 = t0 + px;
      for (int i = 0; i < cx; ++i) {
        const std::uint8_t c0 = b0[i], c1 = b0[i + 1], c2 = b1[i + 1], c3 = b1[i];
        const std::uint8_t c4 = t0[i], c5 = t0[i + 1], c6 = t1[i + 1], c7 = t1[i];
        if ((c0 | c1 | c2 | c3 | c4 | c5 | c6 | c7) & kUnknown) {
          const std::uint8_t cs8[8] = {c0, c1, c2, c3, c4, c5, c6, c7};
          bool any_below = false, any_above = false;
          for (std::uint8_t c : cs8) { any_below |= c == kBelow; any_above |= c == 0; }
          if (any_below && any_above) ++local.hole_cells;
          continue;
        }
        const int cs = c0 | c1 << 1 | c2 << 2 | c3 << 3 | c4 << 4 | c5 << 5 | c6 << 6 | c7 << 7;
        if (cs == 0 || cs == 255) continue;
        const McCase& mc = table.cases[std::size_t(cs)];
        ++local.active_cells;
        const int gi = box.lo[0] + i, gj = box.lo[1] + j;
        const int entry[5] = {j * cx + i, j * cx + i, j * px + i, j * px + i, j * px + i};
        for (int t = 0; t < 3 * mc.ntri; ++t) {
          const int e = mc.tri[std::size_t(t)];
          std::int32_t* slot = tables[edge_table[e]] + entry[edge_table[e]] + edge_delta[e];
          if (*slot < 0) {
            const int axis = edge_axis(e);
            const auto o = edge_origin(e);
            const int X = gi + o[0], Y = gj + o[1], Z = k + o[2];
            const std::size_t p0 = grid.index(X, Y, Z);
            // edge_vertex() without recovering coordinates from the index.
            const double tt = edge_t(values[p0], values[p0 + strides[axis]], iso);
            Vec3 x = grid.position(X, Y, Z);
            x[axis] += tt * grid.spacing[axis];
            *slot = std::int32_t(out.keys.size());
            out.keys.push_back(vertex_key(p0, axis));
            out.positions.push_back(to_f(x));
          }
          out.triangles.push_back(std::uint32_t(*slot));
        }
      }
    }
  }
  if (stats) stats->add(local);
}

namespace {

int slab_lo(int nz, int slabs, int s) { return int(std::int64_t(nz) * s / slabs); }

// Pass 1: each z slab of cells extracted on its own, into buf.parts[s].
void extract_slabs(const Grid& grid, const Classes& cls, float iso, int threads, int slabs, ExtractBuffers& buf) {
  const CellBox all = all_cells(grid);
  buf.parts.resize(std::size_t(slabs));
  buf.stats.assign(std::size_t(slabs), ExtractStats{});
  parallel_for(std::size_t(slabs), threads, [&](std::size_t s, int worker) {
    CellBox b = all;
    b.lo[2] = slab_lo(all.hi[2], slabs, int(s));
    b.hi[2] = slab_lo(all.hi[2], slabs, int(s) + 1);
    buf.parts[s].clear();
    extract_box(grid, cls, iso, b, buf.parts[s], buf.workspaces[std::size_t(worker)], &buf.stats[s]);
  });
}

// Pass 2: a vertex on an x/y edge of the plane between slabs s-1 and s may
// have been created by both. For each vertex of slab s: its index among the
// slab's own vertices, or (as ~local index) the vertex of slab s-1 it
// repeats. Vertices are created cell layer by cell layer, so the previous
// slab's plane vertices are found by scanning back from its end.
void find_shared_plane_vertices(const Grid& grid, int threads, int slabs, ExtractBuffers& buf) {
  const std::size_t layer = std::size_t(grid.dims[0]) * grid.dims[1];
  const int nz = all_cells(grid).hi[2];
  buf.local.resize(std::size_t(slabs));
  parallel_for(std::size_t(slabs), threads, [&](std::size_t s, int) {
    const Mesh& p = buf.parts[s];
    std::vector<std::int64_t>& own = buf.local[s];
    own.resize(p.keys.size());
    const std::size_t plane = std::size_t(slab_lo(nz, slabs, int(s)));
    std::unordered_map<std::uint64_t, std::uint32_t> prev;
    if (s > 0) {
      const Mesh& q = buf.parts[s - 1];
      for (std::size_t v = q.keys.size(); v-- > 0;) {
        if (key_point(q.keys[v]) / layer + 1 < plane) break;
        if (key_axis(q.keys[v]) != 2 && key_point(q.keys[v]) / layer == plane) prev.emplace(q.keys[v], std::uint32_t(v));
      }
    }
    std::int64_t n = 0;
    for (std::size_t v = 0; v < p.keys.size(); ++v) {
      auto it = prev.empty() || key_point(p.keys[v]) / layer != plane ? prev.end() : prev.find(p.keys[v]);
      own[v] = it == prev.end() ? n++ : ~std::int64_t(it->second);
    }
  });
}

// Pass 3: prefix sums give each slab its output offsets; every slab copies
// its own vertices and its triangles (indices remapped) into place in parallel.
void stitch_slabs(int threads, int slabs, const ExtractBuffers& buf, Mesh& result) {
  std::vector<std::size_t> vbase(std::size_t(slabs) + 1, 0), tbase(std::size_t(slabs) + 1, 0);
  for (int s = 0; s < slabs; ++s) {
    std::size_t own = 0;
    for (std::int64_t x : buf.local[std::size_t(s)]) own += x >= 0;
    vbase[std::size_t(s) + 1] = vbase[std::size_t(s)] + own;
    tbase[std::size_t(s) + 1] = tbase[std::size_t(s)] + buf.parts[std::size_t(s)].triangles.size();
  }
  result.keys.resize(vbase.back());
  result.positions.resize(vbase.back());
  result.triangles.resize(tbase.back());
  parallel_for(std::size_t(slabs), threads, [&](std::size_t s, int) {
    const Mesh& p = buf.parts[s];
    const auto& own = buf.local[s];
    auto final_index = [&](std::size_t v) -> std::uint32_t {
      const std::int64_t x = own[v];
      if (x >= 0) return std::uint32_t(vbase[s] + std::size_t(x));
      const std::size_t pv = std::size_t(~x);  // own vertex of slab s-1 (its top plane)
      return std::uint32_t(vbase[s - 1] + std::size_t(buf.local[s - 1][pv]));
    };
    for (std::size_t v = 0; v < p.keys.size(); ++v)
      if (own[v] >= 0) {
        result.keys[vbase[s] + std::size_t(own[v])] = p.keys[v];
        result.positions[vbase[s] + std::size_t(own[v])] = p.positions[v];
      }
    std::uint32_t* out = result.triangles.data() + tbase[s];
    for (std::size_t t = 0; t < p.triangles.size(); ++t) out[t] = final_index(p.triangles[t]);
  });
}

}  // namespace

void extract(const Grid& grid, const Classes& cls, float iso, int threads, Mesh& result, ExtractBuffers& buf,
             ExtractStats* stats) {
  result.clear();
  const CellBox all = all_cells(grid);
  if (all.empty()) return;
  const int nz = all.hi[2];
  const int slabs = threads <= 1 ? 1 : std::min(nz, threads * 4);
  buf.workspaces.resize(std::size_t(std::max(1, threads)));
  if (slabs == 1) {
    extract_box(grid, cls, iso, all, result, buf.workspaces[0], stats);
    return;
  }
  extract_slabs(grid, cls, iso, threads, slabs, buf);
  find_shared_plane_vertices(grid, threads, slabs, buf);
  stitch_slabs(threads, slabs, buf, result);
  if (stats)
    for (auto& st : buf.stats) stats->add(st);
}

Mesh extract(const Grid& grid, const Classes& cls, float iso, int threads, ExtractStats* stats) {
  Mesh m;
  ExtractBuffers buf;
  extract(grid, cls, iso, threads, m, buf, stats);
  return m;
}

}  // namespace iso
