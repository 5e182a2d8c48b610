// volume_io.cpp: raw / NRRD / NIfTI-1 / MetaImage readers. NRRD: attached
// (.nrrd) and detached (.nhdr) headers, raw, gzip and ascii encodings,
// spacings or space directions, 3-D or 4-D with an axis of size 1.
// NIfTI-1: .nii and .nii.gz, spacing from pixdim, no orientation matrix
// applied, origin 0 (as our issue specifies). MetaImage: .mha and .mhd, raw
// or zlib data, spacing and offset, no orientation.
#include "isostream/io/volume_io.hpp"

#include <zlib.h>

#include <algorithm>
#include <charconv>
#include <cctype>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <vector>

namespace isostream {
namespace {

[[noreturn]] void fail(const std::string& path, const std::string& what) {
  throw VolumeError(path + ": " + what);
}

// What a volume of `dims` x `t` after `offset` header bytes occupies, checked
// against the grid budget first (an error, not an allocation, when too big),
// plus one byte so that "longer than the header says" is still seen.
std::size_t expected_bytes(const std::string& path, const Index3& dims, DType t, std::int64_t offset) {
  std::size_t n = 0;
  try {
    n = checked_grid_size(dims);
  } catch (const std::length_error& e) {
    fail(path, e.what());
  }
  return n * dtype_size(t) + std::size_t(std::max<std::int64_t>(0, offset)) + 1;
}

bool ends_with(std::string_view s, std::string_view suffix) {
  if (s.size() < suffix.size()) return false;
  std::string a(s.substr(s.size() - suffix.size())), b(suffix);
  std::transform(a.begin(), a.end(), a.begin(), ::tolower);
  return a == b;
}

// Inflates at most `limit` bytes. Output grows as it comes (a bomb costs no
// more than `limit`), and zlib's 32-bit avail_out is fed in chunks, so
// payloads beyond 4 GiB work. More data than `limit`: an error, unless
// `prefix_only`, which returns the first `limit` bytes.
// `zlib_too` also accepts a zlib stream (MetaImage's CompressedData).
std::string gunzip(const std::string& path, const std::string& in, std::size_t limit, bool prefix_only = false,
                   bool zlib_too = false) {
  z_stream zs{};
  if (inflateInit2(&zs, 15 + (zlib_too ? 32 : 16)) != Z_OK) fail(path, "zlib initialisation failed");
  std::string out;
  out.resize(std::min(limit, std::max<std::size_t>(in.size() * 4, 1 << 16)) + 1);  // +1: see an overrun
  std::size_t fed = 0, produced = 0;
  constexpr std::size_t kChunk = std::size_t(1) << 30;
  int rc = Z_OK;
  while (true) {
    if (zs.avail_in == 0 && fed < in.size()) {
      const std::size_t n = std::min(kChunk, in.size() - fed);
      zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(in.data() + fed));
      zs.avail_in = uInt(n);
      fed += n;
    }
    if (produced == out.size()) {
      if (out.size() > limit) break;  // one byte past the limit: too long
      out.resize(std::min(limit + 1, out.size() * 2));
    }
    const std::size_t room = std::min(kChunk, out.size() - produced);
    zs.next_out = reinterpret_cast<Bytef*>(out.data() + produced);
    zs.avail_out = uInt(room);
    rc = inflate(&zs, Z_NO_FLUSH);
    produced += room - zs.avail_out;
    if (rc == Z_STREAM_END) break;
    if (rc == Z_OK) continue;
    if (rc == Z_BUF_ERROR && zs.avail_in == 0 && fed == in.size()) {
      inflateEnd(&zs);
      fail(path, "gzip data is truncated");
    }
    if (rc != Z_BUF_ERROR) {
      const std::string msg = zs.msg ? zs.msg : "error " + std::to_string(rc);
      inflateEnd(&zs);
      fail(path, "gzip data is corrupt (" + msg + ")");
    }
  }
  inflateEnd(&zs);
  if (produced > limit) {
    if (prefix_only) produced = limit;
    else fail(path, "gzip data inflates to more than the " + std::to_string(limit) + " bytes the header implies");
  }
  out.resize(produced);
  return out;
}

bool is_gzip(const std::string& b) {
  return b.size() >= 2 && static_cast<unsigned char>(b[0]) == 0x1f &&
         static_cast<unsigned char>(b[1]) == 0x8b;
}

template <class T> T load_le(const unsigned char* p, bool swap) {
  unsigned char tmp[sizeof(T)];
  std::memcpy(tmp, p, sizeof(T));
  if (swap) std::reverse(tmp, tmp + sizeof(T));
  T v;
  std::memcpy(&v, tmp, sizeof(T));
  return v;
}

// The samples a grid of `dims` holds, and its spacing checked: the decoders'
// common start.
std::size_t checked_samples(const std::string& path, const Index3& dims, const std::array<double, 3>& spacing) {
  for (int a = 0; a < 3; ++a)
    if (dims[a] < 1) fail(path, "dimension " + std::to_string(a) + " is " + std::to_string(dims[a]));
  std::size_t n = 0;
  try {
    n = checked_grid_size(dims);
  } catch (const std::length_error& e) {
    fail(path, e.what());
  }
  for (int a = 0; a < 3; ++a)
    if (!(spacing[a] > 0) || !std::isfinite(spacing[a])) fail(path, "spacing must be positive and finite");
  return n;
}

Grid decode(const std::string& path, const std::string& bytes, std::size_t offset, Index3 dims,
            DType t, bool big_endian, std::array<double, 3> spacing) {
  const std::size_t n = checked_samples(path, dims, spacing);
  const std::size_t need = n * dtype_size(t);
  if (offset > bytes.size() || bytes.size() - offset < need)
    fail(path, "data is truncated: need " + std::to_string(need) + " bytes for " +
                   std::to_string(dims[0]) + "x" + std::to_string(dims[1]) + "x" +
                   std::to_string(dims[2]) + " " + std::string(dtype_name(t)) + ", have " +
                   std::to_string(offset > bytes.size() ? 0 : bytes.size() - offset));
  if (bytes.size() - offset > need)
    fail(path, "data is longer than the header says: " + std::to_string(bytes.size() - offset) +
                   " bytes, expected " + std::to_string(need));
  Grid g = make_grid(dims, spacing, {0, 0, 0});
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data()) + offset;
  const bool swap = big_endian;  // this build is little-endian (checked in CMake)
  for (std::size_t i = 0; i < n; ++i) {
    double v = 0;
    switch (t) {
      case DType::U8: v = p[i]; break;
      case DType::I8: v = static_cast<signed char>(p[i]); break;
      case DType::U16: v = load_le<std::uint16_t>(p + 2 * i, swap); break;
      case DType::I16: v = load_le<std::int16_t>(p + 2 * i, swap); break;
      case DType::U32: v = load_le<std::uint32_t>(p + 4 * i, swap); break;
      case DType::I32: v = load_le<std::int32_t>(p + 4 * i, swap); break;
      case DType::F32: v = load_le<float>(p + 4 * i, swap); break;
      case DType::F64: v = load_le<double>(p + 8 * i, swap); break;
    }
    g.values[i] = float(v);
    if (!std::isfinite(g.values[i])) g.valid.set(i, false);  // a sensor NaN is a dropout
  }
  return g;
}

// NRRD's ascii encoding: the samples as numbers separated by white space
// ("nan" is a dropout, as in float data).
Grid decode_text(const std::string& path, const std::string& text, std::size_t offset, Index3 dims,
                 std::array<double, 3> spacing) {
  const std::size_t n = checked_samples(path, dims, spacing);
  Grid g = make_grid(dims, spacing, {0, 0, 0});
  const char* p = text.data() + std::min(offset, text.size());
  const char* end = text.data() + text.size();
  auto skip_space = [&] {
    while (p < end && (*p == ' ' || *p == '\t' || *p == '\n' || *p == '\r' || *p == ',')) ++p;
  };
  std::size_t i = 0;
  for (skip_space(); p < end && i < n; skip_space(), ++i) {
    double v = 0;
    const auto r = std::from_chars(p, end, v);
    if (r.ec == std::errc::result_out_of_range) v = std::numeric_limits<double>::infinity();  // a dropout, below
    else if (r.ec != std::errc() || (r.ptr < end && !std::isspace(static_cast<unsigned char>(*r.ptr)) && *r.ptr != ','))
      fail(path, "ascii data: sample " + std::to_string(i) + " is not a number");
    p = r.ptr;
    g.values[i] = float(v);
    if (!std::isfinite(g.values[i])) g.valid.set(i, false);
  }
  if (i < n) fail(path, "data is truncated: need " + std::to_string(n) + " ascii samples, have " + std::to_string(i));
  if (p < end) fail(path, "data is longer than the header says: more than " + std::to_string(n) + " ascii samples");
  return g;
}

std::string trim(std::string s) {
  const auto b = s.find_first_not_of(" \t\r\n");
  const auto e = s.find_last_not_of(" \t\r\n");
  return b == std::string::npos ? std::string() : s.substr(b, e - b + 1);
}

std::optional<DType> nrrd_type(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), ::tolower);
  if (s == "uchar" || s == "unsigned char" || s == "uint8" || s == "uint8_t") return DType::U8;
  if (s == "signed char" || s == "int8" || s == "int8_t") return DType::I8;
  if (s == "short" || s == "short int" || s == "signed short" || s == "signed short int" ||
      s == "int16" || s == "int16_t") return DType::I16;
  if (s == "ushort" || s == "unsigned short" || s == "unsigned short int" || s == "uint16" ||
      s == "uint16_t") return DType::U16;
  if (s == "int" || s == "signed int" || s == "int32" || s == "int32_t") return DType::I32;
  if (s == "uint" || s == "unsigned int" || s == "uint32" || s == "uint32_t") return DType::U32;
  if (s == "float") return DType::F32;
  if (s == "double") return DType::F64;
  return std::nullopt;
}

// A detached header's data file: `name` relative to the header's folder
// unless absolute, read whole up to `max_bytes`; its errors name the header
// too. Sets `source` to the file read.
std::string read_data_file(const std::string& header, const std::string& name, std::size_t max_bytes,
                           std::string& source) {
  std::filesystem::path df(name);
  if (df.is_relative()) df = std::filesystem::path(header).parent_path() / df;
  source = df.string();
  try {
    return read_file_bytes(source, false, max_bytes);
  } catch (const VolumeError& e) {
    fail(header, std::string("data file ") + e.what());
  }
}

// A token of a header's number list, whole, as a T (from_chars: "nan" and
// "inf" are doubles too).
template <class T>
bool parse_number(const std::string& token, T& out) {
  const char* b = token.data() + (token.size() > 1 && token[0] == '+');  // from_chars takes no '+'
  const auto r = std::from_chars(b, token.data() + token.size(), out);
  return r.ec == std::errc() && r.ptr == token.data() + token.size();
}

// The first three numbers of an NRRD vector "(a,b,c)" (parentheses and
// commas as separators). False when there are fewer.
bool parse_vector(const std::string& text, std::array<double, 3>& v, bool exactly_three = false) {
  std::string flat = text;
  std::replace_if(flat.begin(), flat.end(), [](char c) { return c == '(' || c == ')' || c == ','; }, ' ');
  std::istringstream fs(flat);
  if (!(fs >> v[0] >> v[1] >> v[2])) return false;
  return !exactly_three || (fs >> std::ws).eof();
}

Volume load_nrrd(const std::string& path) {
  const std::string file = read_file_bytes(path, false);
  if (file.rfind("NRRD000", 0) != 0) fail(path, "not a NRRD file (missing NRRD000x magic)");
  std::size_t pos = file.find('\n');
  if (pos == std::string::npos) fail(path, "NRRD header has no end");
  ++pos;
  std::optional<DType> type;
  // Axes as the header lists them: 3, or 4 with one of size 1 (a scalar
  // volume saved with a vector axis), which is dropped below.
  int ndim = 3;
  std::vector<long long> sizes;
  std::vector<double> axis_spacing;      // "spacings", per axis (nan for a non-spatial one)
  std::vector<std::string> directions;   // "space directions", per axis ("none" for a non-spatial one)
  bool big = false, gz = false, ascii = false;
  std::array<double, 3> origin{0, 0, 0};
  std::string data_file;
  long byte_skip = 0;
  bool header_ended = false;
  while (pos < file.size()) {
    std::size_t eol = file.find('\n', pos);
    if (eol == std::string::npos) eol = file.size();
    std::string line = file.substr(pos, eol - pos);
    pos = eol + 1;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) { header_ended = true; break; }
    if (line[0] == '#') continue;
    const auto colon = line.find(':');
    if (colon == std::string::npos) fail(path, "malformed NRRD header line: '" + line + "'");
    std::string key = trim(line.substr(0, colon));
    std::string val = trim(line.substr(colon + 1 + (colon + 1 < line.size() && line[colon + 1] == '=')));
    std::transform(key.begin(), key.end(), key.begin(), ::tolower);
    std::istringstream vs(val);
    if (key == "type") {
      type = nrrd_type(val);
      if (!type) fail(path, "unsupported NRRD type '" + val + "'");
    } else if (key == "dimension") {
      if (val != "3" && val != "4")
        fail(path, "only 3-dimensional NRRD (or 4 with an axis of size 1) is supported, got dimension " + val);
      ndim = val[0] - '0';
    } else if (key == "sizes") {
      sizes.clear();
      for (std::string t; vs >> t;) {
        long long n = -1;
        if (!parse_number(t, n)) fail(path, "malformed NRRD sizes '" + val + "'");
        sizes.push_back(n);
      }
    } else if (key == "spacings") {
      axis_spacing.clear();
      for (std::string t; vs >> t;) {
        double h = 0;
        if (!parse_number(t, h)) fail(path, "malformed NRRD spacings '" + val + "'");
        axis_spacing.push_back(h);
      }
    } else if (key == "space directions") {
      // "(a,b,c) (d,e,f) (g,h,i)", "none" for a non-spatial axis: the spacing
      // of axis k is the norm of vector k.
      directions.clear();
      for (std::string t; vs >> t;) directions.push_back(t);
    } else if (key == "space origin") {
      if (!parse_vector(val, origin)) fail(path, "malformed NRRD space origin '" + val + "'");
    } else if (key == "endian") {
      if (val == "big") big = true;
      else if (val != "little") fail(path, "unknown NRRD endian '" + val + "'");
    } else if (key == "encoding") {
      if (val == "gzip" || val == "gz") gz = true;
      else if (val == "ascii" || val == "text" || val == "txt") ascii = true;
      else if (val != "raw") fail(path, "unsupported NRRD encoding '" + val + "' (raw, gzip and ascii are)");
    } else if (key == "data file" || key == "datafile") {
      data_file = val;
    } else if (key == "byte skip" || key == "byteskip") {
      std::istringstream bs(val);
      if (!(bs >> byte_skip) || !bs.eof()) fail(path, "malformed NRRD byte skip '" + val + "'");
      if (byte_skip < 0) fail(path, "byte skip -1 is not supported");
      if (std::uint64_t(byte_skip) > kMaxFileBytes) fail(path, "NRRD byte skip " + val + " is beyond any file we read");
    }
  }
  if (!type) fail(path, "NRRD header has no type");
  if (sizes.empty()) fail(path, "NRRD header has no sizes");
  if (int(sizes.size()) != ndim)
    fail(path, "NRRD sizes has " + std::to_string(sizes.size()) + " entries for dimension " + std::to_string(ndim));
  if (!axis_spacing.empty() && int(axis_spacing.size()) != ndim) fail(path, "NRRD spacings has the wrong number of entries");
  if (!directions.empty() && int(directions.size()) != ndim) fail(path, "NRRD space directions has the wrong number of entries");
  // The spatial axes: all three, or the three besides a 4-D file's axis of size 1.
  std::vector<int> axes;
  for (int a = 0; a < ndim; ++a) axes.push_back(a);
  if (ndim == 4) {
    int drop = -1;
    for (int a = 0; a < 4 && drop < 0; ++a)
      if (sizes[std::size_t(a)] == 1 && (directions.empty() || directions[std::size_t(a)] == "none")) drop = a;
    if (drop < 0) fail(path, "4-dimensional NRRD needs an axis of size 1 (a scalar volume); only scalar volumes are supported");
    axes.erase(axes.begin() + drop);
  }
  Index3 dims{0, 0, 0};
  std::array<double, 3> spacing{1, 1, 1};
  for (int k = 0; k < 3; ++k) {
    const std::size_t a = std::size_t(axes[std::size_t(k)]);
    if (sizes[a] < 1 || sizes[a] > std::numeric_limits<int>::max())
      fail(path, "NRRD sizes '" + std::to_string(sizes[a]) + "': every dimension must be at least 1");
    dims[std::size_t(k)] = int(sizes[a]);
    // NRRD writes nan for an axis whose spacing is not known (teem's
    // "spacings: nan nan nan"): unit spacing, as with no field. A negative
    // spacing gives the axis a direction, which a grid does not keep (as for
    // MetaImage); zero is no grid and fails below, naming the header.
    if (!axis_spacing.empty() && !std::isnan(axis_spacing[a])) spacing[std::size_t(k)] = std::fabs(axis_spacing[a]);
    if (!directions.empty()) {
      const std::string& d = directions[a];
      std::array<double, 3> v;
      if (d.front() != '(' || d.back() != ')' || !parse_vector(d, v, true))
        fail(path, "malformed NRRD space directions entry '" + d + "'");
      spacing[std::size_t(k)] = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    }
  }
  for (int a = 0; a < 3; ++a) {
    if (!std::isfinite(spacing[a]) || !std::isfinite(origin[a]))
      fail(path, "NRRD spacing and origin must be finite (axis " + std::to_string(a) + ")");
    if (!(spacing[a] > 0)) fail(path, "NRRD spacing of axis " + std::to_string(a) + " is 0: samples would coincide");
  }
  std::string payload;
  std::string source = path;
  if (!data_file.empty()) {
    if (data_file == "LIST" || data_file.find('%') != std::string::npos)
      fail(path, "multi-file NRRD data is not supported");
    payload = read_data_file(path, data_file, gz || ascii ? kMaxFileBytes : expected_bytes(path, dims, *type, byte_skip),
                             source);
  } else {
    if (!header_ended) fail(path, "attached NRRD has no blank line before the data");
    payload = file.substr(std::min(pos, file.size()));
  }
  if (gz) {
    if (!is_gzip(payload)) fail(source, "encoding is gzip but the data is not gzip");
    try {
      payload = gunzip(source, payload, expected_bytes(path, dims, *type, byte_skip));
    } catch (const VolumeError& e) {
      if (source == path) throw;
      fail(path, std::string("data file ") + e.what());
    }
  }
  Volume v;
  v.dtype = *type;
  v.grid = ascii ? decode_text(source, payload, std::size_t(byte_skip), dims, spacing)
                 : decode(source, payload, std::size_t(byte_skip), dims, *type, big, spacing);
  v.grid.origin = origin;
  return v;
}

Volume load_nifti(const std::string& path) {
  // A .nii.gz is inflated in two steps: the header, then exactly as much as
  // the header says the volume holds (a bomb stops there).
  std::string raw = read_file_bytes(path, false);
  std::string b;
  if (is_gzip(raw)) {
    b = gunzip(path, raw, 352, true);
  } else {
    b = std::move(raw);
    raw.clear();
  }
  if (b.size() < 348) fail(path, "NIfTI header is truncated (" + std::to_string(b.size()) + " bytes)");
  const unsigned char* p = reinterpret_cast<const unsigned char*>(b.data());
  std::int32_t hdr = load_le<std::int32_t>(p, false);
  bool swap = false;
  if (hdr != 348) {
    if (load_le<std::int32_t>(p, true) != 348) fail(path, "not a NIfTI-1 file (sizeof_hdr != 348)");
    swap = true;
  }
  if (std::memcmp(p + 344, "n+1", 4) != 0 && std::memcmp(p + 344, "ni1", 4) != 0)
    fail(path, "not a NIfTI-1 file (bad magic)");
  if (std::memcmp(p + 344, "ni1", 4) == 0) fail(path, "NIfTI pair (.hdr/.img) is not supported");
  const std::int16_t ndim = load_le<std::int16_t>(p + 40, swap);
  Index3 dims{1, 1, 1};
  if (ndim < 1 || ndim > 7) fail(path, "NIfTI dim[0] = " + std::to_string(ndim) + " is invalid");
  for (int a = 0; a < 3 && a < ndim; ++a) dims[a] = load_le<std::int16_t>(p + 42 + 2 * a, swap);
  for (int a = 3; a < ndim; ++a)
    if (load_le<std::int16_t>(p + 42 + 2 * a, swap) > 1) fail(path, "NIfTI volumes with more than 3 dimensions are not supported");
  const std::int16_t code = load_le<std::int16_t>(p + 70, swap);
  DType t;
  switch (code) {
    case 2: t = DType::U8; break;
    case 4: t = DType::I16; break;
    case 8: t = DType::I32; break;
    case 16: t = DType::F32; break;
    case 64: t = DType::F64; break;
    case 256: t = DType::I8; break;
    case 512: t = DType::U16; break;
    case 768: t = DType::U32; break;
    default: fail(path, "unsupported NIfTI datatype " + std::to_string(code));
  }
  std::array<double, 3> spacing;
  for (int a = 0; a < 3; ++a) {
    spacing[a] = std::fabs(load_le<float>(p + 80 + 4 * a, swap));
    if (spacing[a] == 0) spacing[a] = 1;
    if (!std::isfinite(spacing[a])) fail(path, "NIfTI pixdim[" + std::to_string(a + 1) + "] is not finite");
  }
  const float vox = load_le<float>(p + 108, swap);
  // Bounded before any conversion to an integer (fuzz_volume_reader found a
  // vox_offset of 2e32, undefined to convert): no file we read is that long.
  if (!(vox >= 348) || vox != std::floor(vox) || double(vox) > double(kMaxFileBytes))
    fail(path, "NIfTI vox_offset " + std::to_string(vox) + " is invalid");
  const float slope = load_le<float>(p + 112, swap), inter = load_le<float>(p + 116, swap);
  if (std::isfinite(slope) && slope != 0 && !std::isfinite(inter)) fail(path, "NIfTI scl_inter is not finite");
  if (!raw.empty()) {
    b = gunzip(path, raw, expected_bytes(path, dims, t, std::int64_t(vox)));
    p = reinterpret_cast<const unsigned char*>(b.data());
  }
  Volume v;
  v.dtype = t;
  v.grid = decode(path, b, std::size_t(vox), dims, t, swap, spacing);
  if (std::isfinite(slope) && slope != 0 && (slope != 1 || inter != 0)) {
    for (float& x : v.grid.values) {
      const double y = double(x) * slope + inter;
      if (std::isnan(x)) continue;
      if (!(std::fabs(y) <= double(std::numeric_limits<float>::max())))
        fail(path, "NIfTI scl_slope/scl_inter take a sample beyond float's range");
      x = float(y);
    }
    v.dtype = DType::F32;
  }
  return v;
}

std::optional<DType> metaimage_type(const std::string& s) {
  if (s == "MET_UCHAR") return DType::U8;
  if (s == "MET_CHAR") return DType::I8;
  if (s == "MET_USHORT") return DType::U16;
  if (s == "MET_SHORT") return DType::I16;
  if (s == "MET_UINT") return DType::U32;
  if (s == "MET_INT") return DType::I32;
  if (s == "MET_FLOAT") return DType::F32;
  if (s == "MET_DOUBLE") return DType::F64;
  return std::nullopt;
}

// MetaImage (ITK's .mha with the data attached, .mhd with a data file):
// "Key = value" lines up to ElementDataFile, which must come last. Scalar
// images of 3 dimensions (more, if the extra ones have size 1); x fastest,
// as MetaImage stores them. Orientation (TransformMatrix) is not applied,
// as for NIfTI.
Volume load_metaimage(const std::string& path) {
  const std::string file = read_file_bytes(path, false);
  std::optional<DType> type;
  Index3 dims{0, 0, 0};
  bool have_dims = false, big = false, compressed = false, have_spacing = false;
  std::array<double, 3> spacing{1, 1, 1}, origin{0, 0, 0};
  std::string data_file;
  long long header_size = 0;
  std::size_t pos = 0;
  auto three = [&](const std::string& key, const std::string& val, std::array<double, 3>& out) {
    std::istringstream vs(val);
    if (!(vs >> out[0] >> out[1] >> out[2])) fail(path, "malformed MetaImage " + key + " '" + val + "'");
  };
  auto truth = [&](const std::string& key, std::string val) {
    std::transform(val.begin(), val.end(), val.begin(), ::tolower);
    if (val == "true" || val == "1") return true;
    if (val == "false" || val == "0") return false;
    fail(path, "MetaImage " + key + " must be True or False, got '" + val + "'");
  };
  while (data_file.empty()) {
    if (pos >= file.size()) fail(path, "MetaImage header has no ElementDataFile line");
    std::size_t eol = file.find('\n', pos);
    if (eol == std::string::npos) eol = file.size();
    std::string line = file.substr(pos, eol - pos);
    pos = std::min(file.size(), eol + 1);
    if (line.size() > 4096) fail(path, "MetaImage header line longer than 4096 bytes (not a MetaImage?)");
    line = trim(line);
    if (line.empty() || line[0] == '#') continue;
    const auto eq = line.find('=');
    if (eq == std::string::npos) fail(path, "malformed MetaImage header line: '" + line + "'");
    std::string key = trim(line.substr(0, eq)), val = trim(line.substr(eq + 1));
    std::string lkey = key;
    std::transform(lkey.begin(), lkey.end(), lkey.begin(), ::tolower);
    std::istringstream vs(val);
    if (lkey == "objecttype") {
      if (val != "Image") fail(path, "MetaImage ObjectType is '" + val + "', not Image");
    } else if (lkey == "ndims") {
      int n = 0;
      if (!(vs >> n) || n < 3 || n > 8) fail(path, "MetaImage NDims " + val + ": a volume needs 3");
    } else if (lkey == "dimsize") {
      if (!(vs >> dims[0] >> dims[1] >> dims[2])) fail(path, "malformed MetaImage DimSize '" + val + "'");
      for (long long extra; vs >> extra;)
        if (extra != 1) fail(path, "MetaImage DimSize '" + val + "': only 3-dimensional volumes are supported");
      have_dims = true;
    } else if (lkey == "elementtype") {
      type = metaimage_type(val);
      if (!type) fail(path, "unsupported MetaImage ElementType '" + val + "'");
    } else if (lkey == "elementnumberofchannels") {
      if (val != "1") fail(path, "MetaImage ElementNumberOfChannels " + val + ": only scalar volumes are supported");
    } else if (lkey == "binarydata") {
      if (!truth(key, val)) fail(path, "ASCII MetaImage data (BinaryData = False) is not supported");
    } else if (lkey == "binarydatabyteordermsb" || lkey == "elementbyteordermsb") {
      big = truth(key, val);
    } else if (lkey == "compresseddata") {
      compressed = truth(key, val);
    } else if (lkey == "elementspacing") {
      three(key, val, spacing);
      have_spacing = true;
    } else if (lkey == "elementsize") {
      if (!have_spacing) three(key, val, spacing);
    } else if (lkey == "offset" || lkey == "position" || lkey == "origin") {
      three(key, val, origin);
    } else if (lkey == "headersize") {
      if (!(vs >> header_size) || header_size < -1) fail(path, "malformed MetaImage HeaderSize '" + val + "'");
      if (header_size > static_cast<long long>(kMaxFileBytes)) fail(path, "MetaImage HeaderSize " + val + " is beyond any file we read");
    } else if (lkey == "elementdatafile") {
      if (val.empty()) fail(path, "MetaImage ElementDataFile is empty");
      data_file = val;
    }
  }
  for (int a = 0; a < 3; ++a)
    if (!std::isfinite(spacing[a]) || !std::isfinite(origin[a]))
      fail(path, "MetaImage spacing and origin must be finite (axis " + std::to_string(a) + ")");
  for (double& h : spacing) h = std::fabs(h);
  for (int a = 0; a < 3; ++a)
    if (!(spacing[a] > 0)) fail(path, "MetaImage spacing of axis " + std::to_string(a) + " is 0: samples would coincide");
  if (!type) fail(path, "MetaImage header has no ElementType");
  if (!have_dims) fail(path, "MetaImage header has no DimSize");
  const std::size_t volume_bytes = expected_bytes(path, dims, *type, 0) - 1;
  std::string payload, source = path;
  if (data_file == "LOCAL") {
    payload = file.substr(pos);
  } else {
    if (data_file.rfind("LIST", 0) == 0 || data_file.find('%') != std::string::npos)
      fail(path, "multi-file MetaImage data ('" + data_file + "') is not supported");
    // HeaderSize -1: the data is the file's last bytes, after a header of
    // any length.
    const bool any_length = compressed || header_size == -1;
    payload = read_data_file(path, data_file, any_length ? kMaxFileBytes : volume_bytes + std::size_t(header_size) + 1,
                             source);
  }
  if (compressed) {
    if (header_size > 0) payload.erase(0, std::min(payload.size(), std::size_t(header_size)));
    payload = gunzip(source, payload, volume_bytes, false, true);
    header_size = 0;
  } else if (header_size == -1) {
    if (payload.size() < volume_bytes) header_size = 0;  // decode() names the shortfall
    else header_size = static_cast<long long>(payload.size() - volume_bytes);
  }
  Volume v;
  v.dtype = *type;
  v.grid = decode(source, payload, std::size_t(header_size), dims, *type, big, spacing);
  v.grid.origin = origin;
  return v;
}

Volume load_raw(const std::string& path, const RawOptions& opt) {
  RawOptions o = opt;
  if (!o.dims || !o.dtype) {
    // NAME_XxYxZ_DTYPE.raw[.gz], as the shared data files are named.
    std::string base = std::filesystem::path(path).filename().string();
    if (ends_with(base, ".gz")) base.resize(base.size() - 3);
    if (ends_with(base, ".raw")) base.resize(base.size() - 4);
    const auto u2 = base.rfind('_');
    const auto u1 = u2 == std::string::npos || u2 == 0 ? std::string::npos : base.rfind('_', u2 - 1);
    if (u1 != std::string::npos) {
      std::string dimstr = base.substr(u1 + 1, u2 - u1 - 1);
      std::replace(dimstr.begin(), dimstr.end(), 'x', ' ');
      std::istringstream ds(dimstr);
      Index3 d;
      std::string rest;
      if (ds >> d[0] >> d[1] >> d[2] && !(ds >> rest) && !o.dims) o.dims = d;
      if (o.dims && !o.dtype) o.dtype = parse_dtype(base.substr(u2 + 1));
    }
  }
  if (!o.dims) fail(path, "raw volume needs --dims X Y Z (or a name like NAME_XxYxZ_uint8.raw)");
  if (!o.dtype) fail(path, "raw volume needs --dtype (uint8, int16, uint16, float32, ...)");
  const std::size_t need = expected_bytes(path, *o.dims, *o.dtype, 0);
  std::string b = read_file_bytes(path, false, kMaxFileBytes);
  if (is_gzip(b)) b = gunzip(path, b, need);
  else if (b.size() > need) fail(path, "data is longer than the header says: " + std::to_string(b.size()) +
                                           " bytes, expected " + std::to_string(need));
  Volume v;
  v.dtype = *o.dtype;
  v.grid = decode(path, b, 0, *o.dims, *o.dtype, o.big_endian, o.spacing);
  return v;
}

}  // namespace

std::string_view dtype_name(DType t) {
  switch (t) {
    case DType::U8: return "uint8";
    case DType::I8: return "int8";
    case DType::U16: return "uint16";
    case DType::I16: return "int16";
    case DType::U32: return "uint32";
    case DType::I32: return "int32";
    case DType::F32: return "float32";
    case DType::F64: return "float64";
  }
  return "?";
}

std::optional<DType> parse_dtype(std::string_view s) {
  for (DType t : {DType::U8, DType::I8, DType::U16, DType::I16, DType::U32, DType::I32, DType::F32, DType::F64})
    if (s == dtype_name(t)) return t;
  if (s == "float") return DType::F32;
  if (s == "double") return DType::F64;
  return std::nullopt;
}

std::size_t dtype_size(DType t) {
  switch (t) {
    case DType::U8: case DType::I8: return 1;
    case DType::U16: case DType::I16: return 2;
    case DType::U32: case DType::I32: case DType::F32: return 4;
    case DType::F64: return 8;
  }
  return 1;
}

std::string read_file_bytes(const std::string& path, bool gunzip_if_gz, std::size_t max_bytes) {
  std::error_code ec;
  const auto st = std::filesystem::status(path, ec);
  if (ec || !std::filesystem::exists(st)) fail(path, "no such file");
  if (std::filesystem::is_directory(st)) fail(path, "is a directory");
  // A device (/dev/zero) or a FIFO never ends: only regular files are read.
  if (!std::filesystem::is_regular_file(st)) fail(path, "is not a regular file (a device, FIFO or socket)");
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) fail(path, "cannot stat: " + ec.message());
  if (size > max_bytes)
    fail(path, "is " + std::to_string(size) + " bytes, more than the " + std::to_string(max_bytes) + " expected");
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path, "cannot open for reading");
  std::string b(std::size_t(size), '\0');
  in.read(b.data(), std::streamsize(size));
  if (in.gcount() != std::streamsize(size)) fail(path, "read error (the file changed while being read?)");
  if (gunzip_if_gz && is_gzip(b)) return gunzip(path, b, max_bytes);
  return b;
}

Volume load_volume(const std::string& path, const RawOptions& raw) {
  if (ends_with(path, ".nrrd") || ends_with(path, ".nhdr")) return load_nrrd(path);
  if (ends_with(path, ".nii") || ends_with(path, ".nii.gz")) return load_nifti(path);
  if (ends_with(path, ".mha") || ends_with(path, ".mhd")) return load_metaimage(path);
  return load_raw(path, raw);
}

void save_nrrd(const Grid& g, const std::string& path) {
  std::ofstream out(path, std::ios::binary);
  if (!out) throw VolumeError(path + ": cannot open for writing");
  out.precision(17);
  out << "NRRD0004\ntype: float\ndimension: 3\nspace dimension: 3\nsizes: " << g.dims[0] << " " << g.dims[1]
      << " " << g.dims[2] << "\nspace directions: (" << g.spacing[0] << ",0,0) (0," << g.spacing[1] << ",0) (0,0,"
      << g.spacing[2] << ")\nspace origin: (" << g.origin[0] << "," << g.origin[1] << "," << g.origin[2]
      << ")\nendian: little\nencoding: raw\n\n";
  out.write(reinterpret_cast<const char*>(g.values.data()), std::streamsize(g.values.size() * 4));
  if (!out) throw VolumeError(path + ": write failed");
}

}  // namespace isostream
