// isostream extract: one isosurface with normals from a volume or a field,
// written as PLY (or GLB by extension); counts on stderr.
#include <chrono>
#include <cmath>
#include <iostream>
#include <memory>

#include "commands.hpp"
#include "isostream/cli/estimator_options.hpp"
#include "isostream/cli/missing_options.hpp"
#include "isostream/cli/source_options.hpp"
#include "isostream/extract_normals.hpp"
#include "isostream/marching_cubes.hpp"
#include "isostream/io/mesh_io.hpp"
#include "isostream/parallel.hpp"
#include "isostream/server/sample_blocks.hpp"
#include "isostream/sparse.hpp"
#include "isostream/surface.hpp"

namespace isostream::cli {

namespace {
struct ExtractArgs {
  SourceOptions source;
  float iso = 0;
  std::string normals = "auto";
  MissingArgs missing;
  NormalOptions opt;
  bool sparse = false;
  double dropout = 0;
  std::uint64_t seed = 1;
  std::string out;
  std::vector<double> origin;
  int threads = hardware_threads();
  std::string state_dir;
  bool iso_given = false, normals_given = false, missing_given = false;
};

void run(ExtractArgs a) {
  const auto t0 = std::chrono::steady_clock::now();
  Grid grid;
  std::vector<std::uint32_t> history;
  if (!a.state_dir.empty()) {
    // A daemon's stored state: its data and sample histories, under the
    // settings it last published (an explicit --iso, --normals or --missing
    // wins: --missing hole shows the data alone).
    if (a.sparse || a.dropout > 0) throw CommandError("--state-dir extracts the daemon's state: no --sparse or --dropout");
    server::StoredGrid sg;
    try {
      sg = server::read_stored_grid(a.state_dir);
    } catch (const server::StoreError& e) {
      throw CommandError(e.what());
    }
    grid = std::move(sg.grid);
    history = std::move(sg.history);
    if (!a.iso_given) a.iso = sg.info.isovalue;
    if (!a.normals_given) a.normals = std::string(estimator_name(sg.info.estimator));
    if (!a.missing_given) {
      a.missing.policy = std::string(missing_policy_name(sg.info.missing));
      a.missing.radius = sg.info.estimate_radius;
    }
  } else {
    grid = load_source(a.source);
  }
  if (a.origin.size() == 3) grid.origin = {a.origin[0], a.origin[1], a.origin[2]};
  if (!std::isfinite(a.iso)) throw CommandError("--iso must be finite");
  if (a.dropout > 0) grid = dropout_d2(grid, a.dropout, a.seed);
  NormalOptions opt = a.opt;
  finish_estimator_options(opt, a.normals);
  SurfaceStats st;
  Mesh mesh;
  const MissingPolicy policy = a.sparse ? MissingPolicy::Hole : a.missing.parsed();
  if (a.sparse) {
    // The paper's setting: only the endpoints of intersected edges remain,
    // with their classes recorded; nothing is estimated.
    SparseGrid sp = sparse_convert(grid, a.iso);
    grid = std::move(sp.grid);
    ExtractNormalsBuffers buffers;
    extract_with_normals(grid, sp.classes, a.iso, opt, a.threads, mesh, buffers, &st.extract, &st.normals);
  } else {
    SurfaceOptions so;
    so.missing = policy;
    so.estimate_radius = a.missing.radius;
    so.normals = opt;
    so.threads = a.threads;
    if (!history.empty()) so.history = history.data();
    mesh = extract_surface(grid, a.iso, so, &st);
  }
  const ExtractStats& es = st.extract;
  const NormalStats& ns = st.normals;
  std::size_t flagged = 0;
  for (std::uint8_t f : mesh.flags) flagged += (f & kVertexInferred) != 0;
  if (a.out.ends_with(".glb")) write_glb(mesh, a.out);
  else write_ply(mesh, a.out);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::cerr << "grid " << grid.dims[0] << "x" << grid.dims[1] << "x" << grid.dims[2] << " iso " << a.iso
            << " normals " << a.normals << (a.sparse ? " (sparse)" : "") << " missing " << missing_policy_name(policy) << "\n"
            << "vertices " << mesh.vertex_count() << "\n"
            << "triangles " << mesh.triangle_count() << "\n"
            << "undefined_normals " << ns.undefined << "\n"
            << "fallbacks " << ns.apex_fallbacks << " (axis terms " << ns.axis_fallbacks << ")\n"
            << "degenerate_triangles " << count_degenerate(mesh, grid.min_spacing()) << "\n"
            << "hole_cells " << es.hole_cells << "\n"
            << "estimated_samples " << st.estimated << "\n"
            << "missing_samples " << st.missing << "\n"
            << "inferred_vertices " << flagged << "\n"
            << "wrote " << a.out << " in " << secs << " s\n";
}
}  // namespace

void add_extract(CLI::App& app) {
  auto args = std::make_shared<ExtractArgs>();
  CLI::App* cmd = app.add_subcommand("extract", "extract one isosurface with normals to PLY or GLB");
  cmd->footer(
      "Examples:\n"
      "  isostream extract lobster_kvs_120x120x34_uint8.nhdr --iso 60 --sparse -o lobster.ply\n"
      "  isostream extract --field marschner-lobb --n 128 --iso 0 --normals lsn -o ml.ply");
  add_source_options(*cmd, args->source, true);
  cmd->add_option("--iso", args->iso, "isovalue")->capture_default_str();
  cmd->add_option("--origin", args->origin, "grid origin x y z (overrides the file's; as isostreamd --origin)")->expected(3);
  add_estimator_options(*cmd, args->opt, args->normals);
  add_missing_options(*cmd, args->missing, false);
  cmd->add_flag("--sparse", args->sparse, "keep only the endpoints of intersected edges (ALGORITHMS.md §3; implies --missing hole)");
  cmd->add_option("--dropout", args->dropout, "drop each sample with this probability (sensor failures)")
      ->check(CLI::Range(0.0, 1.0));
  cmd->add_option("--seed", args->seed, "seed of the dropout model")->capture_default_str();
  cmd->add_option("-o,--output", args->out, "output mesh (.ply or .glb)")->required();
  cmd->add_option("--threads", args->threads, "worker threads")->capture_default_str()->check(CLI::Range(1, 256));
  cmd->add_option("--state-dir", args->state_dir,
                  "extract a stopped isostreamd's --state-dir instead of a volume: its data and sample histories, at "
                  "its isovalue, estimator and missing policy unless --iso, --normals or --missing say otherwise (the "
                  "daemon's surface)");
  cmd->callback([args, cmd] {
    args->iso_given = cmd->count("--iso") > 0;
    args->normals_given = cmd->count("--normals") > 0;
    args->missing_given = cmd->count("--missing") > 0;
    run(*args);
  });
}

}  // namespace isostream::cli
