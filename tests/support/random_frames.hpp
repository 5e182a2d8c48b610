// random_frames.hpp: what the incremental-vs-full tests feed the daemon:
// random boxes of a shifted six-peaks field with ~10 % dropouts (and ~1 %
// infinities), applied to a mirror grid the test extracts in full; and that
// full extraction with unit normals.
#pragma once
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <limits>
#include <utility>
#include <vector>

#include "isostream/fields.hpp"
#include "isostream/marching_cubes.hpp"
#include "isostream/missing.hpp"
#include "isostream/normals.hpp"
#include "isostream/surface.hpp"
#include "isostream/random.hpp"
#include "isostream/server/live_surface.hpp"

namespace isostream::test {

struct RandomBox {
  PointBox box;
  std::vector<float> values;  // NaN / Inf = dropouts
};

// Box edges 1..max_edge, the field shifted by up to +-shift/2 along `axis`.
inline RandomBox random_box(Grid& mirror, std::uint64_t seed, std::uint64_t n, int max_edge = 12, int axis = 0,
                            double shift = 0.2) {
  RandomBox r;
  for (int a = 0; a < 3; ++a) {
    r.box.size[a] = std::min(mirror.dims[a], 1 + int(uniform01(seed, 10 + std::uint64_t(a), n) * max_edge));
    r.box.lo[a] = int(uniform01(seed, 20 + std::uint64_t(a), n) * (mirror.dims[a] - r.box.size[a] + 1));
  }
  Vec3 offset{};
  offset[axis] = shift * (uniform01(seed, 30, n) - 0.5);
  for (int k = 0; k < r.box.size[2]; ++k)
    for (int j = 0; j < r.box.size[1]; ++j)
      for (int i = 0; i < r.box.size[0]; ++i) {
        const int x = r.box.lo[0] + i, y = r.box.lo[1] + j, z = r.box.lo[2] + k;
        const std::size_t p = mirror.index(x, y, z);
        const double u = uniform01(seed, 40 + n, p);
        float v = float(field_value(Field::SixPeaks, mirror.position(x, y, z) + offset));
        if (u < 0.1) v = std::numeric_limits<float>::quiet_NaN();
        else if (u < 0.11) v = std::numeric_limits<float>::infinity();
        r.values.push_back(v);
        mirror.valid.set(p, std::isfinite(v));
        mirror.values[p] = std::isfinite(v) ? v : std::numeric_limits<float>::quiet_NaN();
      }
  return r;
}

inline Mesh full_mesh(const Grid& g, float iso, const NormalOptions& opt) {
  const Classes c = classify(g, iso);
  Mesh m = extract(g, c, iso);
  estimate_mesh_normals(g, c, iso, m, opt);
  for (auto& n : m.normals) n = to_f(normalized(to_d(n)));
  return m;
}

// The offline surface of `data` under a missing-sample policy, with unit
// normals and flags; `held` marks samples a Hold policy keeps (they are data
// with a value, but flagged); `history` the samples' packed histories
// (space-time estimation, sample_history.hpp).
inline Mesh full_mesh(const Grid& data, float iso, const NormalOptions& opt, MissingPolicy policy, int radius,
                      const BitMask* held = nullptr, const std::uint32_t* history = nullptr) {
  if (policy == MissingPolicy::Hole) return full_mesh(data, iso, opt);
  BitMask est;
  const Grid g = fill_missing(data, radius, &est, 1, history);
  Mesh m = full_mesh(g, iso, opt);
  flag_inferred_vertices(m, g, est, held);
  return m;
}

// Flags equal per vertex key (missing flags = all zero).
inline ::testing::AssertionResult same_flags(const Mesh& a, const Mesh& b) {
  std::map<std::uint64_t, std::uint8_t> fb;
  for (std::size_t i = 0; i < b.vertex_count(); ++i) fb[b.keys[i]] = i < b.flags.size() ? b.flags[i] : 0;
  std::size_t set = 0;
  for (std::size_t i = 0; i < a.vertex_count(); ++i) {
    const std::uint8_t f = i < a.flags.size() ? a.flags[i] : 0;
    set += f != 0;
    if (fb[a.keys[i]] != f) return ::testing::AssertionFailure() << "flags differ at key " << a.keys[i];
  }
  return ::testing::AssertionSuccess() << set << " flagged";
}

inline Mesh full_mesh(const Grid& g, float iso, Estimator e) {
  NormalOptions opt;
  opt.method = e;
  return full_mesh(g, iso, opt);
}

}  // namespace isostream::test
