// live_surface.hpp: the daemon's model of the world, with no sockets: the
// grid (values + validity), its classification, and the current mesh of
// every brick. Frames write samples; a changed sample dirties exactly the
// bricks whose cells or vertex normals read it; remesh() re-extracts the dirty
// bricks and returns the meshes of the ones that changed. It knows nothing
// of the wire: the daemon's BrickCache encodes what remesh() returns.
//
// Halo: a brick's mesh is the triangles of the cells whose minimum corner m
// lies in it. MC reads the cell corners m..m+1; every estimator reads, for a
// vertex on an edge of that cell, samples within m-1..m+2 on each axis
// (spline/LSN: the <= 4 cells around the edge and their face neighbours;
// central: the endpoints' 6-neighbourhoods). So a change at point p dirties
// the cells with minimum corner in [p-2, p+1] on each axis, and the bricks
// that contain them.
#pragma once
#include <array>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "isostream/grid.hpp"
#include "isostream/marching_cubes.hpp"
#include "isostream/normals.hpp"

namespace iso::server {

// One brick whose mesh changed: its new mesh (unit normals, zero where
// undefined), or removed = it has no triangles now.
struct BrickChange {
  int brick = 0;                 // linear brick index
  Index3 coords{0, 0, 0};
  std::uint64_t version = 0;     // per brick, +1 per change
  bool removed = false;
  Mesh mesh;
};

class LiveSurface {
 public:
  LiveSurface(Grid grid, float iso, NormalOptions options, int brick_size);

  const Grid& grid() const { return grid_; }
  float iso() const { return iso_; }
  const NormalOptions& options() const { return options_; }
  int brick_size() const { return brick_; }
  Index3 brick_counts() const { return nb_; }

  // Writes a box of samples (x fastest); NaN/Inf = dropout. Returns how many
  // samples changed. The box must lie inside the grid (the caller validated).
  std::size_t write(const PointBox& box, std::span<const float> samples);

  // New isovalue and/or estimator: reclassifies and dirties every brick;
  // every non-empty brick is reported by the next remesh().
  void reset_surface(float iso, const NormalOptions& options);

  std::size_t dirty_count() const { return dirty_list_.size(); }

  // Re-extracts the dirty bricks on `threads` threads. Returns the bricks
  // whose mesh changed, in brick order, with versions already advanced.
  std::vector<BrickChange> remesh(int threads);

  std::size_t nonempty_bricks() const { return nonempty_; }
  std::size_t total_vertices() const { return vertices_; }
  std::size_t total_triangles() const { return triangles_; }

 private:
  // Change detection keeps no copy of a mesh: a 128-bit hash of its arrays
  // (two independent 64-bit mixes; a false "unchanged" needs a collision of
  // both, about 2^-128 per remesh).
  struct Brick {
    std::uint64_t version = 0;
    std::array<std::uint64_t, 2> hash{0, 0};
    bool empty = true;
    bool force = false;      // report on the next remesh even if unchanged (new surface definition)
    std::size_t vertices = 0, triangles = 0;
  };
  void mark_point(int x, int y, int z);
  void mark_brick(int b);
  Index3 brick_coords(int b) const;

  Grid grid_;
  Classes classes_;
  float iso_;
  NormalOptions options_;
  int brick_;
  Index3 nb_{0, 0, 0};
  std::vector<Brick> bricks_;
  std::vector<std::uint8_t> dirty_;
  std::vector<int> dirty_list_;
  std::size_t nonempty_ = 0, vertices_ = 0, triangles_ = 0;
};

}  // namespace iso::server
