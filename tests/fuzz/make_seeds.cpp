// Writes the fuzz targets' seed corpora (committed under tests/fuzz/corpus/):
// real messages made by the project's own encoders, small volume files of
// every format, and config files like the daemon's. Rerun after a wire or
// format change:  build-fuzz/tests/fuzz/make_seeds tests/fuzz/corpus [shared/data]

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>

#include "isostream/io/volume_io.hpp"
#include "isostream/proto/codec.hpp"
#include "isostream/proto/transport.hpp"
#include "support/gzip.hpp"

namespace fs = std::filesystem;
using namespace isostream;

namespace {
void put(const fs::path& dir, const std::string& name, const std::string& bytes) {
  fs::create_directories(dir);
  std::ofstream(dir / name, std::ios::binary) << bytes;
}
std::string u8(int v) { return std::string(1, char(v)); }
template <class T>
std::string pod(T v) {
  std::string s(sizeof v, '\0');
  std::memcpy(s.data(), &v, sizeof v);
  return s;
}
using isostream::test::gzip;
// A NIfTI-1 single file: 348-byte header, 4 bytes of extension flag, data.
std::string nifti(int nx, int ny, int nz) {
  std::string h(352, '\0');
  auto set = [&](std::size_t off, auto v) { std::memcpy(h.data() + off, &v, sizeof v); };
  set(0, std::int32_t(348));
  set(40, std::int16_t(3));
  set(42, std::int16_t(nx));
  set(44, std::int16_t(ny));
  set(46, std::int16_t(nz));
  set(70, std::int16_t(2));   // datatype uint8
  set(72, std::int16_t(8));   // bitpix
  set(80, 1.0f);              // pixdim[1..3]
  set(84, 1.0f);
  set(88, 1.0f);
  set(108, 352.0f);           // vox_offset
  std::memcpy(h.data() + 344, "n+1\0", 4);
  for (int i = 0; i < nx * ny * nz; ++i) h += char(i * 7);
  return h;
}

// A header as a real sender makes it, with a fixed send time instead of the
// clock, so that running make_seeds again writes the same bytes.
std::string fixed_header(proto::Kind kind, std::uint64_t epoch, std::uint64_t seq) {
  proto::Header h = proto::make_header(kind, epoch, seq);
  h.sent_unix_ns = 1'800'000'000'000'000'000ull;
  return proto::encode_header(h);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::cerr << "usage: make_seeds CORPUS_DIR [SHARED_DATA_DIR]\n";
    return 2;
  }
  const fs::path out = argv[1];

  // Frames: the three parts of real gateway messages, laid out as the frame
  // target reads its input (dims, part count, parts with a length byte).
  {
    proto::SensorFrame f;
    f.gateway_id = "gw1";
    f.frame_seq = 7;
    f.in_order = true;
    f.box = {{2, 3, 4}, {4, 4, 2}};
    for (int i = 0; i < 32; ++i) f.samples.push_back(i % 5 == 0 ? NAN : float(i) * 0.25f);
    const std::string topic = proto::frame_topic("gw1");
    const std::string header = fixed_header(proto::Kind::Frame, 0, 0);
    int k = 0;
    for (auto enc : {proto::SampleEncoding::Dense, proto::SampleEncoding::Sparse}) {
      const std::string payload = proto::encode_frame(f, enc);
      // FuzzedDataProvider takes integers from the end of the input and
      // strings from the front; these seeds only need to be near real ones.
      put(out / "fuzz_frame_decoder", "frame" + std::to_string(k++),
          topic + "\\" + header + "\\" + payload + u8(3) + u8(16) + u8(16) + u8(16));
    }
  }
  // Every decoder: selector byte + a real encoding.
  {
    proto::BrickMessage b;
    b.coords = {1, 2, 3};
    b.version = 4;
    b.mesh.keys = {1, 2, 3};
    b.mesh.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
    b.mesh.normals = {{0, 0, 1}, {0, 0, 1}, {0, 0, 0}};
    b.mesh.triangles = {0, 1, 2};
    b.mesh.flags = {0, 1, 0};
    proto::GridInfo g;
    g.dims = {32, 32, 32};
    g.isovalue = 0.5f;
    g.brick_size = 8;
    g.epoch = 99;
    proto::Control c;
    c.isovalue = 1.5f;
    c.estimator = Estimator::Lsn;
    const fs::path d = out / "fuzz_wire_decoders";
    put(d, "brick", u8(0) + proto::encode_brick(b));
    put(d, "grid_info", u8(1) + proto::encode_grid_info(g));
    put(d, "heartbeat", u8(2) + proto::encode_heartbeat({12, 3}));
    put(d, "snapshot_end", u8(3) + proto::encode_snapshot_end({5, 99}));
    put(d, "request_error", u8(4) + proto::encode_request_error({"no such thing"}));
    put(d, "snapshot_request", u8(5) + proto::encode_snapshot_request({"M/00/"}));
    put(d, "control", u8(6) + proto::encode_control(c));
    put(d, "control_reply", u8(7) + proto::encode_control_reply({true, "", 100}));
    put(d, "stream_query", u8(8) + proto::encode_stream_query({"gw1", 0}));
    put(d, "ack", u8(9) + proto::encode_ack({"gw1", 0, 41, 41, true, false}));
    put(d, "header", u8(10) + fixed_header(proto::Kind::Brick, 99, 5));
  }
  // Volumes: selector byte (0 nrrd, 1 nhdr, 2 nii, 3 nii.gz, 4 raw 8x8x4 uint8, 5 raw.gz 4x4x4 int16,
  // 6 mha, 7 mhd).
  {
    const fs::path d = out / "fuzz_volume_reader";
    Grid grid;
    grid.dims = {4, 3, 2};
    grid.values.assign(24, 0.f);
    grid.valid.assign(24, true);
    for (int i = 0; i < 24; ++i) grid.values[std::size_t(i)] = float(i);
    const fs::path tmp = fs::temp_directory_path() / "isostream-make-seeds.nrrd";
    save_nrrd(grid, tmp.string());
    std::ifstream in(tmp, std::ios::binary);
    put(d, "nrrd", u8(0) + std::string(std::istreambuf_iterator<char>(in), {}));
    fs::remove(tmp);
    put(d, "nhdr", u8(1) + "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: v.raw\n\n");
    put(d, "nii", u8(2) + nifti(3, 2, 2));
    put(d, "nii_gz", u8(3) + gzip(nifti(2, 2, 2)));
    std::string raw8(8 * 8 * 4, '\0');
    for (std::size_t i = 0; i < raw8.size(); ++i) raw8[i] = char(i);
    put(d, "raw", u8(4) + raw8);
    std::string raw16;
    for (int i = 0; i < 64; ++i) raw16 += pod(std::int16_t(i * 100 - 3000));
    put(d, "raw_gz", u8(5) + gzip(raw16));
    put(d, "mha", u8(6) + "ObjectType = Image\nNDims = 3\nDimSize = 4 3 2\nElementSpacing = 1 2 3\n"
                          "ElementType = MET_SHORT\nBinaryDataByteOrderMSB = False\nElementDataFile = LOCAL\n" +
                          raw16.substr(0, 48));
    put(d, "mhd", u8(7) + "ObjectType = Image\nNDims = 3\nDimSize = 2 2 2\nElementType = MET_UCHAR\n"
                          "HeaderSize = -1\nElementDataFile = v.raw\n");
    // The real headers of the shared volumes (their data files stay behind).
    if (argc > 2)
      for (const auto& e : fs::directory_iterator(argv[2]))
        if (e.path().extension() == ".nhdr") {
          std::ifstream h(e.path(), std::ios::binary);
          put(d, "shared_" + e.path().stem().string(), u8(1) + std::string(std::istreambuf_iterator<char>(h), {}));
        }
  }
  // Config files as the daemon reads them (TOML: even first byte; INI: odd).
  {
    const fs::path d = out / "fuzz_config_file";
    put(d, "toml", "# isostreamd settings\nfield = \"six-peaks\"\nn = 48\niso = 0.25\ndims = [4, 5, 6]\nstate-reset = true\n");
    put(d, "ini", "\x01\n[default]\nfield=sphere\nn=32\nframes=tcp://*:5558\n");
  }
  // Grids for the pipeline (fuzz_extraction.cpp's layout): a byte-valued
  // ball with dropouts under each estimator, and raw floats with NaN,
  // infinities, denormals, values near FLT_MAX and samples on the isovalue.
  {
    const fs::path d = out / "fuzz_extraction";
    const char* names[5] = {"auto", "central", "lsn", "spline", "edge_trilinear"};
    for (int e = 0; e < 5; ++e) {
      // dims 8^3, spacing 1 / 0.5 / 7, estimator e, estimate with radius 2 on 2 threads, iso 0.5
      std::string s = u8(7) + u8(7) + u8(7) + u8(0x24) + u8(e) + u8(1 | 1 << 1 | 1 << 3) + u8(128) + u8(128);
      for (int b = 0; b < 64; ++b) s += u8(b % 5 == 0 ? 0xef : 0xff);
      for (int z = 0; z < 8; ++z)
        for (int y = 0; y < 8; ++y)
          for (int x = 0; x < 8; ++x) {
            const int r2 = (x - 4) * (x - 4) + (y - 3) * (y - 3) + (z - 4) * (z - 4);
            s += u8(128 + std::max(-128, std::min(127, 9 - r2)));
          }
      put(d, std::string("ball_") + names[e], s);
    }
    std::string s = u8(3) + u8(3) + u8(3) + u8(0x1b) + u8(2) + u8(1 | 1 << 3 | 1 << 5) + u8(128) + u8(0);
    s += std::string(8, '\xff');
    const float special[] = {0.f, NAN, INFINITY, -INFINITY, 3.4e38f, -3.4e38f, 1e-45f, -1e-40f, 1.f, -1.f};
    for (int p = 0; p < 64; ++p) s += pod(special[p % 10] * (p % 3 == 0 ? 1.f : -1.f));
    put(d, "raw_hostile", s);
  }
  std::cout << "seeds written under " << out << "\n";
  return 0;
}
