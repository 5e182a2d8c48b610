// fields.hpp: the built-in analytic fields of ALGORITHMS.md §9, each a template on
// the scalar type so that exact gradients come from forward-mode dual numbers.
// All are isosurfaced at their zero level set.
#pragma once
#include <array>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "isostream/grid.hpp"
#include "isostream/vec.hpp"

namespace isostream {

enum class Field { MarschnerLobb, Genus3, Peaks, SixPeaks, Flower, Sphere };

struct FieldInfo {
  Field id;
  std::string_view name;
  std::array<double, 3> lo, hi;  // sampling domain
  std::string_view note;
};

const std::vector<FieldInfo>& fields();
std::optional<Field> parse_field(std::string_view name);
const FieldInfo& field_info(Field f);

double field_value(Field f, Vec3 p);
Vec3 field_gradient(Field f, Vec3 p);  // exact (dual numbers)

// Samples `f` on its domain with `n` samples along the longest axis and the
// same spacing on every axis, centred on the domain; values stored as float.
Grid sample_field(Field f, int n);
// The same grid's dims, spacing and origin, values left 0 (for a caller that
// fills the values itself, e.g. from a stored state).
Grid field_geometry(Field f, int n);

// Quantises a grid to 0..255 like an 8-bit sensor (ALGORITHMS.md §9.1). Returns the
// isovalue that `iso` maps to, rounded to an integer.
float quantize_u8(Grid& g, float iso);

}  // namespace isostream
