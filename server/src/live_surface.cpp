// live_surface.cpp: sample writes, dirty marking, and brick re-extraction.
#include "isostream/server/live_surface.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <utility>

#include "isostream/parallel.hpp"

namespace iso::server {

LiveSurface::LiveSurface(Grid grid, float iso, NormalOptions options, int brick_size)
    : grid_(std::move(grid)), iso_(iso), options_(options), brick_(brick_size) {
  if (brick_ < 1) throw std::invalid_argument("brick size must be at least 1");
  for (int a = 0; a < 3; ++a) {
    if (grid_.dims[a] < 2) throw std::invalid_argument("grid needs at least 2 samples per axis");
    nb_[a] = (grid_.dims[a] - 1 + brick_ - 1) / brick_;
  }
  bricks_.resize(std::size_t(nb_[0]) * nb_[1] * nb_[2]);
  dirty_.assign(bricks_.size(), 0);
  reset_surface(iso_, options_);
}

Index3 LiveSurface::brick_coords(int b) const {
  return {b % nb_[0], (b / nb_[0]) % nb_[1], b / (nb_[0] * nb_[1])};
}

void LiveSurface::mark_brick(int b) {
  if (!dirty_[std::size_t(b)]) {
    dirty_[std::size_t(b)] = 1;
    dirty_list_.push_back(b);
  }
}

void LiveSurface::mark_point(int x, int y, int z) {
  const int p[3] = {x, y, z};
  int lo[3], hi[3];
  for (int a = 0; a < 3; ++a) {
    const int cells = grid_.dims[a] - 1;
    lo[a] = std::max(0, p[a] - 2) / brick_;
    hi[a] = std::min(cells - 1, p[a] + 1) / brick_;
  }
  for (int k = lo[2]; k <= hi[2]; ++k)
    for (int j = lo[1]; j <= hi[1]; ++j)
      for (int i = lo[0]; i <= hi[0]; ++i) mark_brick((k * nb_[1] + j) * nb_[0] + i);
}

std::size_t LiveSurface::write(const PointBox& box, std::span<const float> samples) {
  std::size_t changed = 0, s = 0;
  for (int k = 0; k < box.size[2]; ++k)
    for (int j = 0; j < box.size[1]; ++j) {
      const int z = box.lo[2] + k, y = box.lo[1] + j;
      std::size_t p = grid_.index(box.lo[0], y, z);
      for (int i = 0; i < box.size[0]; ++i, ++p, ++s) {
        const float v = samples[s];
        const bool valid = std::isfinite(v);
        const bool was = grid_.valid.get(p);
        if (valid == was && (!valid || std::memcmp(&v, &grid_.values[p], sizeof v) == 0)) continue;
        grid_.values[p] = valid ? v : std::numeric_limits<float>::quiet_NaN();
        grid_.valid.set(p, valid);
        classes_.known.set(p, valid);
        classes_.below.set(p, valid && v < iso_);
        mark_point(box.lo[0] + i, y, z);
        ++changed;
      }
    }
  return changed;
}

void LiveSurface::reset_surface(float iso, const NormalOptions& options) {
  iso_ = iso;
  options_ = options;
  classes_ = classify(grid_, iso_);
  for (std::size_t b = 0; b < bricks_.size(); ++b) {
    bricks_[b].force = true;  // every non-empty brick is reported once more
    mark_brick(int(b));
  }
}

namespace {
// Two independent 64-bit mixes over every array of a brick's mesh.
std::array<std::uint64_t, 2> hash_mesh(const Mesh& m) {
  std::uint64_t h1 = 0x9E3779B97F4A7C15ull, h2 = 0xD6E8FEB86659FD93ull;
  auto mix = [&](const void* data, std::size_t bytes) {
    const char* p = static_cast<const char*>(data);
    std::size_t i = 0;
    for (; i + 8 <= bytes; i += 8) {
      std::uint64_t w;
      std::memcpy(&w, p + i, 8);
      h1 = (h1 ^ w) * 0xBF58476D1CE4E5B9ull;
      h1 ^= h1 >> 31;
      h2 = (h2 + w) * 0x94D049BB133111EBull;
      h2 ^= h2 >> 29;
    }
    for (; i < bytes; ++i) {
      h1 = (h1 ^ std::uint8_t(p[i])) * 0x94D049BB133111EBull;
      h2 = (h2 + std::uint8_t(p[i])) * 0xBF58476D1CE4E5B9ull;
    }
    h1 ^= bytes;
    h2 += bytes * 0x9E3779B97F4A7C15ull;
  };
  mix(m.positions.data(), m.positions.size() * sizeof(Vec3f));
  mix(m.normals.data(), m.normals.size() * sizeof(Vec3f));
  mix(m.triangles.data(), m.triangles.size() * sizeof(std::uint32_t));
  mix(m.keys.data(), m.keys.size() * sizeof(std::uint64_t));
  return {h1, h2};
}
}  // namespace

std::vector<BrickChange> LiveSurface::remesh(int threads) {
  std::sort(dirty_list_.begin(), dirty_list_.end());
  const std::size_t n = dirty_list_.size();
  std::vector<Mesh> meshes(n);
  std::vector<std::array<std::uint64_t, 2>> hashes(n);
  const int workers = std::max(1, threads);
  std::vector<ExtractWorkspace> ws(static_cast<std::size_t>(workers));
  parallel_for(n, workers, [&](std::size_t d, int w) {
    const Index3 bc = brick_coords(dirty_list_[d]);
    CellBox cells{{bc[0] * brick_, bc[1] * brick_, bc[2] * brick_},
                  {(bc[0] + 1) * brick_, (bc[1] + 1) * brick_, (bc[2] + 1) * brick_}};
    Mesh& m = meshes[d];
    extract_box(grid_, classes_, iso_, cells, m, ws[std::size_t(w)]);
    if (m.triangles.empty()) {
      m.clear();
      return;
    }
    m.normals.resize(m.keys.size());
    estimate_normals(grid_, classes_, iso_, m.keys, m.normals, options_);
    for (Vec3f& v : m.normals) v = to_f(normalized(to_d(v)));
    hashes[d] = hash_mesh(m);
  });

  std::vector<BrickChange> changes;
  for (std::size_t d = 0; d < n; ++d) {
    const int b = dirty_list_[d];
    dirty_[std::size_t(b)] = 0;
    Brick& brick = bricks_[std::size_t(b)];
    Mesh& m = meshes[d];
    const bool was_empty = brick.empty;
    const bool now_empty = m.triangles.empty();
    const bool forced = std::exchange(brick.force, false);
    if (now_empty && was_empty) continue;
    if (!now_empty && !was_empty && !forced && hashes[d] == brick.hash) continue;
    BrickChange c;
    c.brick = b;
    c.coords = brick_coords(b);
    c.version = ++brick.version;
    c.removed = now_empty;
    const std::size_t nv = m.vertex_count(), nt = m.triangle_count();
    nonempty_ += std::size_t(!now_empty) - std::size_t(!was_empty);
    vertices_ += nv - brick.vertices;
    triangles_ += nt - brick.triangles;
    brick.vertices = nv;
    brick.triangles = nt;
    brick.hash = hashes[d];
    brick.empty = now_empty;
    c.mesh = std::move(m);
    changes.push_back(std::move(c));
  }
  dirty_list_.clear();
  return changes;
}

}  // namespace iso::server
