// fill_rules: other rules for a lost sample's value, beside our fill (the
// kriging of missing.hpp), on one volume at one D2 dropout rate: the
// figures behind docs/ALGORITHMS.md's tables of nonlinear rules and of the
// present-taps oracle. Each rule replaces the kriging value of every lost
// interior sample it can estimate (the rest keep kriging's); the surface is
// extracted and shaded with auto and measured against the complete data as
// the streaming section measures it (streaming.hpp): crossings kept, RMS
// angle to complete-data central differences at them, area ratio, and the
// residual of the lost samples.
//   isostream-fill-rules VOLUME P ISO [ISO ...]
// e.g. isostream-fill-rules lobster_kvs_120x120x34_uint8.nhdr 0.05 40 60 128
//
// The pair rules read the 13 opposite pairs (d, -d) of the 3x3x3 block
// whose two samples both have data (each pair's mean is exact on a linear
// field): the pair with the smallest difference (the isophote direction, as
// edge-directed image interpolation picks it), the median of the means, the
// means weighted by 1 / (diff^2 + eps^2) with eps = k x the median diff, and
// that blended with kriging by the spread of the diffs.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <string>
#include <unordered_map>
#include <vector>

#include "isostream/eval/accuracy.hpp"
#include "isostream/eval/prediction_floor.hpp"
#include "isostream/eval/streaming.hpp"
#include "isostream/io/volume_io.hpp"
#include "isostream/marching_cubes.hpp"
#include "isostream/missing.hpp"
#include "isostream/normals.hpp"
#include "isostream/sparse.hpp"

using namespace isostream;

namespace {

// One lost sample's view: the means and differences of its pairs with data.
struct Pairs {
  double mean[13], diff[13];
  int n = 0;
};

using PairRule = std::function<double(Pairs&, double kriging)>;

double weighted(const Pairs& s, double k) {
  double sorted[13];
  std::copy(s.diff, s.diff + s.n, sorted);
  std::nth_element(sorted, sorted + s.n / 2, sorted + s.n);
  const double eps = k * sorted[s.n / 2] + 1e-9;
  double sw = 0, sv = 0;
  for (int t = 0; t < s.n; ++t) {
    const double w = 1 / (s.diff[t] * s.diff[t] + eps * eps);
    sw += w;
    sv += w * s.mean[t];
  }
  return sv / sw;
}

Grid apply_pair_rule(const Grid& dropped, const Grid& kriged, const PairRule& rule) {
  Grid out = kriged;
  const auto& d = dropped.dims;
  for (int z = 1; z + 1 < d[2]; ++z)
    for (int y = 1; y + 1 < d[1]; ++y)
      for (int x = 1; x + 1 < d[0]; ++x) {
        const std::size_t q = dropped.index(x, y, z);
        if (dropped.valid.get(q) || !kriged.valid.get(q)) continue;
        Pairs s;
        for (int k = 0; k <= 1; ++k)
          for (int j = -1; j <= 1; ++j)
            for (int i = -1; i <= 1; ++i) {
              if (k == 0 && (j < 0 || (j == 0 && i <= 0))) continue;  // one of each opposite pair
              const std::size_t a = dropped.index(x + i, y + j, z + k), b = dropped.index(x - i, y - j, z - k);
              if (!dropped.valid.get(a) || !dropped.valid.get(b)) continue;
              s.mean[s.n] = 0.5 * (double(dropped.values[a]) + dropped.values[b]);
              s.diff[s.n] = std::abs(double(dropped.values[a]) - dropped.values[b]);
              ++s.n;
            }
        if (s.n > 0) out.values[q] = float(rule(s, kriged.values[q]));
      }
  return out;
}

struct Figures {
  double crossings, rms, area, residual;
};

Figures measure(const Grid& complete, const Grid& dropped, const Grid& filled, float iso) {
  const Classes ref_cls = classify(complete, iso);
  const Mesh ref = extract(complete, ref_cls, iso);
  const std::vector<Vec3> ref_cd = eval::reference_central(complete, iso, ref);
  std::unordered_map<std::uint64_t, std::size_t> index;
  for (std::size_t i = 0; i < ref.vertex_count(); ++i) index.emplace(ref.keys[i], i);
  const Classes cls = classify(filled, iso);
  Mesh m = extract(filled, cls, iso);
  NormalOptions no;
  no.method = Estimator::Auto;
  estimate_mesh_normals(filled, cls, iso, m, no);
  std::size_t common = 0, n = 0;
  double sum2 = 0;
  for (std::size_t i = 0; i < m.vertex_count(); ++i) {
    auto it = index.find(m.keys[i]);
    if (it == index.end()) continue;
    ++common;
    const Vec3 r = ref_cd[it->second], v = to_d(m.normals[i]);
    if (!(norm(r) > 0) || !(norm(v) > 0)) continue;
    const double a = angle_between(v, r);
    sum2 += a * a;
    ++n;
  }
  return {double(common) / double(std::max<std::size_t>(1, ref.vertex_count())), std::sqrt(sum2 / double(std::max<std::size_t>(1, n))),
          eval::surface_area(m) / eval::surface_area(ref), eval::estimate_residual(complete, dropped, filled)};
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 4) {
    std::fprintf(stderr, "usage: isostream-fill-rules VOLUME P ISO [ISO ...]\n");
    return 2;
  }
  const Grid complete = load_volume(argv[1]).grid;
  const double p = std::atof(argv[2]);
  std::vector<float> isos;
  for (int a = 3; a < argc; ++a) isos.push_back(float(std::atof(argv[a])));
  const Grid dropped = dropout_d2(complete, p, 7);
  const Grid kriged = fill_missing(dropped, kDefaultEstimateRadius);

  struct Rule {
    const char* name;
    Grid filled;
  };
  std::vector<Rule> rules;
  rules.push_back({"kriging (ours)", kriged});
  rules.push_back({"smallest-difference pair", apply_pair_rule(dropped, kriged, [](Pairs& s, double) {
                     return s.mean[std::min_element(s.diff, s.diff + s.n) - s.diff];
                   })});
  rules.push_back({"median of pair means", apply_pair_rule(dropped, kriged, [](Pairs& s, double) {
                     std::nth_element(s.mean, s.mean + s.n / 2, s.mean + s.n);
                     return s.mean[s.n / 2];
                   })});
  rules.push_back({"weighted pairs, eps = median diff", apply_pair_rule(dropped, kriged, [](Pairs& s, double) { return weighted(s, 1); })});
  rules.push_back({"weighted pairs, eps = 3 x median diff", apply_pair_rule(dropped, kriged, [](Pairs& s, double) { return weighted(s, 3); })});
  rules.push_back({"weighted pairs blended with kriging", apply_pair_rule(dropped, kriged, [](Pairs& s, double kv) {
                     const double lo = *std::min_element(s.diff, s.diff + s.n), hi = *std::max_element(s.diff, s.diff + s.n);
                     const double spread = std::min(1.0, (hi - lo) / (hi + 1e-9));
                     return spread * weighted(s, 1) + (1 - spread) * kv;
                   })});
  rules.push_back({"present-taps oracle", eval::apply_present_tap_predictor(complete, dropped, kriged)});

  std::printf("%s, D2 p = %g, seed 7; per isovalue: crossings kept / auto RMS (rad) / area ratio; then the residual\n",
              argv[1], p);
  for (const Rule& r : rules) {
    std::printf("%-40s", r.name);
    double residual = 0;
    for (float iso : isos) {
      const Figures f = measure(complete, dropped, r.filled, iso);
      std::printf(" | iso %g: %.4f / %.4f / %.4f", iso, f.crossings, f.rms, f.area);
      residual = f.residual;
    }
    std::printf(" | residual %.3f\n", residual);
  }
}
