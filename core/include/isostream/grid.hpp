// grid.hpp: the rectilinear sample grid with a validity mask, and its
// classification against an isovalue (ALGORITHMS.md §1.1, §3).
//
// A sample is *known* when its class (below / not below the isovalue) is
// known: every valid finite sample, plus removed samples whose class the
// sparse conversion recorded. Marching Cubes and the estimators read classes
// only through Classes and values only where `valid` is set.
#pragma once
#include <array>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <vector>

#include "isostream/bitmask.hpp"
#include "isostream/vec.hpp"

namespace isostream {

using Index3 = std::array<int, 3>;

// A box of grid points [lo, lo + size) per axis (frames, writes).
struct PointBox {
  Index3 lo{0, 0, 0};
  Index3 size{0, 0, 0};
  std::size_t count() const { return std::size_t(size[0]) * std::size_t(size[1]) * std::size_t(size[2]); }
};

struct Grid {
  Index3 dims{0, 0, 0};               // samples along x, y, z
  std::array<double, 3> spacing{1, 1, 1};
  std::array<double, 3> origin{0, 0, 0};
  // Index of sample (0, 0, 0) in a larger grid this one is a window of (a
  // cluster shard's region plus ghost layer); zero for a whole grid. World
  // positions are computed from the larger grid's index, so a window places
  // every vertex at the same bits as the whole grid does.
  Index3 first{0, 0, 0};
  std::vector<float> values;          // x fastest, then y, then z
  BitMask valid;                      // 1 = sample present

  std::size_t size() const { return std::size_t(dims[0]) * dims[1] * dims[2]; }
  std::size_t index(int i, int j, int k) const {
    return (std::size_t(k) * dims[1] + j) * dims[0] + i;
  }
  Index3 coords(std::size_t p) const {
    const std::size_t nx = dims[0], ny = dims[1];
    return {int(p % nx), int((p / nx) % ny), int(p / (nx * ny))};
  }
  std::size_t stride(int axis) const {
    return axis == 0 ? 1 : (axis == 1 ? std::size_t(dims[0]) : std::size_t(dims[0]) * dims[1]);
  }
  Vec3 position(int i, int j, int k) const {
    return {origin[0] + (i + first[0]) * spacing[0], origin[1] + (j + first[1]) * spacing[1],
            origin[2] + (k + first[2]) * spacing[2]};
  }
  double min_spacing() const;
};

// The most samples a grid may hold: 2^31 (8 GiB of values, plus 1 bit each
// for validity and classes). A larger request is an error that says how much
// memory it would need, never a bad_alloc.
inline constexpr std::size_t kMaxGridSamples = std::size_t(1) << 31;
// dims[0] * dims[1] * dims[2], checked: throws std::length_error naming the
// dims and the memory they would need when an axis is < 1 or the product
// exceeds `max_samples` (or overflows).
std::size_t checked_grid_size(const Index3& dims, std::size_t max_samples = kMaxGridSamples);

// A grid of the given shape with every sample valid and zero.
Grid make_grid(Index3 dims, std::array<double, 3> spacing = {1, 1, 1},
               std::array<double, 3> origin = {0, 0, 0});

// The part `box` of `whole` (which must lie inside it): a copy of its samples
// and validity, with the same spacing and origin and first = whole.first +
// box.lo, so its samples keep their world positions.
Grid crop_grid(const Grid& whole, const PointBox& box);

// Every producer keeps one rule the estimators rely on: a sample that is
// both valid and known has a finite value (classify() knows only valid
// finite samples; the sparse conversion adds removed ones, which are not
// valid; the daemon's grid stores NaN under every invalid sample).
struct Classes {
  BitMask known;  // class available
  BitMask below;  // f < iso (meaningful where known)
};

// Classes straight from the data: known = valid and finite; below = f < iso.
Classes classify(const Grid& grid, float iso);
void classify(const Grid& grid, float iso, Classes& out, int threads = 1);  // reuses out's memory

// Cell index of case bits (Bourke numbering); -1 when a corner is unknown.
int cell_case(const Grid& grid, const Classes& cls, int i, int j, int k);

// World position of the vertex on grid edge (p0, p0 + e_axis), p0 the lower
// endpoint: standard linear interpolation, t computed in double (§1.2).
Vec3 edge_vertex(const Grid& grid, std::size_t p0, int axis, float iso);
// 1 when x is finite (exponent not all ones), from its bits: the gathers
// combine it with validity bits arithmetically, with no data-dependent branch.
inline unsigned finite_bit(float x) {
  std::uint32_t u;
  std::memcpy(&u, &x, sizeof u);
  return unsigned((u & 0x7f800000u) != 0x7f800000u);
}

// Inline: the extraction sweep and the estimators call it per vertex.
inline double edge_t(float f0, float f1, float iso) {
  return (double(iso) - double(f0)) / (double(f1) - double(f0));
}

// Vertex key: one vertex per intersected grid edge, (linear index of p0, axis).
inline std::uint64_t vertex_key(std::size_t p0, int axis) { return std::uint64_t(p0) * 3 + axis; }
inline std::size_t key_point(std::uint64_t key) { return std::size_t(key / 3); }
inline int key_axis(std::uint64_t key) { return int(key % 3); }

}  // namespace isostream
