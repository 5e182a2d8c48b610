// Volume I/O: every shared volume loads with its documented dims and data
// checksum; each kind of malformed file gives its own clear error.
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <zlib.h>

#include <cstring>
#include <fstream>
#include <limits>

#include "isostream/io/volume_io.hpp"
#include "support/gzip.hpp"
#include "support/sha256.hpp"
#include "support/test_util.hpp"

namespace isostream {
namespace {

namespace fs = std::filesystem;
using test::gzip;

// Re-encodes loaded values in the file's own dtype (lossless for the integer
// types used here), so the checksum covers exactly what the loader produced.
std::string encode(const Volume& v) {
  std::string out;
  for (float f : v.grid.values) {
    switch (v.dtype) {
      case DType::U8: out.push_back(char(std::uint8_t(f))); break;
      case DType::I16: { const std::int16_t x = std::int16_t(f); out.append(reinterpret_cast<const char*>(&x), 2); break; }
      default: ADD_FAILURE() << "unexpected dtype";
    }
  }
  return out;
}

struct Shared {
  const char* file;
  Index3 dims;
  DType dtype;
  std::array<double, 3> spacing;
  // From shared/data/README.md: of the raw bytes, or for the NIfTI file of the
  // whole decompressed file (README's "payload" includes the 352-byte header).
  const char* sha256;
};

const Shared kShared[] = {
    {"lobster_kvs_120x120x34_uint8.nhdr", {120, 120, 34}, DType::U8, {1, 1, 1},
     "7ceac85945b61fcd5d701550504b95e17a18e82b967f76956aa46b929571d298"},
    {"lobster_kvs_120x120x34_uint8.raw", {120, 120, 34}, DType::U8, {1, 1, 1},
     "7ceac85945b61fcd5d701550504b95e17a18e82b967f76956aa46b929571d298"},
    {"boston_teapot_256x256x178_uint8.nhdr", {256, 256, 178}, DType::U8, {1, 1, 1},
     "e7b67180fe2d813bda6e9900ab21ea1a9b89069fab074e77996022b9512fab1e"},
    {"boston_teapot_256x256x178_uint8.raw.gz", {256, 256, 178}, DType::U8, {1, 1, 1},
     "e7b67180fe2d813bda6e9900ab21ea1a9b89069fab074e77996022b9512fab1e"},
    {"mri_head_vispy_256x256x256_uint8.nhdr", {256, 256, 256}, DType::U8, {1, 1, 1},
     "772f4379f558967fd32656e9b2bdc4e25c81327d5d842c698c2c4ac1f1dba8d8"},
    {"lidc2_chest_ct_256x256x133_uint8.nhdr", {256, 256, 133}, DType::U8, {1.40625, 1.40625, 2.5},
     "d697a46dadafc1b2e08b9c088e7e78b905c3ddfa602f397992f54cd593ec8b25"},
    {"headsq_quarter_64x64x93_int16.nhdr", {64, 64, 93}, DType::I16, {3.2, 3.2, 1.5},
     "74011a3339b1a56ca85c8c6920a46c0f80bddcc660bd9f78512888e06c496ce3"},
    {"headsq_quarter_64x64x93_int16.raw", {64, 64, 93}, DType::I16, {1, 1, 1},
     "74011a3339b1a56ca85c8c6920a46c0f80bddcc660bd9f78512888e06c496ce3"},
    {"HeadMRVolume_48x62x42_uint8.nhdr", {48, 62, 42}, DType::U8, {4, 4, 4},
     "714ff5b2db59d3867675d0f2419c24a71ed234985b39dc1ea83ee7d72110de4b"},
    {"itk_KmeansTest_T1_128x128x62_int16.nii.gz", {128, 128, 62}, DType::I16, {2, 2, 3},
     "829b54a4c2990a5b908825bfdd31d4213c087ee3e635f233926c42393d045be7"},
};

TEST(VolumeIo, EverySharedVolumeLoadsWithDocumentedDimsAndChecksum) {
  const fs::path dir = test::data_dir();
  if (!fs::exists(dir)) GTEST_SKIP() << "shared data not found at " << dir;
  for (const Shared& s : kShared) {
    SCOPED_TRACE(s.file);
    const Volume v = load_volume((dir / s.file).string());
    EXPECT_EQ(v.grid.dims, s.dims);
    EXPECT_EQ(v.dtype, s.dtype);
    for (int a = 0; a < 3; ++a) EXPECT_DOUBLE_EQ(v.grid.spacing[a], s.spacing[a]);
    EXPECT_EQ(v.grid.valid.count(), v.grid.size());
    const std::string name = s.file;
    if (name.ends_with(".nii.gz")) {
      const std::string whole = read_file_bytes((dir / s.file).string(), true);
      EXPECT_EQ(test::sha256_hex(whole), s.sha256);
      EXPECT_EQ(encode(v), whole.substr(352));
    } else {
      EXPECT_EQ(test::sha256_hex(encode(v)), s.sha256);
    }
  }
  // Every file in the folder is readable by one of the readers.
  for (const auto& entry : fs::directory_iterator(dir)) {
    const std::string name = entry.path().filename().string();
    if (name == "README.md") continue;
    EXPECT_NO_THROW(load_volume(entry.path().string())) << name;
  }
}

TEST(VolumeIo, Sha256KnownAnswer) {
  EXPECT_EQ(test::sha256_hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
}

class Malformed : public ::testing::Test {
 protected:
  fs::path dir = fs::temp_directory_path() / ("isostream_io_" + std::to_string(::getpid()));
  void SetUp() override { fs::create_directories(dir); }
  void TearDown() override { fs::remove_all(dir); }
  std::string write(const std::string& name, const std::string& bytes) {
    std::ofstream(dir / name, std::ios::binary) << bytes;
    return (dir / name).string();
  }
  // Expects a VolumeError naming the file and containing `what`.
  void expect_error(const std::string& path, const std::string& what, const RawOptions& raw = {}) {
    try {
      load_volume(path, raw);
      ADD_FAILURE() << path << " loaded but should fail with '" << what << "'";
    } catch (const VolumeError& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find(fs::path(path).filename().string()), std::string::npos) << msg;
      EXPECT_NE(msg.find(what), std::string::npos) << msg;
    }
  }
};

const std::string kHdr = "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 3 2\nencoding: raw\n";

TEST_F(Malformed, EachKindHasItsOwnError) {
  const std::string data24(24, '\x07');
  expect_error((dir / "missing.nrrd").string(), "no such file");
  expect_error(write("magic.nrrd", "NOTNRRD\n"), "missing NRRD000x magic");
  expect_error(write("trunc.nrrd", kHdr + "\n" + data24.substr(0, 20)), "data is truncated: need 24 bytes");
  expect_error(write("long.nrrd", kHdr + "\n" + data24 + "xx"), "longer than the header says");
  expect_error(write("type.nrrd", "NRRD0004\ntype: block\ndimension: 3\nsizes: 4 3 2\n\n"), "unsupported NRRD type 'block'");
  expect_error(write("dim.nrrd", "NRRD0004\ntype: uint8\ndimension: 5\nsizes: 4 3 2 1 1\n\n"), "only 3-dimensional");
  expect_error(write("dim4.nrrd", "NRRD0004\ntype: uint8\ndimension: 4\nsizes: 4 3 2 5\n\n"), "needs an axis of size 1");
  // Fewer space directions than axes (fuzz_volume_reader found this reading past the list).
  expect_error(write("dirs4.nrrd", "NRRD0004\ntype: uint8\ndimension: 4\nsizes: 2 5 2 1\nspace directions: (1,0,0) (0,1,0)\n\n"),
               "space directions has the wrong number of entries");
  expect_error(write("dimsizes.nrrd", "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 3\n\n"), "sizes has 2 entries");
  expect_error(write("text.nrrd", kHdr.substr(0, kHdr.find("encoding")) + "encoding: ascii\n\n1 2 3"), "need 24 ascii samples, have 3");
  {
    const std::string text_hdr = kHdr.substr(0, kHdr.find("encoding")) + "encoding: ascii\n\n";
    std::string ones;
    for (int k = 0; k < 25; ++k) ones += "1 ";
    expect_error(write("textlong.nrrd", text_hdr + ones), "longer than the header says");
    expect_error(write("textbad.nrrd", text_hdr + "1 2 x3"), "sample 2 is not a number");
  }
  expect_error(write("nosizes.nrrd", "NRRD0004\ntype: uint8\ndimension: 3\n\n"), "no sizes");
  expect_error(write("enc.nrrd", "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 3 2\nencoding: bzip2\n\n"), "unsupported NRRD encoding 'bzip2'");
  expect_error(write("notgz.nrrd", "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 3 2\nencoding: gzip\n\n" + data24), "not gzip");
  const std::string gz = gzip(data24);
  expect_error(write("gztrunc.raw.gz", gz.substr(0, gz.size() / 2)), "gzip data is truncated", RawOptions{Index3{4, 3, 2}, DType::U8});
  std::string bad = gz;
  bad[12] ^= 0x5a;
  bad[13] ^= 0x33;
  expect_error(write("gzbad.raw.gz", bad), "gzip data is corrupt", RawOptions{Index3{4, 3, 2}, DType::U8});
  expect_error(write("nodims.raw", data24), "needs --dims");
  expect_error(write("nodtype.raw", data24), "needs --dtype", RawOptions{Index3{4, 3, 2}, std::nullopt});
  expect_error(write("detached.nhdr", "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 3 2\ndata file: gone.raw\n"), "gone.raw: no such file");
  expect_error(write("short.nii", std::string(100, '\0')), "NIfTI header is truncated");
  std::string nii(352 + 24, '\0');
  const std::int32_t h = 348;
  std::memcpy(nii.data(), &h, 4);
  expect_error(write("magic.nii", nii), "bad magic");
  std::memcpy(nii.data() + 344, "n+1", 4);
  const std::int16_t dims[4] = {3, 4, 3, 2}, code = 1024;
  std::memcpy(nii.data() + 40, dims, 8);
  std::memcpy(nii.data() + 70, &code, 2);
  const float vox = 352;
  std::memcpy(nii.data() + 108, &vox, 4);
  expect_error(write("dtype.nii", nii), "unsupported NIfTI datatype 1024");
  const std::int16_t u8 = 2;
  std::memcpy(nii.data() + 70, &u8, 2);
  EXPECT_EQ(load_volume(write("ok.nii", nii)).grid.dims, (Index3{4, 3, 2}));
  expect_error(write("trunc.nii", nii.substr(0, 360)), "data is truncated");

  // Found by fuzz_volume_reader: header numbers that made undefined
  // conversions or non-finite grids, now each a clear error.
  std::string far = nii;
  const float huge = 2e32f;
  std::memcpy(far.data() + 108, &huge, 4);
  expect_error(write("vox.nii", far), "vox_offset");
  std::string inf_pixdim = nii;
  const float inf = std::numeric_limits<float>::infinity();
  std::memcpy(inf_pixdim.data() + 84, &inf, 4);
  expect_error(write("pixdim.nii", inf_pixdim), "pixdim[2] is not finite");
  std::string scaled = nii;
  const float slope = 1e38f;
  std::memcpy(scaled.data() + 112, &slope, 4);
  std::memset(scaled.data() + 352, 200, 24);
  expect_error(write("scaled.nii", scaled), "beyond float's range");
  expect_error(write("skip.nrrd", kHdr + "byte skip: 12abc\n\n" + data24), "malformed NRRD byte skip '12abc'");
  expect_error(write("bigskip.nrrd", kHdr + "byte skip: 99999999999999999\n\n" + data24), "beyond any file");
  expect_error(write("dir.nrrd", kHdr + "space directions: (1e200,0,0) (0,1e200,0) (0,0,1e200)\n\n" + data24),
               "spacing and origin must be finite");
  // A zero spacing is the header's fault, and the error names the header
  // (not the detached data file the grid is decoded from).
  write("zero.raw", data24);
  expect_error(write("zero.nhdr", kHdr + "spacings: 1 0 1\ndata file: zero.raw\n"), "spacing of axis 1 is 0");
  expect_error(write("zerodir.nrrd", kHdr + "space directions: (1,0,0) (0,1,0) (0,0,0)\n\n" + data24),
               "spacing of axis 2 is 0");
}

// `prefix` then `zeros` zero bytes, gzipped in 1 MiB steps (never holding the
// plaintext, so a test can watch its own peak memory).
std::string gzip_zeros(const std::string& prefix, std::size_t zeros, const std::string& suffix = {}) {
  z_stream zs{};
  deflateInit2(&zs, 1, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY);
  std::string out, chunk(1 << 20, '\0'), buf(1 << 16, '\0');
  auto pump = [&](const char* data, std::size_t n, int flush) {
    zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(data));
    zs.avail_in = uInt(n);
    do {
      zs.next_out = reinterpret_cast<Bytef*>(buf.data());
      zs.avail_out = uInt(buf.size());
      deflate(&zs, flush);
      out.append(buf.data(), buf.size() - zs.avail_out);
    } while (zs.avail_out == 0);
  };
  pump(prefix.data(), prefix.size(), Z_NO_FLUSH);
  for (std::size_t left = zeros; left > 0;) {
    const std::size_t n = std::min(left, chunk.size());
    pump(chunk.data(), n, Z_NO_FLUSH);
    left -= n;
  }
  pump(suffix.data(), suffix.size(), Z_NO_FLUSH);
  pump(nullptr, 0, Z_FINISH);
  deflateEnd(&zs);
  return out;
}

long peak_rss_kb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss;
}

TEST_F(Malformed, APayloadBeyond4GiBInflatesWhole) {
  // zlib counts its output window in 32 bits: inflating more than 4 GiB in
  // one call once wrapped and looped for ever. A 5 GiB payload (float64
  // 1024 x 1024 x 640) must come back whole, its last sample included.
#if defined(__SANITIZE_ADDRESS__)
  GTEST_SKIP() << "needs 8 GiB of plain memory: run in the Release pass only";
#endif
  long avail_kib = 0;
  {
    std::ifstream in("/proc/meminfo");
    for (std::string key; in >> key;) {
      if (key == "MemAvailable:") { in >> avail_kib; break; }
      in.ignore(1 << 10, '\n');
    }
  }
  if (avail_kib < 12L << 20) GTEST_SKIP() << "needs 12 GiB available, " << (avail_kib >> 20) << " GiB are";
  const std::size_t samples = std::size_t(1024) * 1024 * 640;
  const double last = 42.5;
  const std::string tail(reinterpret_cast<const char*>(&last), 8);
  write("big.raw.gz", gzip_zeros("", samples * 8 - 8, tail));
  const std::string hdr = write("big.nhdr", "NRRD0004\ntype: double\ndimension: 3\nsizes: 1024 1024 640\n"
                                            "encoding: gzip\ndata file: big.raw.gz\n");
  const Grid g = load_volume(hdr).grid;
  ASSERT_EQ(g.size(), samples);
  EXPECT_EQ(g.values.back(), 42.5f);
  EXPECT_EQ(g.values[samples / 2], 0.0f);
}

TEST_F(Malformed, DecompressionBombsStopAtTheSizeTheHeaderImplies) {
  // 256 MiB of zeros in about 1 MiB of gzip, claimed to be a 4x3x2 volume.
  const long before = peak_rss_kb();
  const std::string bomb = gzip_zeros("", std::size_t(256) << 20);
  ASSERT_LT(bomb.size(), std::size_t(4) << 20);
  expect_error(write("bomb_4x3x2_uint8.raw.gz", bomb), "inflates to more than the 25 bytes");
  expect_error(write("bomb.nhdr", "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 3 2\nencoding: gzip\ndata file: bomb_4x3x2_uint8.raw.gz\n"),
               "inflates to more than the 25 bytes");
  // NIfTI: a valid 352-byte header for 4x3x2 uint8, then the bomb's zeros.
  std::string hdr(352, '\0');
  const std::int32_t h = 348;
  std::memcpy(hdr.data(), &h, 4);
  std::memcpy(hdr.data() + 344, "n+1", 4);
  const std::int16_t dims[4] = {3, 4, 3, 2}, u8 = 2;
  std::memcpy(hdr.data() + 40, dims, 8);
  std::memcpy(hdr.data() + 70, &u8, 2);
  const float vox = 352;
  std::memcpy(hdr.data() + 108, &vox, 4);
  expect_error(write("bomb.nii.gz", gzip_zeros(hdr, std::size_t(256) << 20)), "inflates to more than the 377 bytes");
  EXPECT_EQ(load_volume(write("fine.nii.gz", gzip(hdr + std::string(24, '\x05')))).grid.dims, (Index3{4, 3, 2}));
  // None of that allocated the inflated sizes.
  EXPECT_LT(peak_rss_kb() - before, 64 * 1024) << "KiB";
}

TEST_F(Malformed, DevicesFifosAndAbsurdDimsAreRefusedNotRead) {
  expect_error("/dev/zero", "not a regular file", RawOptions{Index3{2, 2, 2}, DType::U8});
  const std::string fifo = (dir / "pipe").string();
  ASSERT_EQ(mkfifo(fifo.c_str(), 0600), 0);
  expect_error(fifo, "not a regular file", RawOptions{Index3{2, 2, 2}, DType::U8});
  expect_error(write("fifo.nhdr", "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 2 2\ndata file: pipe\n"), "not a regular file");
  expect_error(write("zero.nhdr", "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 2 2\ndata file: /dev/zero\n"), "not a regular file");
  // Dims whose product overflows 64 bits, or needs far more than the budget:
  // a clear error with the size, before any allocation.
  expect_error(write("huge.raw", "x"), "would need", RawOptions{Index3{4194304, 4194304, 1048576}, DType::U8});
  expect_error(write("big.nrrd", "NRRD0004\ntype: float\ndimension: 3\nsizes: 4096 4096 4096\nencoding: raw\n\n"), "would need");
  EXPECT_THROW(make_grid({2048, 2048, 2048}), std::length_error);
}

TEST_F(Malformed, GoodFilesRoundTrip) {
  std::string data;
  for (int i = 0; i < 24; ++i) data.push_back(char(i));
  const Volume a = load_volume(write("att.nrrd", kHdr + "spacings: 0.5 2 3\n\n" + data));
  EXPECT_EQ(a.grid.values[23], 23.0f);
  EXPECT_DOUBLE_EQ(a.grid.spacing[2], 3.0);
  write("d.raw.gz", gzip(data));
  const Volume b = load_volume(write("d.nhdr", "NRRD0005\ntype: unsigned char\ndimension: 3\nsizes: 4 3 2\n"
                                                "space directions: (0,0.5,0) (2,0,0) (0,0,3)\nencoding: gzip\ndata file: d.raw.gz\n"));
  EXPECT_EQ(b.grid.values, a.grid.values);
  EXPECT_DOUBLE_EQ(b.grid.spacing[0], 0.5);
  const Volume c = load_volume(write("vol_4x3x2_uint8.raw", data));
  EXPECT_EQ(c.grid.values, a.grid.values);
  // A scalar volume saved with a vector axis of size 1 (4-D, "none" direction, nan spacing), and as ascii.
  const Volume v4 = load_volume(write("v4.nrrd", "NRRD0004\ntype: uint8\ndimension: 4\nsizes: 1 4 3 2\n"
                                                 "space directions: none (0.5,0,0) (0,2,0) (0,0,3)\nencoding: raw\n\n" + data));
  EXPECT_EQ(v4.grid.dims, (Index3{4, 3, 2}));
  EXPECT_EQ(v4.grid.values, a.grid.values);
  EXPECT_EQ(v4.grid.spacing, a.grid.spacing);
  const Volume v4s = load_volume(write("v4s.nrrd", "NRRD0004\ntype: uint8\ndimension: 4\nsizes: 4 3 2 1\n"
                                                   "spacings: 0.5 2 3 nan\nencoding: raw\n\n" + data));
  EXPECT_EQ(v4s.grid.values, a.grid.values);
  EXPECT_EQ(v4s.grid.spacing, a.grid.spacing);
  // teem writes nan for a spatial axis whose spacing is unknown: unit
  // spacing. A negative spacing keeps its magnitude (the grid has no
  // directions), as MetaImage's does.
  const Volume un = load_volume(write("un.nrrd", kHdr + "spacings: nan -2 3\n\n" + data));
  EXPECT_EQ(un.grid.values, a.grid.values);
  EXPECT_EQ(un.grid.spacing, (std::array<double, 3>{1, 2, 3}));
  std::string text;
  for (int i = 0; i < 24; ++i) text += std::to_string(i) + (i % 4 == 3 ? "\n" : " ");
  const Volume t = load_volume(write("t.nrrd", kHdr.substr(0, kHdr.find("encoding")) + "spacings: 0.5 2 3\nencoding: ascii\n\n" + text));
  EXPECT_EQ(t.grid.values, a.grid.values);
  const Volume tn = load_volume(write("tn.nrrd", "NRRD0004\ntype: float\ndimension: 3\nsizes: 2 1 1\nencoding: text\n\n-1.5e2 nan\n"));
  EXPECT_EQ(tn.grid.values[0], -150.0f);
  EXPECT_FALSE(tn.grid.valid.get(1));  // a NaN in the text is a dropout
  Grid g = a.grid;
  g.origin = {-1.25, 0.5, 3};
  g.valid.set(5, false);
  g.values[5] = std::numeric_limits<float>::quiet_NaN();
  save_nrrd(g, (dir / "out.nrrd").string());
  const Volume d = load_volume((dir / "out.nrrd").string());
  EXPECT_EQ(d.grid.spacing, g.spacing);
  EXPECT_EQ(d.grid.origin, g.origin);
  EXPECT_FALSE(d.grid.valid.get(5));  // a dropout stays a dropout
  EXPECT_EQ(d.grid.valid.count(), g.size() - 1);
  EXPECT_EQ(d.grid.values[6], g.values[6]);
}

// ITK's MetaImage: attached (.mha) and detached (.mhd), raw and zlib data,
// either byte order, HeaderSize -1; the same samples, spacing and origin as
// the NRRD file that says the same. And each kind of bad header has its own
// error.
TEST_F(Malformed, MetaImageLoadsLikeItsNrrdTwin) {
  std::string data;
  for (int i = 0; i < 24; ++i) data.push_back(char(i));
  const Volume nrrd = load_volume(write("twin.nrrd", kHdr + "spacings: 0.5 2 3\n\n" + data));
  const std::string head = "ObjectType = Image\nNDims = 3\nDimSize = 4 3 2\nElementSpacing = 0.5 2 3\n"
                           "Offset = -1 0.5 7\nElementType = MET_UCHAR\n";
  const Volume local = load_volume(write("a.mha", head + "ElementDataFile = LOCAL\n" + data));
  EXPECT_EQ(local.grid.dims, (Index3{4, 3, 2}));
  EXPECT_EQ(local.grid.values, nrrd.grid.values);
  EXPECT_EQ(local.grid.spacing, nrrd.grid.spacing);
  EXPECT_EQ(local.grid.origin, (std::array<double, 3>{-1, 0.5, 7}));
  EXPECT_EQ(local.dtype, DType::U8);

  write("d.raw", data);
  EXPECT_EQ(load_volume(write("d.mhd", head + "ElementDataFile = d.raw\n")).grid.values, nrrd.grid.values);
  write("skip.raw", "some header bytes" + data);
  EXPECT_EQ(load_volume(write("skip.mhd", head + "HeaderSize = -1\nElementDataFile = skip.raw\n")).grid.values,
            nrrd.grid.values);
  // zlib (not gzip), as ITK writes CompressedData.
  std::string z(compressBound(uLong(data.size())), '\0');
  uLongf zn = uLongf(z.size());
  ASSERT_EQ(compress2(reinterpret_cast<Bytef*>(z.data()), &zn, reinterpret_cast<const Bytef*>(data.data()), uLong(data.size()), 9), Z_OK);
  z.resize(zn);
  EXPECT_EQ(load_volume(write("z.mha", head + "CompressedData = True\nCompressedDataSize = " + std::to_string(zn) +
                                           "\nElementDataFile = LOCAL\n" + z)).grid.values,
            nrrd.grid.values);
  // Big-endian int16 with a negative sample, in a 4-D header whose 4th axis has size 1.
  std::string be;
  for (int i = 0; i < 24; ++i) {
    const std::int16_t v = std::int16_t(i * 100 - 1000);
    be.push_back(char((std::uint16_t(v) >> 8) & 0xFF));
    be.push_back(char(std::uint16_t(v) & 0xFF));
  }
  const Volume b = load_volume(write("be.mha", "NDims = 4\nDimSize = 4 3 2 1\nElementType = MET_SHORT\n"
                                               "BinaryDataByteOrderMSB = True\nElementDataFile = LOCAL\n" + be));
  EXPECT_EQ(b.grid.values[0], -1000.0f);
  EXPECT_EQ(b.grid.values[23], 1300.0f);
  EXPECT_EQ(b.dtype, DType::I16);

  expect_error(write("nofile.mha", head), "no ElementDataFile");
  expect_error(write("notype.mha", "DimSize = 4 3 2\nElementDataFile = LOCAL\n" + data), "no ElementType");
  expect_error(write("rgb.mha", head + "ElementNumberOfChannels = 3\nElementDataFile = LOCAL\n" + data),
               "only scalar volumes");
  expect_error(write("long.mha", "DimSize = 4 3 2\nElementType = MET_LONG\nElementDataFile = LOCAL\n" + data),
               "unsupported MetaImage ElementType 'MET_LONG'");
  expect_error(write("fourd.mha", "NDims = 4\nDimSize = 4 3 2 5\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n" + data),
               "only 3-dimensional");
  expect_error(write("ascii.mha", head + "BinaryData = False\nElementDataFile = LOCAL\n" + data), "ASCII MetaImage");
  expect_error(write("list.mhd", head + "ElementDataFile = LIST\n"), "multi-file MetaImage");
  expect_error(write("trunc.mha", head + "ElementDataFile = LOCAL\n" + data.substr(0, 20)), "data is truncated");
  expect_error(write("ztrunc.mha", head + "CompressedData = True\nElementDataFile = LOCAL\n" + z.substr(0, z.size() / 2)),
               "data is truncated");
  expect_error(write("garbage.mha", head + "this line has no equals sign\n"), "malformed MetaImage header line");
  expect_error(write("gone.mhd", head + "ElementDataFile = nowhere.raw\n"), "no such file");
  expect_error(write("zero.mha", "DimSize = 4 3 2\nElementSpacing = 1 1 0\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n" + data),
               "spacing of axis 2 is 0");
  expect_error(write("nan.mha", "DimSize = 4 3 2\nElementSpacing = 1 nan 1\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n" + data),
               "malformed MetaImage ElementSpacing");
}

// A MetaImage header beside one of the shared volumes' raw files reads the
// same samples as the NRRD header that ships with it.
TEST_F(Malformed, AMetaImageHeaderOnASharedVolumeReadsWhatItsNrrdHeaderReads) {
  const fs::path data = test::data_dir();
  if (!fs::exists(data / "headsq_quarter_64x64x93_int16.raw")) GTEST_SKIP() << "shared data not found at " << data;
  const Volume nrrd = load_volume((data / "headsq_quarter_64x64x93_int16.nhdr").string());
  const Volume meta = load_volume(write("headsq.mhd", "ObjectType = Image\nNDims = 3\nDimSize = 64 64 93\n"
                                                      "ElementSpacing = 3.2 3.2 1.5\nElementType = MET_SHORT\n"
                                                      "ElementDataFile = " + (data / "headsq_quarter_64x64x93_int16.raw").string() + "\n"));
  EXPECT_EQ(meta.grid.dims, nrrd.grid.dims);
  EXPECT_EQ(meta.grid.spacing, nrrd.grid.spacing);
  EXPECT_EQ(meta.grid.values, nrrd.grid.values);
}

}  // namespace
}  // namespace isostream
