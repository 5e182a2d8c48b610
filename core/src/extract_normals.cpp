// extract_normals.cpp: Marching Cubes with the normals computed in the
// extraction sweep (see extract_normals.hpp): the drivers. Each estimator's
// in-sweep form (its cell visitor) sits beside its per-cell rule in its own
// header: spline.hpp (spline, edge-trilinear), lsn.hpp (LSN), gradients.hpp
// (central, auto); what they share is sweep_terms.hpp.
#include "isostream/extract_normals.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include "gradients.hpp"
#include "lsn.hpp"
#include "spline.hpp"
#include "sweep_terms.hpp"

namespace isostream {

void CellTermSums::resize(std::size_t n) {
  below.resize(n);
  above.resize(n);
  n_below.resize(n);
  n_above.resize(n);
  undefined.resize(n);
  if (counts_cells) seen.resize(n);
}

void CellTermSums::reserve(std::size_t n) {
  reserve_advised(below, n);
  reserve_advised(above, n);
  n_below.reserve(n);
  n_above.reserve(n);
  undefined.reserve(n);
  if (counts_cells) seen.reserve(n);
}

namespace {
bool cell_terms(const NormalOptions& opt) {
  return opt.method == Estimator::Spline || opt.method == Estimator::EdgeTrilinear || opt.method == Estimator::Lsn;
}
}  // namespace

namespace {

// Central and auto: the sweep computes every vertex's normal as it creates
// the vertex (PointGradientNormals); slabs are merged with their normals.
void point_gradient_normals(const Grid& grid, const Classes& cls, float iso, const NormalOptions& opt, int threads,
                            Mesh& out, ExtractNormalsBuffers& buffers, ExtractStats* extract_stats,
                            NormalStats* normal_stats) {
  const CellBox all = all_cells(grid);
  ExtractBuffers& eb = buffers.extract;
  const int slabs = all.empty() ? 1 : detail::slab_count(threads, all.hi[2]);
  const int workers = std::max(1, threads);
  eb.workspaces.resize(std::size_t(workers));
  buffers.point_gradients.resize(std::size_t(workers));
  // Each slab counts into its own lines (cache_line.hpp): the visitor adds to
  // them per vertex, while the next slab's worker adds to its own.
  std::vector<OwnLines<NormalStats>> part_stats(static_cast<std::size_t>(slabs));
  std::vector<OwnLines<std::vector<std::uint8_t>>> marks(normal_stats ? std::size_t(slabs) : 0);
  auto visitor = [&](std::size_t s, int worker, const CellBox& box, Mesh& mesh) {
    return point_gradient_visitor(grid, cls, iso, opt, box, mesh, buffers.point_gradients[std::size_t(worker)],
                                  normal_stats ? &part_stats[s] : nullptr, normal_stats ? &marks[s] : nullptr);
  };
  if (slabs == 1) {
    out.clear();
    if (all.empty()) return;
    detail::reserve_for_sweep(grid, cls, all, out, true);
    detail::sweep_cells(grid, cls, iso, all, out, eb.workspaces[0], extract_stats, visitor(0, 0, all, out));
  } else {
    detail::extract_slabs(grid, cls, iso, threads, slabs, eb, true, [&](std::size_t s, int worker, const CellBox& b) {
      return visitor(s, worker, b, eb.parts[s]);
    });
    detail::find_shared_plane_vertices(grid, threads, slabs, eb);
    detail::stitch_slabs(threads, slabs, eb, out);  // carries the normals
    if (extract_stats)
      for (const ExtractStats& s : eb.stats) extract_stats->add(s);
  }
  if (normal_stats) {
    // A vertex two slabs share was estimated by both; count it once.
    NormalStats total;
    for (const NormalStats& s : part_stats) total.add(s);
    if (slabs > 1)
      for (std::size_t s = 1; s < std::size_t(slabs); ++s)
        for (std::size_t v = 0; v < eb.ownership[s].split; ++v)  // shared vertices are among the first
          if (eb.local[s][v] < 0) {
            --total.vertices;
            total.undefined -= marks[s][v] & 1u;
            total.spline_terms -= marks[s][v] >> 1;
          }
    normal_stats->add(total);
  }
}

}  // namespace

namespace {

// Spline and edge-trilinear on a grid whose samples all have values: the
// sweep's last cell around each edge computes the vertex's normal from its
// cells' choices (SplineLastCell); the pending vertices are finished after
// the slabs' choices are merged, and the slabs are stitched with their normals.
template <bool Scaled>
void last_cell_spline_normals(const Grid& grid, const Classes& cls, float iso, const NormalOptions& opt, int threads,
                              Mesh& out, ExtractNormalsBuffers& buffers, const double* inv_h,
                              ExtractStats* extract_stats, NormalStats* normal_stats) {
  const CellBox all = all_cells(grid);
  ExtractBuffers& eb = buffers.extract;
  const int slabs = all.empty() ? 1 : detail::slab_count(threads, all.hi[2]);
  eb.workspaces.resize(std::size_t(std::max(1, threads)));
  buffers.choices.resize(std::size_t(slabs));
  for (SplineChoices& c : buffers.choices) {
    c.choices.clear();
    c.pending.clear();
    c.stats = NormalStats{};
  }
  const bool count = normal_stats != nullptr;
  // Slab s's visitor, once its mesh m is reserved: the choices get the room its vertices got.
  auto visitor = [&](std::size_t s, const CellBox& b, Mesh& m) {
    SplineChoices& c = buffers.choices[s];
    reserve_advised(c.choices, m.keys.capacity());
    return SplineLastCell<Scaled>{grid, iso, opt, m, c, b, count, inv_h};
  };
  // Slab s's pending vertices that are its own (own(v)), finished into m.normals.
  auto finish_pending = [&](std::size_t s, Mesh& m, auto&& own) {
    SplineChoices& c = buffers.choices[s];
    NormalStats* st = count ? &c.stats : nullptr;
    for (const std::uint32_t v : c.pending)
      if (own(v)) finish_from_key<Scaled>(grid, iso, opt, m.keys[v], c.choices[v], inv_h, st, m.normals[v], c.stats);
  };
  if (slabs == 1) {
    out.clear();
    if (all.empty()) return;
    detail::reserve_for_sweep(grid, cls, all, out, true);
    detail::sweep_cells(grid, cls, iso, all, out, eb.workspaces[0], extract_stats, visitor(0, all, out));
    finish_pending(0, out, [](std::uint32_t) { return true; });
  } else {
    detail::extract_slabs(grid, cls, iso, threads, slabs, eb, true,
                          [&](std::size_t s, int, const CellBox& b) { return visitor(s, b, eb.parts[s]); });
    detail::find_shared_plane_vertices(grid, threads, slabs, eb);
    // A vertex two slabs share is slab s-1's, and slab s's cells (the ones
    // above its plane) give it their choices: slab s writes only into slab
    // s-1's plane vertices, which slab s-1 no longer touches.
    parallel_for(std::size_t(slabs), threads, [&](std::size_t s, int) {
      if (s == 0) return;
      const SplineChoices& p = buffers.choices[s];
      std::uint8_t* prev = buffers.choices[s - 1].choices.data();
      for (const std::uint32_t v : p.pending)
        if (const std::int64_t own = detail::own_index(eb, s, v); own < 0) prev[std::size_t(~own)] |= p.choices[v];
    });
    parallel_for(std::size_t(slabs), threads, [&](std::size_t s, int) {
      finish_pending(s, eb.parts[s], [&](std::uint32_t v) { return detail::own_index(eb, s, v) >= 0; });
    });
    detail::stitch_slabs(threads, slabs, eb, out);  // carries the normals
    if (extract_stats)
      for (const ExtractStats& s : eb.stats) extract_stats->add(s);
  }
  if (normal_stats)
    for (const SplineChoices& c : buffers.choices) normal_stats->add(c.stats);
}

}  // namespace

bool estimated_in_box_sweep(const NormalOptions& opt) {
  return opt.method == Estimator::Central || opt.method == Estimator::Auto;
}

void extract_box_with_normals(const Grid& grid, const Classes& cls, float iso, CellBox box, const NormalOptions& opt,
                              Mesh& out, ExtractWorkspace& ws, PointGradientCache& cache, NormalStats* normal_stats) {
  box = clamp_cells(grid, box);
  if (!estimated_in_box_sweep(opt) || box.empty()) {
    extract_box(grid, cls, iso, box, out, ws);
    out.normals.resize(out.keys.size());
    estimate_normals(grid, cls, iso, out.keys, out.normals, opt, normal_stats);
    return;
  }
  std::vector<std::uint8_t> marks;
  detail::sweep_cells(grid, cls, iso, box, out, ws, nullptr,
                      point_gradient_visitor(grid, cls, iso, opt, box, out, cache, normal_stats,
                                             normal_stats ? &marks : nullptr));
}

namespace {

// Spline, edge-trilinear and LSN: the sweep's visitor adds each cell's terms
// into per-slab sums (make_visitor(mesh, sums, box)); finish(sums, v, key, stats)
// turns a vertex's sums into its normal.
template <class MakeVisitor, class Finish>
void cell_term_normals(const Grid& grid, const Classes& cls, float iso, int threads, bool counts_cells, Mesh& out,
                       ExtractNormalsBuffers& buffers, ExtractStats* extract_stats, NormalStats* normal_stats,
                       MakeVisitor&& make_visitor, Finish&& finish) {
  const CellBox all = all_cells(grid);
  if (all.empty()) {
    out.clear();
    return;
  }
  ExtractBuffers& eb = buffers.extract;
  const int slabs = detail::slab_count(threads, all.hi[2]);
  eb.workspaces.resize(std::size_t(std::max(1, threads)));
  buffers.parts.resize(std::size_t(slabs));
  for (CellTermSums& s : buffers.parts) {
    s.counts_cells = counts_cells;
    if (!counts_cells) s.seen = {};
    clear_sums(s);
  }
  if (slabs == 1) {
    out.clear();
    CellTermSums& sums = buffers.parts[0];
    if (const std::size_t v = detail::reserve_for_sweep(grid, cls, all, out, false)) sums.reserve(v);
    detail::sweep_cells(grid, cls, iso, all, out, eb.workspaces[0], extract_stats, make_visitor(out, sums, all));
    sums.resize(out.keys.size());
    finish_normals(sums, out, threads, normal_stats, finish);
    if (normal_stats) normal_stats->add(sums.stats);
    return;
  }
  detail::extract_slabs(grid, cls, iso, threads, slabs, eb, false, [&](std::size_t s, int, const CellBox& b) {
    return make_visitor(eb.parts[s], buffers.parts[s], b);
  });
  detail::find_shared_plane_vertices(grid, threads, slabs, eb);
  const std::vector<std::size_t> vbase = detail::stitch_slabs(threads, slabs, eb, out, true);
  if (extract_stats)
    for (const ExtractStats& s : eb.stats) extract_stats->add(s);

  // A vertex two slabs share is slab s-1's; it takes the terms slab s's cells
  // (all above its plane) gave it. Slab s writes only into slab s-1's sums,
  // at plane vertices slab s-1 no longer touches, so slabs run in parallel.
  parallel_for(std::size_t(slabs), threads, [&](std::size_t s, int) {
    buffers.parts[s].resize(eb.parts[s].keys.size());
  });
  parallel_for(std::size_t(slabs), threads, [&](std::size_t s, int) {
    if (s == 0) return;
    const CellTermSums& p = buffers.parts[s];
    CellTermSums& prev = buffers.parts[s - 1];
    auto add = [](Vec3& into, std::uint8_t& n_into, const Vec3& from, std::uint8_t n_from) {
      if (!n_from) return;
      into = n_into ? into + from : from;
      n_into = std::uint8_t(n_into + n_from);
    };
    for (std::size_t v = 0; v < eb.ownership[s].split; ++v) {  // shared vertices are among the first
      const std::int64_t own = eb.local[s][v];
      if (own >= 0) continue;
      const std::size_t f = std::size_t(~own);
      add(prev.below[f], prev.n_below[f], p.below[v], p.n_below[v]);
      add(prev.above[f], prev.n_above[f], p.above[v], p.n_above[v]);
      prev.undefined[f] |= p.undefined[v];
      if (counts_cells) prev.seen[f] = std::uint8_t(prev.seen[f] + p.seen[v]);
    }
  });
  // Then every slab's own vertices, straight into place (stitch_slabs sized out.normals).
  std::vector<OwnLines<NormalStats>> part_stats(static_cast<std::size_t>(slabs));
  parallel_for(std::size_t(slabs), threads, [&](std::size_t s, int) {
    const CellTermSums& p = buffers.parts[s];
    const Mesh& m = eb.parts[s];
    NormalStats local;  // stored once: the counters of two workers share a line
    for (std::size_t v = 0; v < p.below.size(); ++v) {
      const std::int64_t own = detail::own_index(eb, s, v);
      if (own < 0) continue;
      out.normals[vbase[s] + std::size_t(own)] = direction_to_f(finish(p, v, m.keys[v], local));
    }
    static_cast<NormalStats&>(part_stats[s]) = local;
  });
  if (normal_stats)
    for (int s = 0; s < slabs; ++s) {
      normal_stats->add(part_stats[std::size_t(s)]);
      normal_stats->add(buffers.parts[std::size_t(s)].stats);
    }
}

}  // namespace

void extract_with_normals(const Grid& grid, const Classes& cls, float iso, const NormalOptions& opt, int threads,
                          Mesh& out, ExtractNormalsBuffers& buffers, ExtractStats* extract_stats,
                          NormalStats* normal_stats) {
  if (!cell_terms(opt)) {
    point_gradient_normals(grid, cls, iso, opt, threads, out, buffers, extract_stats, normal_stats);
    return;
  }
  if (opt.method == Estimator::Lsn) {
    const double h = grid.min_spacing(), eps = 1e-12 * h * h;  // lsn()'s
    cell_term_normals(
        grid, cls, iso, threads, true, out, buffers, extract_stats, normal_stats,
        [&](const Mesh& m, CellTermSums& sums, const CellBox& box) {
          return LsnCellTerms{grid, iso, opt, m, sums, eps, box_has_values(grid, cls, box, 0)};
        },
        [&](const CellTermSums& s, std::size_t v, std::uint64_t key, NormalStats& st) {
          return finish_lsn(grid, cls, iso, opt, s, v, key, st);
        });
    return;
  }
  const bool count = normal_stats != nullptr;
  const double* h = opt.tet_unit_average ? nullptr : grid.spacing.data();  // see term()
  const std::array<double, 3> inv_h{exact_inverse(grid.spacing[0]), exact_inverse(grid.spacing[1]),
                                    exact_inverse(grid.spacing[2])};
  if (box_has_values(grid, cls, all_cells(grid), 0)) {
    if (opt.tet_unit_average)
      last_cell_spline_normals<true>(grid, cls, iso, opt, threads, out, buffers, inv_h.data(), extract_stats, normal_stats);
    else
      last_cell_spline_normals<false>(grid, cls, iso, opt, threads, out, buffers, inv_h.data(), extract_stats, normal_stats);
    return;
  }
  cell_term_normals(
      grid, cls, iso, threads, false, out, buffers, extract_stats, normal_stats,
      [&](const Mesh& m, CellTermSums& sums, const CellBox& box) {
        return SplineCellTerms{grid, iso, opt, m, sums, count, box_has_values(grid, cls, box, 0)};
      },
      [&](const CellTermSums& s, std::size_t v, std::uint64_t, NormalStats& st) {
        const Vec3 m = mean_term(s, v, h, inv_h.data());
        ++st.vertices;
        if (!(dot(m, m) > 0) || !std::isfinite(m.x + m.y + m.z)) ++st.undefined;
        return m;
      });
}

}  // namespace isostream
