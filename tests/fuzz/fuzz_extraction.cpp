// libFuzzer target: the offline pipeline (core/surface.hpp: fill, classify,
// Marching Cubes, every estimator) on small grids of arbitrary data, the
// volumes a hostile or broken file can hand `isostream extract` once it has
// been read: NaN, infinities, denormals, values near FLT_MAX, samples on the
// isovalue, missing samples anywhere, any spacing.
//
// Input: 8 header bytes, then samples.
//   0-2  dims (1 + byte % 12 each)
//   3    spacing per axis, 2 bits each: 1, 0.5, 7, 1e-3
//   4    estimator (% 5, kEstimators order), bit 3 one-sided central,
//        bits 4-5 LSN face rule, bit 6 LSN raw average, bit 7 tie rule
//   5    bit 0 missing policy (hole / estimate), bits 1-2 fill radius,
//        bits 3-4 threads (1-3), bit 5: samples are raw floats (4 bytes)
//        rather than bytes (value - 128)
//   6-7  isovalue, as (byte6 - 128) + byte7 / 256
//   then a validity bit per sample (bytes, LSB first), then the samples
//   (short input: the rest are valid zeros)
// Checks, trapping on failure: triangle indices name vertices; positions and
// normals are finite; positions lie in the grid's box; the whole-grid
// extraction with normals gives the per-vertex estimators' bits (central,
// auto, LSN) and the same bits on 1 and on 2-3 threads (every estimator).
#include <cmath>
#include <cstdint>
#include <cstring>

#include "isostream/extract_normals.hpp"
#include "isostream/surface.hpp"

namespace {

void check(bool ok) {
  if (!ok) __builtin_trap();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace isostream;
  if (size < 8) return 0;
  const Index3 dims{1 + data[0] % 12, 1 + data[1] % 12, 1 + data[2] % 12};
  static const double kSpacing[4] = {1, 0.5, 7, 1e-3};
  Grid g = make_grid(dims, {kSpacing[data[3] & 3], kSpacing[(data[3] >> 2) & 3], kSpacing[(data[3] >> 4) & 3]},
                     {-1.5, 0, 2});
  NormalOptions opt;
  opt.method = kEstimators[data[4] % 5];
  opt.central_one_sided = (data[4] >> 3) & 1;
  const int rule = (data[4] >> 4) & 3;
  opt.lsn_face_rule = rule == 1 ? LsnFaceRule::IsolateBelow : rule == 2 ? LsnFaceRule::Asymptotic : LsnFaceRule::IsolateAbove;
  opt.lsn_average = (data[4] >> 6) & 1 ? LsnAverage::Raw : LsnAverage::Unit;
  opt.tet_tie = (data[4] >> 7) & 1 ? TetTie::Average : TetTie::Nearest;
  SurfaceOptions so;
  so.normals = opt;
  so.missing = data[5] & 1 ? MissingPolicy::Estimate : MissingPolicy::Hole;
  so.estimate_radius = 1 + ((data[5] >> 1) & 3) % 3;
  so.threads = 1 + ((data[5] >> 3) & 3) % 3;
  const bool raw = (data[5] >> 5) & 1;
  const float iso = float(int(data[6]) - 128) + float(data[7]) / 256.0f;

  const std::size_t n = g.size();
  std::size_t at = 8;
  const std::size_t mask_bytes = (n + 7) / 8;
  for (std::size_t p = 0; p < n; ++p) {
    const std::size_t b = at + p / 8;
    if (b < size) g.valid.set(p, (data[b] >> (p % 8)) & 1);
  }
  at += mask_bytes;
  for (std::size_t p = 0; p < n; ++p) {
    if (raw) {
      if (at + 4 > size) break;
      std::memcpy(&g.values[p], data + at, 4);
      at += 4;
    } else {
      if (at >= size) break;
      g.values[p] = float(int(data[at++]) - 128);
    }
  }

  SurfaceStats st;
  const Mesh m = extract_surface(g, iso, so, &st);
  const std::size_t nv = m.keys.size();
  check(m.positions.size() == nv && m.normals.size() == nv);
  check(m.flags.empty() || m.flags.size() == nv);
  for (std::uint32_t t : m.triangles) check(t < nv);
  check(m.triangles.size() % 3 == 0);
  for (std::size_t v = 0; v < nv; ++v) {
    const Vec3f x = m.positions[v], nn = m.normals[v];
    check(std::isfinite(x.x) && std::isfinite(x.y) && std::isfinite(x.z));
    check(std::isfinite(nn.x) && std::isfinite(nn.y) && std::isfinite(nn.z));
    for (int d = 0; d < 3; ++d) {
      const double lo = g.origin[std::size_t(d)], hi = lo + (dims[std::size_t(d)] - 1) * g.spacing[std::size_t(d)];
      const double c = d == 0 ? x.x : d == 1 ? x.y : x.z, slack = 1e-6 * (hi - lo) + 1e-6;
      check(c >= lo - slack && c <= hi + slack);
    }
  }
  check(st.normals.vertices == nv);

  // The sweep against the per-vertex estimators, on the grid the pipeline
  // extracted (filled when estimating), at 1 and at so.threads threads.
  Grid filled;
  if (so.missing == MissingPolicy::Estimate) filled = fill_missing(g, so.estimate_radius, nullptr, 1);
  const Grid& used = so.missing == MissingPolicy::Estimate ? filled : g;
  const Classes cls = classify(used, iso);
  Mesh ref = extract(used, cls, iso, 1);
  check(ref.keys == m.keys && ref.triangles == m.triangles);
  estimate_mesh_normals(used, cls, iso, ref, opt, 1);
  // The spline types sum up to four terms in another order than the
  // per-vertex path, and on hostile data terms can cancel, so only the
  // estimators that do the per-vertex arithmetic are held to it here
  // (tests/test_normals.cpp bounds the spline types on real surfaces).
  const bool exact = opt.method == Estimator::Central || opt.method == Estimator::Auto || opt.method == Estimator::Lsn;
  Mesh first;
  for (int threads : {1, so.threads}) {
    Mesh got;
    ExtractNormalsBuffers buffers;
    extract_with_normals(used, cls, iso, opt, threads, got, buffers);
    check(got.keys == ref.keys && got.normals.size() == ref.normals.size());
    if (exact) check(nv == 0 || std::memcmp(got.normals.data(), ref.normals.data(), nv * sizeof(Vec3f)) == 0);
    if (threads == 1) first = got;  // and any thread count gives the 1-thread bits
    else check(nv == 0 || std::memcmp(got.normals.data(), first.normals.data(), nv * sizeof(Vec3f)) == 0);
  }
  return 0;
}
