// volume_io.hpp: loading scanned volumes (raw, NRRD, NIfTI-1, MetaImage) into a Grid.
// Every failure throws VolumeError whose message names the file and what is
// wrong; a volume is never returned silently truncated or reinterpreted.
#pragma once
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>

#include "isostream/grid.hpp"

namespace isostream {

enum class DType { U8, I8, U16, I16, U32, I32, F32, F64 };
std::string_view dtype_name(DType t);
std::optional<DType> parse_dtype(std::string_view s);  // "uint8", "int16", "float32", ...
std::size_t dtype_size(DType t);

struct VolumeError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct RawOptions {
  std::optional<Index3> dims;
  std::optional<DType> dtype;
  std::array<double, 3> spacing{1, 1, 1};
  bool big_endian = false;
};

struct Volume {
  Grid grid;  // all samples valid (NaN in float data is marked invalid)
  DType dtype = DType::F32;
};

// Picks the reader from the extension: .nrrd/.nhdr, .nii/.nii.gz, .mha/.mhd, else raw
// (.raw, .raw.gz). Raw needs dims and dtype from `raw`, or from a file name of
// the form NAME_XxYxZ_DTYPE.raw[.gz].
Volume load_volume(const std::string& path, const RawOptions& raw = {});

// The largest file read whole (volume files are bounded by the grid budget
// anyway; this bounds headers and recordings).
inline constexpr std::size_t kMaxFileBytes = std::size_t(16) << 30;

// Reads a whole regular file of at most `max_bytes` (devices and FIFOs are
// refused), gunzipping when it starts with the gzip magic (the inflated
// size is bounded by `max_bytes` too).
std::string read_file_bytes(const std::string& path, bool gunzip_if_gz, std::size_t max_bytes = kMaxFileBytes);

// Writes a grid as NRRD (attached, raw float32, spacing and origin) so any
// tool can read it back; invalid samples are written as NaN.
void save_nrrd(const Grid& grid, const std::string& path);

}  // namespace isostream
