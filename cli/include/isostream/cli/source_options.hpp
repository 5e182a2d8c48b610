// source_options.hpp: the flags that name an input grid (a volume file or a
// built-in field), shared by every program that loads one. Header-only; it
// needs CLI11 only where it is included.
#pragma once
#include <CLI/CLI.hpp>

#include <optional>
#include <string>
#include <vector>

#include "isostream/fields.hpp"
#include "isostream/io/volume_io.hpp"

namespace isostream::cli {

struct SourceOptions {
  std::string path;               // volume file
  std::string field;              // built-in field name
  int n = 64;                     // samples along the longest axis of a field
  std::vector<int> dims;          // raw: X Y Z
  std::string dtype;              // raw: uint8, int16, ...
  std::vector<double> spacing;    // raw: hx hy hz
};

inline std::string field_names() {
  std::string s;
  for (const auto& f : fields()) s += (s.empty() ? "" : ", ") + std::string(f.name);
  return s;
}

inline void add_source_options(CLI::App& app, SourceOptions& s, bool positional_path) {
  if (positional_path) app.add_option("input", s.path, "volume file (.nrrd, .nhdr, .nii, .nii.gz, .raw, .raw.gz)");
  app.add_option("--field", s.field, "built-in field: " + field_names());
  app.add_option("--n", s.n, "samples along the longest axis of a built-in field")->capture_default_str()
      ->check(CLI::Range(2, 2048));
  app.add_option("--dims", s.dims, "raw volumes: X Y Z")->expected(3);
  app.add_option("--dtype", s.dtype, "raw volumes: uint8, int8, uint16, int16, uint32, int32, float32, float64");
  app.add_option("--spacing", s.spacing, "raw volumes: hx hy hz")->expected(3);
}

// Loads the grid the options name; throws std::runtime_error with a message
// suitable for the user.
// geometry_only: a --field's dims, spacing and origin without sampling it
// (its values are about to be replaced anyway).
inline Grid load_source(const SourceOptions& s, bool geometry_only = false) {
  if (!s.field.empty() && !s.path.empty()) throw std::runtime_error("give either an input file or --field, not both");
  if (!s.field.empty()) {
    const auto f = parse_field(s.field);
    if (!f) throw std::runtime_error("unknown field '" + s.field + "' (known: " + field_names() + ")");
    return geometry_only ? field_geometry(*f, s.n) : sample_field(*f, s.n);
  }
  if (s.path.empty()) throw std::runtime_error("no input: give a volume file or --field NAME");
  RawOptions raw;
  if (!s.dims.empty()) raw.dims = Index3{s.dims[0], s.dims[1], s.dims[2]};
  if (!s.dtype.empty()) {
    raw.dtype = parse_dtype(s.dtype);
    if (!raw.dtype) throw std::runtime_error("unknown --dtype '" + s.dtype + "'");
  }
  if (!s.spacing.empty()) raw.spacing = {s.spacing[0], s.spacing[1], s.spacing[2]};
  return load_volume(s.path, raw).grid;
}

}  // namespace isostream::cli
