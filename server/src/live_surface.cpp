// live_surface.cpp: sample writes, dirty marking, and brick re-extraction.
#include "isostream/server/live_surface.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <utility>

#include "isostream/parallel.hpp"
#include "isostream/wire.hpp"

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
// 64-bit mix of the encoded arrays; a match is confirmed byte for byte
// against the stored message before a brick counts as unchanged.
std::uint64_t hash_arrays(const wire::v1::BrickMesh& m) {
  std::uint64_t h = 0x9E3779B97F4A7C15ull;
  for (const std::string* f : {&m.positions_f32le(), &m.normals_f32le(), &m.indices_u32le(), &m.keys_u64le()}) {
    std::size_t i = 0;
    for (; i + 8 <= f->size(); i += 8) {
      std::uint64_t w;
      std::memcpy(&w, f->data() + i, 8);
      h = (h ^ w) * 0xBF58476D1CE4E5B9ull;
      h ^= h >> 31;
    }
    for (; i < f->size(); ++i) h = (h ^ std::uint8_t((*f)[i])) * 0x94D049BB133111EBull;
    h ^= f->size();
  }
  return h;
}

bool same_arrays(const std::string& payload, const wire::v1::BrickMesh& m) {
  wire::v1::BrickMesh old;
  if (!old.ParseFromString(payload)) return false;
  return old.positions_f32le() == m.positions_f32le() && old.normals_f32le() == m.normals_f32le() &&
         old.indices_u32le() == m.indices_u32le() && old.keys_u64le() == m.keys_u64le();
}
}  // namespace

std::vector<BrickUpdate> LiveSurface::remesh(int threads) {
  std::sort(dirty_list_.begin(), dirty_list_.end());
  const std::size_t n = dirty_list_.size();
  struct Result {
    wire::v1::BrickMesh msg;
    std::uint64_t hash = 0;
    std::size_t vertices = 0, triangles = 0;
  };
  std::vector<Result> results(n);
  const int workers = std::max(1, threads);
  std::vector<ExtractWorkspace> ws(static_cast<std::size_t>(workers));
  std::vector<Mesh> meshes(static_cast<std::size_t>(workers));
  parallel_for(n, workers, [&](std::size_t d, int w) {
    const Index3 bc = brick_coords(dirty_list_[d]);
    CellBox cells{{bc[0] * brick_, bc[1] * brick_, bc[2] * brick_},
                  {(bc[0] + 1) * brick_, (bc[1] + 1) * brick_, (bc[2] + 1) * brick_}};
    Mesh& m = meshes[std::size_t(w)];
    m.clear();
    extract_box(grid_, classes_, iso_, cells, m, ws[std::size_t(w)]);
    m.normals.resize(m.keys.size());
    estimate_normals(grid_, classes_, iso_, m.keys, m.normals, options_);
    if (m.triangles.empty()) return;
    Result& r = results[d];
    wire::encode_brick(m, r.msg);
    r.hash = hash_arrays(r.msg);
    r.vertices = m.vertex_count();
    r.triangles = m.triangle_count();
  });

  std::vector<BrickUpdate> updates;
  for (std::size_t d = 0; d < n; ++d) {
    const int b = dirty_list_[d];
    dirty_[std::size_t(b)] = 0;
    Brick& brick = bricks_[std::size_t(b)];
    Result& r = results[d];
    const bool was_empty = brick.payload == nullptr;
    const bool now_empty = r.triangles == 0;
    const bool forced = std::exchange(brick.force, false);
    if (now_empty && was_empty) continue;
    if (!now_empty && !was_empty && !forced && r.hash == brick.hash && same_arrays(*brick.payload, r.msg)) continue;
    const Index3 bc = brick_coords(b);
    BrickUpdate u;
    u.brick = b;
    u.coords = bc;
    u.version = ++brick.version;
    u.removed = now_empty;
    wire::v1::BrickMesh& msg = r.msg;  // the encoded arrays, if any
    msg.set_bx(bc[0]);
    msg.set_by(bc[1]);
    msg.set_bz(bc[2]);
    msg.set_version(u.version);
    if (now_empty) msg.set_removed(true);
    u.payload = std::make_shared<const std::string>(msg.SerializeAsString());
    u.vertices = r.vertices;
    u.triangles = r.triangles;
    nonempty_ += std::size_t(!now_empty) - std::size_t(!was_empty);
    vertices_ += r.vertices - brick.vertices;
    triangles_ += r.triangles - brick.triangles;
    brick.vertices = r.vertices;
    brick.triangles = r.triangles;
    brick.hash = r.hash;
    brick.payload = now_empty ? nullptr : u.payload;
    updates.push_back(std::move(u));
  }
  dirty_list_.clear();
  return updates;
}

std::vector<BrickUpdate> LiveSurface::snapshot() const {
  std::vector<BrickUpdate> out;
  out.reserve(nonempty_);
  for (std::size_t b = 0; b < bricks_.size(); ++b) {
    const Brick& brick = bricks_[b];
    if (!brick.payload) continue;
    BrickUpdate u;
    u.brick = int(b);
    u.coords = brick_coords(int(b));
    u.version = brick.version;
    u.payload = brick.payload;
    u.vertices = brick.vertices;
    u.triangles = brick.triangles;
    out.push_back(std::move(u));
  }
  return out;
}

}  // namespace iso::server
