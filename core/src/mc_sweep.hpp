// mc_sweep.hpp (private to core/src): the Marching Cubes sweep and the z-slab
// merge, shared by extract (marching_cubes.cpp) and extract_with_normals
// (extract_normals.cpp), which runs the same sweep with a per-cell visitor.
#pragma once
#include <algorithm>
#include <array>
#include <cstdint>
#include <type_traits>
#include <vector>

#include "isostream/huge_pages.hpp"
#include "isostream/marching_cubes.hpp"
#include "isostream/parallel.hpp"

namespace isostream::detail {

// Bits [q, q + 64) of a bit mask (zero past its end).
[[gnu::always_inline]] inline std::uint64_t bits_at(const std::uint64_t* W, std::size_t words, std::size_t q) {
  const std::size_t w = q >> 6;
  const unsigned s = unsigned(q & 63);
  std::uint64_t x = w < words ? W[w] >> s : 0;
  if (s && w + 1 < words) x |= W[w + 1] << (64 - s);
  return x;
}

// Bits [p0, p0 + n) of a bit mask as words: out[w] holds bits p0 + 64w ..
// p0 + 64w + 63 (zero past n), and out[nw] = 0 so a cell's "next point" bit
// can always be shifted in from the following word.
// (bits_at's realignment, without its end-of-mask test per word: this runs
// for every row of every layer the sweep reads, and the test made the sweep
// 1-4 % slower on the sphere.)
inline void load_row_bits(const std::vector<std::uint64_t>& mask, std::size_t p0, int n, std::uint64_t* out) {
  const int nw = (n + 63) / 64;
  const std::size_t w0 = p0 >> 6;
  const unsigned s = unsigned(p0 & 63);
  const std::uint64_t* W = mask.data();
  const std::size_t words = mask.size();
  for (int w = 0; w < nw; ++w) {
    const std::size_t at = w0 + std::size_t(w);
    std::uint64_t x = W[at] >> s;
    if (s && at + 1 < words) x |= W[at + 1] << (64 - s);
    out[w] = x;
  }
  if (n % 64) out[nw - 1] &= (std::uint64_t{1} << (n % 64)) - 1;
  out[nw] = 0;
}

// Known and below bits of every point row of one point layer of the box.
inline void load_layer_bits(const Grid& grid, const Classes& cls, const CellBox& b, int z, int row_words,
                     std::vector<std::uint64_t>& known, std::vector<std::uint64_t>& below) {
  const int px = b.hi[0] - b.lo[0] + 1, py = b.hi[1] - b.lo[1] + 1;
  for (int j = 0; j < py; ++j) {
    const std::size_t p0 = grid.index(b.lo[0], b.lo[1] + j, z);
    load_row_bits(cls.known.words(), p0, px, known.data() + std::size_t(j) * row_words);
    load_row_bits(cls.below.words(), p0, px, below.data() + std::size_t(j) * row_words);
  }
}

// Grid edges of the box's points whose ends are both known and of different
// classes: an upper bound on the vertices a sweep of the box creates (every
// cut edge not next to a cell with a surface is left out), from class words.
inline std::size_t count_cut_edges(const Grid& grid, const Classes& cls, const CellBox& b) {
  const int px = b.hi[0] - b.lo[0] + 1, py = b.hi[1] - b.lo[1] + 1, rw = (px + 63) / 64 + 1;
  std::vector<std::uint64_t> k[2], bl[2];
  for (int l = 0; l < 2; ++l) {
    k[l].resize(std::size_t(rw) * py);
    bl[l].resize(std::size_t(rw) * py);
  }
  std::size_t n = 0;
  const std::uint64_t last = px % 64 ? (std::uint64_t{1} << (px % 64)) - 1 : ~std::uint64_t{0};
  for (int z = b.lo[2]; z <= b.hi[2]; ++z) {
    const int cur = (z - b.lo[2]) & 1, prev = cur ^ 1;
    load_layer_bits(grid, cls, b, z, rw, k[cur], bl[cur]);
    for (int j = 0; j < py; ++j) {
      const std::uint64_t* K = &k[cur][std::size_t(j) * rw];
      const std::uint64_t* B = &bl[cur][std::size_t(j) * rw];
      for (int w = 0; w + 1 < rw; ++w) {
        const std::uint64_t mask = w + 2 == rw ? last : ~std::uint64_t{0};
        // x: point i and i + 1 of this row (the bit past the row's end is 0, so not known)
        const std::uint64_t k1 = (K[w] >> 1) | (K[w + 1] << 63), b1 = (B[w] >> 1) | (B[w + 1] << 63);
        if (const std::uint64_t x = K[w] & k1 & (B[w] ^ b1) & mask) n += std::size_t(__builtin_popcountll(x));
        if (j + 1 < py) {  // y: this row and the next
          const std::uint64_t* K2 = K + rw;
          const std::uint64_t* B2 = B + rw;
          if (const std::uint64_t y = K[w] & K2[w] & (B[w] ^ B2[w]) & mask) n += std::size_t(__builtin_popcountll(y));
        }
        if (z > b.lo[2]) {  // z: the layer below and this one
          const std::uint64_t* K0 = &k[prev][std::size_t(j) * rw];
          const std::uint64_t* B0 = &bl[prev][std::size_t(j) * rw];
          if (const std::uint64_t z2 = K[w] & K0[w] & (B[w] ^ B0[w]) & mask) n += std::size_t(__builtin_popcountll(z2));
        }
      }
    }
  }
  return n;
}

// The i in [0, n) whose bits a + i and a + off + i of the mask differ.
// Always inlined, so that count_cuts_popcnt below gets the popcnt
// instruction (the x86-64 baseline has none: __builtin_popcountll is then a
// library call per word).
[[gnu::always_inline]] inline std::size_t count_differing(const std::vector<std::uint64_t>& mask, std::size_t a,
                                                          std::size_t off, std::size_t n) {
  const std::uint64_t* W = mask.data();
  const std::size_t words = mask.size();
  std::size_t c = 0, i = 0;
  // Whole chunks while both streams' next words exist: the two shifts are
  // fixed, and (hi << 1) << (63 - s) is hi << (64 - s), and 0 when s = 0.
  const std::size_t wa = a >> 6, wb = (a + off) >> 6, b_end = std::max(wa, wb) + 1;
  const unsigned sa = unsigned(a & 63), sb = unsigned((a + off) & 63);
  if (sa == 0 && sb == 0) {  // both streams on word boundaries (rows of a multiple of 64 points)
    for (std::size_t k = 0; i + 64 <= n; i += 64, ++k) c += std::size_t(__builtin_popcountll(W[wa + k] ^ W[wb + k]));
  } else {
    for (std::size_t k = 0; i + 64 <= n && b_end + k < words; i += 64, ++k) {
      const std::uint64_t x = (W[wa + k] >> sa) | ((W[wa + k + 1] << 1) << (63 - sa));
      const std::uint64_t y = (W[wb + k] >> sb) | ((W[wb + k + 1] << 1) << (63 - sb));
      c += std::size_t(__builtin_popcountll(x ^ y));
    }
  }
  for (; i + 64 <= n; i += 64) c += std::size_t(__builtin_popcountll(bits_at(W, words, a + i) ^ bits_at(W, words, a + off + i)));
  if (i < n) {
    const std::uint64_t keep = (std::uint64_t{1} << (n - i)) - 1;
    c += std::size_t(__builtin_popcountll((bits_at(W, words, a + i) ^ bits_at(W, words, a + off + i)) & keep));
  }
  return c;
}

// count_cut_edges for the box of whole point layers z0..z1 of a grid whose
// points all have a class (cls.known all set): the cut edges are exactly
// the class changes between neighbouring points, counted with word XORs of
// the below bits shifted by 1, nx and nx * ny points. (The general count
// realigns every row into words first: 2-3 ms per 256^3 grid, against 0.8.)
[[gnu::always_inline]] inline std::size_t count_cuts_of_layers_body(const Grid& grid, const Classes& cls, int z0, int z1) {
  const std::vector<std::uint64_t>& b = cls.below.words();
  const std::size_t nx = std::size_t(grid.dims[0]), ny = std::size_t(grid.dims[1]), layer = nx * ny;
  const std::size_t first = std::size_t(z0) * layer, end = std::size_t(z1 + 1) * layer;
  std::size_t n = 0;
  // x: every point and the next, less the pairs that join one row's end to the next row's start.
  n += count_differing(b, first, 1, end - first - 1);
  const std::uint64_t* W = b.data();
  auto bit = [&](std::size_t p) { return (W[p >> 6] >> (p & 63)) & 1u; };
  for (std::size_t p = first + nx - 1; p + 1 < end; p += nx) n -= bit(p) ^ bit(p + 1);
  // y: within each layer, a point and the one a row on.
  for (std::size_t z = first; z < end; z += layer) n += count_differing(b, z, nx, layer - nx);
  // z: a point and the one a layer on.
  if (z1 > z0) n += count_differing(b, first, layer, end - first - layer);
  return n;
}

__attribute__((target("popcnt"))) inline std::size_t count_cuts_popcnt(const Grid& grid, const Classes& cls, int z0, int z1) {
  return count_cuts_of_layers_body(grid, cls, z0, z1);
}

inline std::size_t count_cuts_of_layers(const Grid& grid, const Classes& cls, int z0, int z1) {
  static const bool popcnt = __builtin_cpu_supports("popcnt");
  return popcnt ? count_cuts_popcnt(grid, cls, z0, z1) : count_cuts_of_layers_body(grid, cls, z0, z1);
}

// Before a sweep into an empty mesh with no capacity (fresh memory), its
// arrays are reserved from the cut-edge count, so they are neither copied
// on growth nor touched twice; a closed surface has about two triangles per
// vertex. A warm mesh keeps the capacity of its last use.
// Returns the count, or 0 when nothing was reserved.
inline std::size_t reserve_for_sweep(const Grid& grid, const Classes& cls, const CellBox& b, Mesh& out, bool normals) {
  if (out.keys.capacity() != 0) return 0;
  const bool layers = b.lo[0] == 0 && b.lo[1] == 0 && b.hi[0] + 1 == grid.dims[0] && b.hi[1] + 1 == grid.dims[1];
  const std::size_t v = layers && cls.known.all_set(0, grid.size()) ? count_cuts_of_layers(grid, cls, b.lo[2], b.hi[2])
                                                                    : count_cut_edges(grid, cls, b);
  reserve_advised(out.keys, v);
  reserve_advised(out.positions, v);
  if (normals) reserve_advised(out.normals, v);
  reserve_advised(out.triangles, 6 * v + 64);
  return v;
}

// A Marching Cubes case as the sweep reads it: its triangles, and its cut
// edges in the order the triangles first use them (the order in which a
// cell creates its new vertices). Every cut edge is used by a triangle
// (test_mc_table, VerticesAreExactlyTheIntersectedEdges), so `order` lists
// all of them. 29 bytes, without McCase's per-edge tetrahedron choices.
struct SweepCase {
  std::uint8_t ntri = 0, nedges = 0;
  std::array<std::int8_t, 15> tri{};
  std::array<std::int8_t, 12> order{};
};

inline std::array<SweepCase, 256> build_sweep_cases() {
  std::array<SweepCase, 256> out{};
  const McTable& table = mc_table();
  for (std::size_t cs = 0; cs < 256; ++cs) {
    const McCase& mc = table.cases[cs];
    SweepCase& sc = out[cs];
    sc.ntri = mc.ntri;
    sc.tri = mc.tri;
    unsigned seen = 0;
    for (int t = 0; t < 3 * mc.ntri; ++t) {
      const int e = mc.tri[std::size_t(t)];
      if (seen >> e & 1u) continue;
      seen |= 1u << e;
      sc.order[sc.nedges++] = std::int8_t(e);
    }
  }
  return out;
}

inline const std::array<SweepCase, 256>& sweep_cases() {
  static const std::array<SweepCase, 256> cases = build_sweep_cases();
  return cases;
}

// Prefetches what cell row j + 1 will read that row j has not, over the x
// range of the cells with a surface in word w of row j (a surface moves
// little from one row to the next): the values of point row j + 2 in layers
// k and k + 1 (corners) and, when vertices get gradients (kGradients), of
// row j + 3 there and row j + 2 in layers k - 1 and k + 2; and the id-table
// rows the next cell row starts to use. On a 256^3 grid each of these rows
// lies in another 256 KB layer, and with a few cells per row the hardware
// prefetchers see no stream: without this every first touch of a row
// waited on memory.
// Always inlined: a separate function doing nothing but prefetches is
// "pure" to GCC, which then drops the call.
template <bool kGradients>
[[gnu::always_inline]] inline void prefetch_next_cell_row(const Grid& grid, const CellBox& box, std::int32_t* const* tables, int k, int j,
                                   int w, std::uint64_t mixed) {
  const int cx = box.hi[0] - box.lo[0], px = cx + 1;
  const int first = std::max(0, w * 64 + __builtin_ctzll(mixed) - 1);
  const int last = std::min(cx, w * 64 + 63 - __builtin_clzll(mixed) + 2);  // a point index, <= cx
  auto lines = [](const void* from, const void* to) __attribute__((always_inline)) {
    for (const char* c = static_cast<const char*>(from); c < static_cast<const char*>(to); c += 64) __builtin_prefetch(c);
    __builtin_prefetch(to);
  };
  const float* values = grid.values.data();
  const int x0 = box.lo[0] + first, x1 = box.lo[0] + last, y = box.lo[1] + j;
  auto row = [&](int dy, int z) __attribute__((always_inline)) {
    if (z >= 0 && z < grid.dims[2] && y + dy < grid.dims[1]) lines(values + grid.index(x0, y + dy, z), values + grid.index(x1, y + dy, z));
  };
  row(2, k);
  row(2, k + 1);
  if constexpr (kGradients) {
    row(3, k);
    row(3, k + 1);
    row(2, k - 1);
    row(2, k + 2);
  }
  // x tables: cx per row, rows j + 2; y tables: px per row, row j + 1; z table: px per row, row j + 2.
  const int xl = std::min(last, cx - 1);
  lines(tables[0] + (j + 2) * cx + first, tables[0] + (j + 2) * cx + xl);
  lines(tables[1] + (j + 2) * cx + first, tables[1] + (j + 2) * cx + xl);
  lines(tables[2] + (j + 1) * px + first, tables[2] + (j + 1) * px + last);
  lines(tables[3] + (j + 1) * px + first, tables[3] + (j + 1) * px + last);
  lines(tables[4] + (j + 2) * px + first, tables[4] + (j + 2) * px + last);
}

// Whether visitor V reads the rows around a vertex's endpoints that
// central differences read (prefetch_next_cell_row's kGradients): its
// kGradientRows if it says, else whether it visits vertices.
template <class V>
constexpr bool reads_gradient_rows() {
  if constexpr (requires { V::kGradientRows; }) return V::kGradientRows;
  else return V::kVertices;
}

// A visitor that wants nothing: plain extraction.
struct NoCellVisitor {
  static constexpr bool kCells = false, kVertices = false;
};

// The sweep of extract_box (see marching_cubes.cpp's header comment), with a
// visitor v. If V::kVertices, v.vertex(X, Y, Z, axis, p0, t) is called as
// each vertex is created (its key and position already appended to `out`),
// with the lower endpoint's coordinates and the interpolation parameter. If
// V::kCells, after each cell with a surface has added its triangles,
// v(X, Y, Z, case, vid) is called with the cell's minimum corner, its case
// and vid[e] = the vertex id on every cut local edge e (the others are not
// written), so per-cell terms can be accumulated while the cell's samples
// are in cache.
template <class OnCell>
void sweep_cells(const Grid& grid, const Classes& cls, float iso, CellBox box, Mesh& out, ExtractWorkspace& ws,
                 ExtractStats* stats, OnCell&& on_cell) {
  constexpr bool kVisit = std::decay_t<OnCell>::kCells;
  constexpr bool kVertices = std::decay_t<OnCell>::kVertices;
  constexpr bool kGradientRows = reads_gradient_rows<std::decay_t<OnCell>>();
  box = clamp_cells(grid, box);
  if (box.empty()) return;
  const SweepCase* const sweep = sweep_cases().data();
  const int cx = box.hi[0] - box.lo[0], cy = box.hi[1] - box.lo[1];
  const int px = cx + 1, py = cy + 1;
  // Point rows as bit words (+1 zero word each); cells of a row as words.
  const int row_words = (px + 63) / 64 + 1, cell_words = (cx + 63) / 64;
  const std::uint64_t last_cells =
      cx % 64 ? (std::uint64_t{1} << (cx % 64)) - 1 : ~std::uint64_t{0};
  for (int l = 0; l < 2; ++l) {
    ws.known[l].resize(std::size_t(row_words) * py);
    ws.below[l].resize(std::size_t(row_words) * py);
    ws.xe[l].assign(std::size_t(cx) * py, -1);
    ws.ye[l].assign(std::size_t(px) * cy, -1);
  }
  ws.ze.assign(std::size_t(px) * py, -1);
  load_layer_bits(grid, cls, box, box.lo[2], row_words, ws.known[0], ws.below[0]);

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
  // Per local edge: its lower endpoint's offset from the cell's first corner, as a point index.
  std::size_t point_delta[12];
  for (int e = 0; e < 12; ++e) {
    const auto o = edge_origin(e);
    point_delta[e] = std::size_t(o[0]) * strides[0] + std::size_t(o[1]) * strides[1] + std::size_t(o[2]) * strides[2];
  }

  ExtractStats local;
  // The id tables are not cleared between layers. Ids grow as vertices are
  // created, so an entry is current exactly when it is at least the first id
  // its table can hold now: the bottom x/y tables hold point layer k, written
  // from cell layer k - 1 on; the top ones and the z table are written from
  // cell layer k on. Anything older is below that layer's first id (-1, the
  // initial value, is below every id). This removes the clear of every row
  // a layer wrote, and its bookkeeping; the 4-8 % it measured came from two
  // copies of this file in one program, a method whose margin is wider
  // (docs/PERFORMANCE.md, "Copies of one function").
  // The next vertex's id: out.keys.size(), kept in a register (the sweep alone appends to out.keys).
  std::int32_t next_id = std::int32_t(out.keys.size());
  std::int32_t layer_first = next_id, previous_first = layer_first;
  for (int k = box.lo[2]; k < box.hi[2]; ++k) {
    const int bot = (k - box.lo[2]) & 1, top = bot ^ 1;
    load_layer_bits(grid, cls, box, k + 1, row_words, ws.known[top], ws.below[top]);
    previous_first = layer_first;
    layer_first = next_id;
    std::int32_t* tables[5] = {ws.xe[bot].data(), ws.xe[top].data(), ws.ye[bot].data(), ws.ye[top].data(),
                               ws.ze.data()};
    const std::int32_t current[5] = {previous_first, layer_first, previous_first, layer_first, layer_first};

    for (int j = 0; j < cy; ++j) {
      // The four point rows around cell row j: bottom j, j+1, top j, j+1.
      const std::uint64_t* K[4] = {&ws.known[bot][std::size_t(j) * row_words],
                                   &ws.known[bot][std::size_t(j + 1) * row_words],
                                   &ws.known[top][std::size_t(j) * row_words],
                                   &ws.known[top][std::size_t(j + 1) * row_words]};
      const std::uint64_t* Bl[4] = {&ws.below[bot][std::size_t(j) * row_words],
                                    &ws.below[bot][std::size_t(j + 1) * row_words],
                                    &ws.below[top][std::size_t(j) * row_words],
                                    &ws.below[top][std::size_t(j + 1) * row_words]};
      const std::size_t row_point = grid.index(box.lo[0], box.lo[1] + j, k);  // the row's first cell's first corner
      for (int w = 0; w < cell_words; ++w) {
        // Bit i of a word is cell 64w + i; its corners are points i and i+1
        // of the four rows ("0" and "1" below).
        std::uint64_t b0[4], b1[4], all_known = ~std::uint64_t{0}, any_below = 0, any_above = 0;
        for (int r = 0; r < 4; ++r) {
          const std::uint64_t k0 = K[r][w], k1 = (K[r][w] >> 1) | (K[r][w + 1] << 63);
          b0[r] = Bl[r][w] & k0;
          b1[r] = ((Bl[r][w] >> 1) | (Bl[r][w + 1] << 63)) & k1;
          all_known &= k0 & k1;
          any_below |= b0[r] | b1[r];
          any_above |= (k0 & ~b0[r]) | (k1 & ~b1[r]);
        }
        std::uint64_t mixed = any_below & any_above;
        if (w == cell_words - 1) mixed &= last_cells;
        if (!mixed) continue;
        if (j + 3 < py) prefetch_next_cell_row<kGradientRows>(grid, box, tables, k, j, w, mixed);
        // An unknown corner while the known corners disagree: a hole.
        // (Tested first: without -mpopcnt, which the x86-64 baseline lacks,
        // popcount is a library call, and most words have no hole.)
        if (const std::uint64_t holes = mixed & ~all_known) local.hole_cells += std::size_t(__builtin_popcountll(holes));
        std::uint64_t active = mixed & all_known;
        for (; active; active &= active - 1) {
          const int bit = __builtin_ctzll(active), i = w * 64 + bit;
          auto at = [bit](const std::uint64_t* x, int r) { return int((x[r] >> bit) & 1u); };
          const int cs = at(b0, 0) | at(b1, 0) << 1 | at(b1, 1) << 2 | at(b0, 1) << 3 | at(b0, 2) << 4 |
                         at(b1, 2) << 5 | at(b1, 3) << 6 | at(b0, 3) << 7;
          const SweepCase& sc = sweep[std::size_t(cs)];
          ++local.active_cells;
          const int gi = box.lo[0] + i, gj = box.lo[1] + j;
          const std::size_t cell_point = row_point + std::size_t(i);
          // Each table's entry for this cell; an edge's slot is at a fixed
          // offset from its table's entry.
          std::int32_t* const base[5] = {tables[0] + (j * cx + i), tables[1] + (j * cx + i), tables[2] + (j * px + i),
                                         tables[3] + (j * px + i), tables[4] + (j * px + i)};
          // The cut edges in the order the triangles first use them, so the
          // vertices are created in the order of the definition; then the
          // triangles from the cell's vertex ids (a branch per cut edge, not
          // one per triangle corner).
          std::int32_t vid[12];
          for (int q = 0; q < sc.nedges; ++q) {
            const int e = sc.order[q];
            std::int32_t* slot = base[edge_table[e]] + edge_delta[e];
            std::int32_t id = *slot;
            if (id < current[edge_table[e]]) {
              const int axis = edge_axis(e);
              const auto o = edge_origin(e);
              const int X = gi + o[0], Y = gj + o[1], Z = k + o[2];
              const std::size_t p0 = cell_point + point_delta[e];  // grid.index(X, Y, Z)
              // edge_vertex() without recovering coordinates from the index,
              // and with the axis chosen by selects: a Vec3 written through a
              // run-time axis index and then read whole stalls on store
              // forwarding. Same operations, so the same bits.
              const double tt = edge_t(values[p0], values[p0 + strides[axis]], iso);
              const Vec3 x = grid.position(X, Y, Z);
              const double d = tt * grid.spacing[std::size_t(axis)];
              id = next_id++;
              *slot = id;
              out.keys.push_back(vertex_key(p0, axis));
              out.positions.push_back({float(axis == 0 ? x.x + d : x.x), float(axis == 1 ? x.y + d : x.y),
                                       float(axis == 2 ? x.z + d : x.z)});
              if constexpr (kVertices) on_cell.vertex(X, Y, Z, axis, p0, tt);
            }
            vid[e] = id;
          }
          for (int t = 0; t < 3 * sc.ntri; ++t) out.triangles.push_back(std::uint32_t(vid[sc.tri[std::size_t(t)]]));
          if constexpr (kVisit) on_cell(gi, gj, k, cs, vid);
        }
      }
    }
  }
  if (stats) stats->add(local);
}

inline int slab_lo(int nz, int slabs, int s) { return int(std::int64_t(nz) * s / slabs); }

// Pass 1: each z slab of cells extracted on its own, into buf.parts[s].
// visitor_for(s, worker, box) gives slab s (the cells in `box`, swept on
// `worker`) its cell visitor, after buf.parts[s] was cleared and reserved
// (with room for normals when `normals`).
template <class VisitorFor>
void extract_slabs(const Grid& grid, const Classes& cls, float iso, int threads, int slabs, ExtractBuffers& buf,
                   bool normals, VisitorFor&& visitor_for) {
  const CellBox all = all_cells(grid);
  buf.parts.resize(std::size_t(slabs));
  buf.stats.assign(std::size_t(slabs), ExtractStats{});
  parallel_for(std::size_t(slabs), threads, [&](std::size_t s, int worker) {
    CellBox b = all;
    b.lo[2] = slab_lo(all.hi[2], slabs, int(s));
    b.hi[2] = slab_lo(all.hi[2], slabs, int(s) + 1);
    buf.parts[s].clear();
    reserve_for_sweep(grid, cls, b, buf.parts[s], normals);
    sweep_cells(grid, cls, iso, b, buf.parts[s], buf.workspaces[std::size_t(worker)], &buf.stats[s],
                visitor_for(s, worker, b));
  });
}

// Pass 2: a vertex on an x/y edge of the plane between slabs s-1 and s may
// have been created by both. For each vertex of slab s: its index among the
// slab's own vertices, or (as ~local index) the vertex of slab s-1 it
// repeats. Vertices are created cell layer by cell layer, so the previous
// slab's plane vertices are found by scanning back from its end. They are
// looked up in a dense table of the plane's x and y edges (one per worker,
// reset entry by entry after use): a hash map here cost a tenth of a
// two-thread extraction, allocating a node per plane vertex.
// Only the slab's first vertices can be shared, so local[s] covers those
// (buf.ownership[s].split of them) and the rest follow by a shift: no
// per-vertex table to write and read back for the bulk of the slab.
inline void find_shared_plane_vertices(const Grid& grid, int threads, int slabs, ExtractBuffers& buf) {
  const std::size_t layer = std::size_t(grid.dims[0]) * grid.dims[1];
  const int nz = all_cells(grid).hi[2];
  buf.local.resize(std::size_t(slabs));
  buf.ownership.assign(std::size_t(slabs), ExtractBuffers::SlabOwnership{});
  buf.plane_ids.resize(std::size_t(std::max(1, threads)));
  parallel_for(std::size_t(slabs), threads, [&](std::size_t s, int worker) {
    const Mesh& p = buf.parts[s];
    std::vector<std::int64_t>& own = buf.local[s];
    own.clear();
    const std::size_t plane = std::size_t(slab_lo(nz, slabs, int(s)));
    std::vector<std::int32_t>& ids = buf.plane_ids[std::size_t(worker)];
    if (ids.size() != 2 * layer) ids.assign(2 * layer, -1);
    // Table slot of an x or y edge on the plane: 2 * (point in its layer) + axis.
    auto slot = [&](std::uint64_t key) { return 2 * (key_point(key) - plane * layer) + std::size_t(key_axis(key)); };
    std::size_t first = 0, last = 0;  // the previous slab's vertices [first, last) on the plane's layers
    if (s > 0) {
      const Mesh& q = buf.parts[s - 1];
      last = q.keys.size();
      first = last;
      for (std::size_t v = q.keys.size(); v-- > 0; first = v) {
        if (key_point(q.keys[v]) / layer + 1 < plane) break;
        if (key_axis(q.keys[v]) != 2 && key_point(q.keys[v]) / layer == plane) ids[slot(q.keys[v])] = std::int32_t(v);
      }
    }
    // Only the slab's first cell layer creates vertices on its bottom plane,
    // and it creates none beyond point layer plane + 1: the search stops at
    // the first vertex of layer plane + 2, after about one layer of vertices.
    std::int64_t n = 0;
    std::size_t v = 0;
    if (first < last)
      for (; v < p.keys.size(); ++v) {
        const std::uint64_t key = p.keys[v];
        const std::size_t z = key_point(key) / layer;
        if (z >= plane + 2) break;
        const std::int32_t match = z == plane && key_axis(key) != 2 ? ids[slot(key)] : -1;
        own.push_back(match < 0 ? n++ : ~std::int64_t(match));
      }
    buf.ownership[s] = {v, v - std::size_t(n)};
    if (s > 0) {
      const Mesh& q = buf.parts[s - 1];
      for (std::size_t u = first; u < last; ++u)
        if (key_axis(q.keys[u]) != 2 && key_point(q.keys[u]) / layer == plane) ids[slot(q.keys[u])] = -1;
    }
  });
}

// Vertex v of slab s: its own index there (>= 0), or ~(its vertex in slab s-1).
inline std::int64_t own_index(const ExtractBuffers& buf, std::size_t s, std::size_t v) {
  const ExtractBuffers::SlabOwnership& o = buf.ownership[s];
  return v < o.split ? buf.local[s][v] : std::int64_t(v - o.shift);
}

// Pass 3: prefix sums give each slab its output offsets; every slab copies
// its own vertices and its triangles (indices remapped) into place in parallel.
// `result` is not cleared first: its arrays are resized, each on its own
// thread, so a warm result that already has the size is not zero-filled
// again, and a fresh one is first touched on two threads (every element is
// then overwritten). Normals are carried when every slab computed them in
// its sweep, sized (for the caller to fill) when `size_normals`, else
// dropped; flags are dropped. Returns each slab's first output vertex (and
// the total, last).
inline std::vector<std::size_t> stitch_slabs(int threads, int slabs, const ExtractBuffers& buf, Mesh& result,
                                             bool size_normals = false) {
  std::vector<std::size_t> vbase(std::size_t(slabs) + 1, 0), tbase(std::size_t(slabs) + 1, 0);
  for (std::size_t s = 0; s < std::size_t(slabs); ++s) {
    vbase[s + 1] = vbase[s] + buf.parts[s].keys.size() - buf.ownership[s].shift;  // all but the shared ones
    tbase[s + 1] = tbase[s] + buf.parts[s].triangles.size();
  }
  bool normals = true;
  for (const Mesh& p : buf.parts) normals &= p.normals.size() == p.keys.size();
  const std::size_t nv = vbase.back();
  result.flags.clear();
  if (!normals && !size_normals) result.normals.clear();
  parallel_for(2, threads, [&](std::size_t a, int) {
    if (a == 0) {
      reserve_advised(result.triangles, tbase.back());
      result.triangles.resize(tbase.back());
    } else {
      reserve_advised(result.keys, nv);
      reserve_advised(result.positions, nv);
      result.keys.resize(nv);
      result.positions.resize(nv);
      if (normals || size_normals) {
        reserve_advised(result.normals, nv);
        result.normals.resize(nv);
      }
    }
  });
  parallel_for(std::size_t(slabs), threads, [&](std::size_t s, int) {
    const Mesh& p = buf.parts[s];
    const auto& own = buf.local[s];
    const ExtractBuffers::SlabOwnership& o = buf.ownership[s];
    auto final_index = [&](std::size_t v) -> std::uint32_t {
      if (v >= o.split) return std::uint32_t(vbase[s] + v - o.shift);
      const std::int64_t x = own[v];
      if (x >= 0) return std::uint32_t(vbase[s] + std::size_t(x));
      const std::size_t pv = std::size_t(~x);  // own vertex of slab s-1 (its top plane)
      return std::uint32_t(vbase[s - 1] + std::size_t(own_index(buf, s - 1, pv)));
    };
    for (std::size_t v = 0; v < o.split; ++v)
      if (own[v] >= 0) {
        result.keys[vbase[s] + std::size_t(own[v])] = p.keys[v];
        result.positions[vbase[s] + std::size_t(own[v])] = p.positions[v];
        if (normals) result.normals[vbase[s] + std::size_t(own[v])] = p.normals[v];
      }
    // The rest in one block each.
    const std::size_t tail = p.keys.size() - o.split, to = vbase[s] + o.split - o.shift;
    std::copy_n(p.keys.begin() + std::ptrdiff_t(o.split), tail, result.keys.begin() + std::ptrdiff_t(to));
    std::copy_n(p.positions.begin() + std::ptrdiff_t(o.split), tail, result.positions.begin() + std::ptrdiff_t(to));
    if (normals) std::copy_n(p.normals.begin() + std::ptrdiff_t(o.split), tail, result.normals.begin() + std::ptrdiff_t(to));
    std::uint32_t* out = result.triangles.data() + tbase[s];
    for (std::size_t t = 0; t < p.triangles.size(); ++t) out[t] = final_index(p.triangles[t]);
  });
  return vbase;
}

// Slabs for `threads` workers: several per worker so uneven surfaces balance.
inline int slab_count(int threads, int nz) { return threads <= 1 ? 1 : std::min(nz, threads * 4); }

}  // namespace isostream::detail
