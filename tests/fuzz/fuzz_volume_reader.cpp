// libFuzzer target: the volume readers (io/volume_io.hpp) on files of every
// format they take: NRRD (attached and detached headers), NIfTI-1 plain and
// gzipped, raw and raw.gz with dims in the name, MetaImage attached (.mha)
// and detached (.mhd). The first byte picks the
// format; the rest is the file. A reader either throws a std::exception with
// a message or returns a grid whose sample count matches its dims.
#include <unistd.h>

#include <fstream>
#include <string>

#include "isostream/io/volume_io.hpp"

namespace {
const std::string& scratch() {
  static const std::string dir = [] {
    char tmpl[] = "/tmp/isostream-fuzz-volume-XXXXXX";
    return std::string(mkdtemp(tmpl));
  }();
  return dir;
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  static const char* names[] = {"v.nrrd", "v.nhdr", "v.nii", "v.nii.gz", "v_8x8x4_uint8.raw", "v_4x4x4_int16.raw.gz",
                                "v.mha", "v.mhd"};
  const std::string path = scratch() + "/" + names[data[0] % 8];
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data) + 1, std::streamsize(size - 1));
  }
  try {
    const isostream::Volume v = isostream::load_volume(path);
    const auto& g = v.grid;
    const std::size_t n = std::size_t(g.dims[0]) * std::size_t(g.dims[1]) * std::size_t(g.dims[2]);
    if (g.values.size() != n) __builtin_trap();
  } catch (const std::exception&) {
  }
  return 0;
}
