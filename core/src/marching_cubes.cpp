// marching_cubes.cpp: cell-layer sweep with rolling per-layer edge tables.
// Each cell layer reads two point layers of classification codes; vertex ids
// for the x/y edges of both point layers and the z edges between them live in
// flat arrays reused across layers, so no per-vertex allocation happens.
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
  for (int i = 0; i < kRotationClasses; ++i) class_cells[i] += o.class_cells[i];
}

namespace {

constexpr std::uint8_t kBelow = 1, kUnknown = 2;

void fill_codes(const Grid& grid, const Classes& cls, const CellBox& b, int z,
                std::vector<std::uint8_t>& code) {
  const int px = b.hi[0] - b.lo[0] + 1, py = b.hi[1] - b.lo[1] + 1;
  for (int j = 0; j < py; ++j) {
    std::size_t p = grid.index(b.lo[0], b.lo[1] + j, z);
    std::uint8_t* row = code.data() + std::size_t(j) * px;
    for (int i = 0; i < px; ++i, ++p)
      row[i] = cls.known.get(p) ? (cls.below.get(p) ? kBelow : 0) : kUnknown;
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
    ws.xe[l].resize(std::size_t(cx) * py);
    ws.ye[l].resize(std::size_t(px) * cy);
  }
  ws.ze.resize(std::size_t(px) * py);
  fill_codes(grid, cls, box, box.lo[2], ws.code[0]);
  std::fill(ws.xe[0].begin(), ws.xe[0].end(), -1);
  std::fill(ws.ye[0].begin(), ws.ye[0].end(), -1);

  ExtractStats local;
  // Corner c of cell (i, j) in code layer kCorner[c][2] at offset:
  std::array<int, 8> corner_off{};
  for (int c = 0; c < 8; ++c) corner_off[c] = kCorner[c][1] * px + kCorner[c][0];

  for (int k = box.lo[2]; k < box.hi[2]; ++k) {
    const int bot = (k - box.lo[2]) & 1, top = bot ^ 1;
    fill_codes(grid, cls, box, k + 1, ws.code[top]);
    std::fill(ws.xe[top].begin(), ws.xe[top].end(), -1);
    std::fill(ws.ye[top].begin(), ws.ye[top].end(), -1);
    std::fill(ws.ze.begin(), ws.ze.end(), -1);
    const std::uint8_t* cb = ws.code[bot].data();
    const std::uint8_t* ct = ws.code[top].data();

    for (int j = 0; j < cy; ++j) {
      for (int i = 0; i < cx; ++i) {
        const int base = j * px + i;
        std::uint8_t all = 0, any_below = 0, any_above = 0;
        int cs = 0;
        for (int c = 0; c < 8; ++c) {
          const std::uint8_t v = (c < 4 ? cb : ct)[base + corner_off[c]];
          all |= v;
          cs |= (v & kBelow) << c;
          any_below |= (v == kBelow);
          any_above |= (v == 0);
        }
        if (all & kUnknown) {
          if (any_below && any_above) ++local.hole_cells;
          continue;
        }
        if (cs == 0 || cs == 255) continue;
        const McCase& mc = table.cases[cs];
        ++local.active_cells;
        ++local.class_cells[mc.rotation_class];
        const int gi = box.lo[0] + i, gj = box.lo[1] + j;
        for (int t = 0; t < 3 * mc.ntri; ++t) {
          const int e = mc.tri[t];
          const int axis = edge_axis(e);
          const auto o = edge_origin(e);
          std::int32_t* slot;
          if (axis == 0) slot = &ws.xe[o[2] ? top : bot][std::size_t(j + o[1]) * cx + i];
          else if (axis == 1) slot = &ws.ye[o[2] ? top : bot][std::size_t(j) * px + i + o[0]];
          else slot = &ws.ze[std::size_t(j + o[1]) * px + i + o[0]];
          if (*slot < 0) {
            const std::size_t p0 = grid.index(gi + o[0], gj + o[1], k + o[2]);
            *slot = std::int32_t(out.keys.size());
            out.keys.push_back(vertex_key(p0, axis));
            out.positions.push_back(to_f(edge_vertex(grid, p0, axis, iso)));
          }
          out.triangles.push_back(std::uint32_t(*slot));
        }
      }
    }
  }
  if (stats) stats->add(local);
}

Mesh extract(const Grid& grid, const Classes& cls, float iso, int threads, ExtractStats* stats) {
  const CellBox all = all_cells(grid);
  Mesh result;
  if (all.empty()) return result;
  const int nz = all.hi[2];
  const int slabs = threads <= 1 ? 1 : std::min(nz, threads * 4);
  std::vector<Mesh> parts(static_cast<std::size_t>(slabs));
  std::vector<ExtractStats> part_stats(static_cast<std::size_t>(slabs));
  std::vector<ExtractWorkspace> ws(static_cast<std::size_t>(std::max(1, threads)));
  auto slab_lo = [&](int s) { return int(std::int64_t(nz) * s / slabs); };
  parallel_for(std::size_t(slabs), threads, [&](std::size_t s, int worker) {
    CellBox b = all;
    b.lo[2] = slab_lo(int(s));
    b.hi[2] = slab_lo(int(s) + 1);
    extract_box(grid, cls, iso, b, parts[s], ws[std::size_t(worker)], &part_stats[s]);
  });
  if (slabs == 1) {
    result = std::move(parts[0]);
  } else {
    // Only x/y edges on the plane shared by two adjacent slabs can repeat.
    std::size_t nv = 0, nt = 0;
    for (auto& p : parts) { nv += p.keys.size(); nt += p.triangles.size(); }
    result.keys.reserve(nv);
    result.positions.reserve(nv);
    result.triangles.reserve(nt);
    const std::size_t layer = std::size_t(grid.dims[0]) * grid.dims[1];
    std::unordered_map<std::uint64_t, std::uint32_t> shared;
    std::vector<std::uint32_t> remap, prev_remap;
    for (int s = 0; s < slabs; ++s) {
      const Mesh& p = parts[std::size_t(s)];
      const std::size_t plane = std::size_t(slab_lo(s));
      shared.clear();
      if (s > 0) {
        const Mesh& q = parts[std::size_t(s - 1)];
        for (std::size_t v = 0; v < q.keys.size(); ++v)
          if (key_axis(q.keys[v]) != 2 && key_point(q.keys[v]) / layer == plane)
            shared.emplace(q.keys[v], prev_remap[v]);
      }
      remap.resize(p.keys.size());
      for (std::size_t v = 0; v < p.keys.size(); ++v) {
        auto it = shared.empty() ? shared.end() : shared.find(p.keys[v]);
        if (it != shared.end()) { remap[v] = it->second; continue; }
        remap[v] = std::uint32_t(result.keys.size());
        result.keys.push_back(p.keys[v]);
        result.positions.push_back(p.positions[v]);
      }
      for (std::uint32_t v : p.triangles) result.triangles.push_back(remap[v]);
      std::swap(remap, prev_remap);
    }
  }
  if (stats)
    for (auto& s : part_stats) stats->add(s);
  return result;
}

}  // namespace iso
