// The evaluation's predictions, from computed numbers on small inputs
// (N = 32 fields, one small volume): what ALGORITHMS.md §12 says must hold.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>

#include "isostream/eval/experiments.hpp"
#include "isostream/eval/prediction_floor.hpp"
#include "isostream/eval/report.hpp"
#include "isostream/eval/streaming.hpp"
#include "isostream/eval/timeline.hpp"
#include "isostream/eval/volume_study.hpp"
#include "isostream/fields.hpp"
#include "isostream/io/volume_io.hpp"
#include "isostream/missing.hpp"
#include "isostream/random.hpp"
#include "isostream/sparse.hpp"
#include "support/test_util.hpp"

namespace isostream::eval {
namespace {

TEST(Eval, CentralBeatsSparseEstimatorsOnSmoothFieldsWithAFullGrid) {
  for (Field f : {Field::SixPeaks, Field::Flower, Field::Peaks, Field::Sphere}) {
    Results r;
    field_accuracy(f, 32, r);
    const std::string d(field_info(f).name);
    const double cd = r.get("field", d, "n=32", "central", "rms");
    const double sp = r.get("field", d, "n=32", "spline", "rms");
    const double lsn = r.get("field", d, "n=32", "lsn", "rms");
    EXPECT_LT(cd, sp) << d;
    EXPECT_LT(cd, lsn) << d;
    EXPECT_GT(r.get("field", d, "n=32", "spline", "vertices"), 1000) << d;
  }
}

TEST(Eval, LsnFailsAndSplineNeverDoesOnQuantisedData) {
  Grid g = sample_field(Field::MarschnerLobb, 32);
  const float iso = quantize_u8(g, 0);
  Results r;
  undefined_counts("ml-u8", g, iso, r);
  const std::string p = "iso=" + std::to_string(int(iso));
  EXPECT_GT(r.get("undefined", "ml-u8", p, "lsn", "undefined"), 0);
  EXPECT_EQ(r.get("undefined", "ml-u8", p, "spline", "undefined"), 0);
  EXPECT_EQ(r.get("undefined", "ml-u8", p, "edge-trilinear", "undefined"), 0);
  // Float data: no value equals the isovalue, LSN is always defined.
  Results f;
  undefined_counts("ml", sample_field(Field::MarschnerLobb, 32), 0, f);
  EXPECT_EQ(f.get("undefined", "ml", "iso=0", "lsn", "undefined"), 0);
}

TEST(Eval, ErrorRisesWithNoise) {
  Results r;
  for (double k : {0.0025, 0.01, 0.05}) noise_study(Field::SixPeaks, 32, k, 1, r);
  for (const char* m : {"central", "lsn", "spline"}) {
    const double a = r.get("noise", "six-peaks", "k=0.25%", m, "rms"), b = r.get("noise", "six-peaks", "k=1%", m, "rms"),
                 c = r.get("noise", "six-peaks", "k=5%", m, "rms");
    EXPECT_LT(a, b) << m;
    EXPECT_LT(b, c) << m;
  }
}

TEST(Eval, D1DropoutsLeaveLsnUnchangedKeepSplineDefinedAndBreakCentral) {
  // LSN reads only vertex positions and classes, so dropping non-support
  // samples cannot change it. The spline reads its apex's neighbours, which
  // may be non-support samples: it falls back (ALGORITHMS.md §6.6), so it changes but
  // stays defined. (ALGORITHMS.md §10.5 says both are unaffected; that is wrong for
  // the spline, see docs/ALGORITHMS.md.)
  Results r;
  dropout_study(Field::SixPeaks, 32, false, 0.0, 1, r);
  dropout_study(Field::SixPeaks, 32, false, 0.5, 1, r);
  EXPECT_DOUBLE_EQ(r.get("dropout-d1", "six-peaks", "p=0", "lsn", "rms"), r.get("dropout-d1", "six-peaks", "p=0.5", "lsn", "rms"));
  EXPECT_EQ(r.get("dropout-d1", "six-peaks", "p=0.5", "spline", "undefined"), 0);
  EXPECT_NE(r.get("dropout-d1", "six-peaks", "p=0", "spline", "rms"), r.get("dropout-d1", "six-peaks", "p=0.5", "spline", "rms"));
  EXPECT_EQ(r.get("dropout-d1", "six-peaks", "p=0", "central", "undefined"), 0);
  EXPECT_GT(r.get("dropout-d1", "six-peaks", "p=0.5", "central", "undefined"), 100);
  // D2 makes holes.
  dropout_study(Field::SixPeaks, 32, true, 0.1, 1, r);
  EXPECT_GT(r.get("dropout-d2", "six-peaks", "p=0.1", "all", "hole_cells"), 0);
  EXPECT_EQ(r.get("dropout-d2", "six-peaks", "p=0.1", "spline", "undefined"), 0);
}

TEST(Eval, RealVolumeSparseEstimatorsAreComparableAndCdBreaksOnTheSparseGrid) {
  const auto path = test::data_dir() / "HeadMRVolume_48x62x42_uint8.nhdr";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << "shared data not found";
  const Grid g = load_volume(path.string()).grid;
  const auto risk = at_risk_cases(LsnFaceRule::IsolateAbove, M_PI / 2);
  Results r;
  ASSERT_TRUE(real_volume_iso("head-mr", g, 60, risk, r));
  const double s = r.get("real", "head-mr", "iso=60", "spline", "rms"), l = r.get("real", "head-mr", "iso=60", "lsn", "rms");
  EXPECT_GT(s, 0.05);
  EXPECT_LT(s, 1.2);
  EXPECT_LT(std::abs(s - l) / l, 0.3);  // same ballpark, as in the paper's Tables 1-2
  EXPECT_GT(r.get("real", "head-mr", "iso=60", "central-sparse", "undefined"), 0);
  EXPECT_EQ(r.get("real", "head-mr", "iso=60", "spline", "undefined"), 0);
}

TEST(Eval, AtRiskSetNeedsAFaceRuleConflict) {
  // ALGORITHMS.md §10.4: with the LSN face rule matched to the table no case diverges
  // by 90 degrees; with the default (opposite) rule some do.
  const auto matched = at_risk_cases(LsnFaceRule::IsolateBelow, M_PI / 2);
  const auto opposite = at_risk_cases(LsnFaceRule::IsolateAbove, M_PI / 2);
  EXPECT_EQ(std::count(matched.begin(), matched.end(), true), 0);
  const auto n = std::count(opposite.begin(), opposite.end(), true);
  EXPECT_GT(n, 0);
  EXPECT_LT(n, 146);
  // Only cases with an ambiguous face can conflict.
  for (int k = 0; k < 256; ++k) {
    if (opposite[std::size_t(k)]) {
      EXPECT_GT(mc_table().cases[std::size_t(k)].ambiguous_faces, 0) << k;
    }
  }
}

TEST(Eval, QuickRunWritesReportTablesAndPictures) {
  const auto out = std::filesystem::temp_directory_path() / ("isostream_eval_" + std::to_string(::getpid()));
  EvalConfig cfg;
  cfg.quick = true;
  cfg.out_dir = out.string();
  cfg.data_dir = test::data_dir().string();
  cfg.jobs = 2;
  const Results r = run_all(cfg);
  EXPECT_GT(r.rows().size(), 200u);
  for (const char* f : {"RESULTS.md", "results.tsv", "img/dropout-d2-six-peaks.svg", "img/noise-marschner-lobb.svg"})
    EXPECT_TRUE(std::filesystem::exists(out / f)) << f;
  std::ifstream in(out / "RESULTS.md");
  const std::string md((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  for (const char* h : {"Table 1", "Table 3", "Table 5", "Per-base-topology", "dropout-d1", "Ablations",
                        "Streaming over time"})
    EXPECT_NE(md.find(h), std::string::npos) << h;
  std::filesystem::remove_all(out);
}

// Streaming over time on a field that holds still, sent as frames with 20 %
// dropouts, bursts and failure windows into the daemon's own surface: the
// default estimation (space-time) keeps each lost sample's last value, so it
// keeps what hold keeps, and more of the surface than estimating from the
// neighbours alone, with normals closer to the complete data's.
TEST(Eval, OnAStillFieldSpaceTimeKeepsWhatHoldKeepsAndMoreThanSpatial) {
  const auto src = gateway::make_field_source(Field::MarschnerLobb, 32, gateway::Evolution::None, 8);
  TimelineCase c;
  c.dataset = "ml";
  c.p = 0.2;
  c.evolve = gateway::Evolution::None;
  c.sweeps = 8;
  c.measured = 2;
  Results r;
  timeline_study(*src, c, r);
  auto get = [&](const char* method, const char* metric) {
    for (const Row& row : r.rows())
      if (row.experiment == "timeline" && row.method == method && row.metric == metric) return row.value;
    ADD_FAILURE() << method << " " << metric << " missing";
    return std::nan("");
  };
  EXPECT_GE(get("space-time", "crossings_kept"), get("hold", "crossings_kept") - 0.002);
  EXPECT_GT(get("space-time", "crossings_kept"), get("spatial", "crossings_kept") + 0.02);
  EXPECT_LT(get("space-time", "rms_vs_cd"), get("spatial", "rms_vs_cd"));
  EXPECT_LT(get("hole", "crossings_kept"), 0.9);  // the faults were real
  EXPECT_FALSE(timeline_report(r).empty());
}

// The prediction floor the streaming section reports: on a smooth field the
// oracle predicts a dropped sample almost exactly, and our fill is close to
// it; add independent noise of sigma to every sample and neither can get
// below sigma, since the noise of the dropped sample is in none of its
// neighbours. That is the claim the report's floor table rests on.
TEST(Eval, NoEstimateFromNeighboursBeatsTheNoiseOfTheMissingSample) {
  Grid smooth;
  smooth.dims = {40, 36, 32};
  smooth.values.resize(smooth.size());
  smooth.valid = BitMask(smooth.size(), true);
  for (int z = 0; z < 32; ++z)
    for (int y = 0; y < 36; ++y)
      for (int x = 0; x < 40; ++x)
        smooth.values[smooth.index(x, y, z)] = float(50 * std::sin(0.15 * x) * std::cos(0.11 * y) + 0.2 * z * z);
  for (const double sigma : {0.0, 4.0}) {
    Grid complete = smooth;
    for (std::size_t p = 0; p < complete.size(); ++p) complete.values[p] += float(sigma * gaussian(11, 3, p));
    const Grid dropped = dropout_d2(complete, 0.05, 7);
    const Grid ours = fill_missing(dropped, kDefaultEstimateRadius);
    const LinearPredictor lp = fit_linear_predictor(complete);
    EXPECT_EQ(lp.weights.size(), lp.taps.size() + 1);
    EXPECT_GT(lp.samples, 10000u);
    const double r_ours = estimate_residual(complete, dropped, ours);
    const double r_oracle = estimate_residual(complete, dropped, apply_linear_predictor(lp, complete, dropped, ours));
    if (sigma == 0) {
      EXPECT_LT(r_oracle, 0.1) << "a smooth field is predictable";
      EXPECT_LT(r_ours, 0.1);
    } else {
      EXPECT_GT(r_oracle, 0.95 * sigma) << "the oracle cannot know the dropped sample's noise";
      EXPECT_GT(r_ours, 0.95 * sigma);
      EXPECT_LT(r_oracle, 1.6 * sigma) << "but it does not add much to it";
    }
  }
}

// A sweep plot's axes fit the lines it draws: rows of a method it does not
// draw (the report keeps more methods than each plot shows) change nothing.
TEST(Eval, ASweepPlotIgnoresTheRowsOfMethodsItDoesNotDraw) {
  Results drawn;
  for (double p : {0.01, 0.05, 0.2}) {
    drawn.add({"s", "vol", "p=" + std::to_string(p), "a", "m", 1 - p});
    drawn.add({"s", "vol", "p=" + std::to_string(p), "b", "m", 0.5 - p});
  }
  Results more = drawn;
  more.add({"s", "vol", "p=0.05", "c", "m", 100.0});  // would set the y axis
  more.add({"s", "vol", "p=9", "c", "m", 0.1});       // would set the x axis
  const std::vector<std::string> methods{"a", "b"};
  const std::string want = sweep_svg(drawn, "s", "vol", "t", "p", methods, "m", "y");
  EXPECT_EQ(sweep_svg(more, "s", "vol", "t", "p", methods, "m", "y"), want);
  EXPECT_NE(sweep_svg(more, "s", "vol", "t", "p", {"a", "b", "c"}, "m", "y"), want);
}

// The surface oracle: fitted over support_points (the endpoints of crossed
// edges), it is the least-squares predictor of those samples, so on them it
// beats the volume-wide fit (whose error is mostly that of the flat
// regions); it is applied to those samples only; and with no surface at all
// it has no weights and changes nothing.
TEST(Eval, TheSurfaceOracleIsTheBestLinearPredictorOfTheSamplesOnTheSurface) {
  Grid complete;
  complete.dims = {40, 36, 32};
  complete.values.resize(complete.size());
  complete.valid = BitMask(complete.size(), true);
  for (std::size_t p = 0; p < complete.size(); ++p) {
    const Index3 c = complete.coords(p);
    complete.values[p] = float(50 * std::sin(0.15 * c[0]) * std::cos(0.11 * c[1]) + 0.2 * c[2] * c[2] +
                               4.0 * gaussian(11, 3, p));
  }
  const float iso = 20;
  const BitMask surface = support_points(complete, classify(complete, iso));
  Grid none = complete;  // every sample lost, none with a value yet
  none.valid = BitMask(complete.size(), false);
  std::fill(none.values.begin(), none.values.end(), std::numeric_limits<float>::quiet_NaN());
  const LinearPredictor lp = fit_surface_predictor(complete, surface), global = fit_linear_predictor(complete);
  ASSERT_EQ(lp.weights.size(), lp.taps.size() + 1);
  const Grid by_surface = apply_surface_predictor(lp, surface, complete, none, none);
  const Grid by_global = apply_surface_predictor(global, surface, complete, none, none);
  std::size_t on = 0;
  for (std::size_t p = 0; p < complete.size(); ++p) {
    const Index3 c = complete.coords(p);
    bool inner = true;
    for (int a = 0; a < 3; ++a) inner &= c[a] >= 2 && c[a] + 2 < complete.dims[a];
    const bool want = inner && surface.get(p);
    ASSERT_EQ(by_surface.valid.get(p), want) << p;
    on += want;
  }
  EXPECT_GT(on, 1000u);
  EXPECT_EQ(lp.samples, on) << "the fit reads every surface sample of a grid this size";
  const double r_surface = estimate_residual(complete, none, by_surface);
  const double r_global = estimate_residual(complete, none, by_global);
  EXPECT_LE(r_surface, r_global * (1 + 1e-9));
  EXPECT_GT(r_surface, 0.95 * 4.0) << "and it cannot know the noise either";
  const BitMask nothing = support_points(complete, classify(complete, 1e6f));
  EXPECT_EQ(nothing.count(), 0u);
  const LinearPredictor empty = fit_surface_predictor(complete, nothing);
  EXPECT_TRUE(empty.weights.empty());
  EXPECT_EQ(apply_surface_predictor(empty, nothing, complete, none, none).valid.count(), 0u);
}

// The present-taps oracle: a lost sample whose taps all have data gets the
// volume-wide oracle's prediction (the same normal equations); one with
// taps lost too is still predicted from the rest, exactly on a linear field;
// only interior samples with a tap with data change.
TEST(Eval, ThePresentTapsOracleFitsTheTapsThatHaveData) {
  Grid linear;
  linear.dims = {30, 28, 26};
  linear.values.resize(linear.size());
  linear.valid = BitMask(linear.size(), true);
  Grid noisy = linear;
  for (std::size_t p = 0; p < linear.size(); ++p) {
    const Index3 c = linear.coords(p);
    linear.values[p] = float(3.0 * c[0] - 2.0 * c[1] + 0.5 * c[2] + 10);
    noisy.values[p] = float(20 * std::sin(0.2 * c[0]) * std::cos(0.15 * c[1]) + 0.1 * c[2] * c[2] + 3.0 * gaussian(5, 1, p));
  }
  const Grid dropped = dropout_d2(linear, 0.2, 3);
  Grid none = dropped;  // the fallback: no value anywhere lost
  const Grid got = apply_present_tap_predictor(linear, dropped, none);
  std::size_t predicted = 0, with_lost_taps = 0;
  for (std::size_t p = 0; p < linear.size(); ++p) {
    if (dropped.valid.get(p)) continue;
    const Index3 c = linear.coords(p);
    bool inner = true;
    for (int a = 0; a < 3; ++a) inner &= c[a] >= 2 && c[a] + 2 < linear.dims[a];
    ASSERT_EQ(got.valid.get(p), inner) << p;  // at 20 %, every interior sample has a tap with data
    if (!inner) continue;
    ++predicted;
    EXPECT_NEAR(got.values[p], linear.values[p], 1e-3) << p;
    bool lost = false;
    for (int dz = -1; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) lost |= !dropped.valid.get(linear.index(c[0] + dx, c[1] + dy, c[2] + dz)) && (dx || dy || dz);
    with_lost_taps += lost;
  }
  EXPECT_GT(predicted, 1000u);
  EXPECT_GT(with_lost_taps, predicted / 2) << "most have lost neighbours at 20 %";

  // On a noisy field, a lone lost sample (all its taps have data) gets the
  // volume-wide oracle's value.
  Grid lone = noisy;
  const std::size_t p = noisy.index(15, 14, 13);
  lone.valid.set(p, false);
  lone.values[p] = std::numeric_limits<float>::quiet_NaN();
  const float present = apply_present_tap_predictor(noisy, lone, lone).values[p];
  const float global = apply_linear_predictor(fit_linear_predictor(noisy), noisy, lone, lone).values[p];
  EXPECT_FLOAT_EQ(present, global);
  EXPECT_GT(std::abs(present - noisy.values[p]), 0.0f) << "and it does not know the sample's noise";
}

// `isostream eval --volume`: the streaming measurement on files it was not
// built for. Two volumes whose names collide stay apart; the rows are those
// streaming_study gives the same case (so the seed and isovalues reach it);
// estimation keeps more of the surface than holes; auto is never undefined;
// the report has a section per volume.
TEST(Eval, TheVolumeStudyMeasuresAnyVolumeFileLikeTheStreamingSection) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("isostream_volume_study_" + std::to_string(::getpid()));
  fs::create_directories(dir / "a");
  fs::create_directories(dir / "b");
  // An 8-bit ball with a bumpy rim: integer data, a closed surface.
  Grid g = sample_field(Field::Sphere, 24);
  for (std::size_t p = 0; p < g.size(); ++p) {
    const Index3 c = g.coords(p);
    g.values[p] = std::round(std::clamp(128.0 - 160.0 * g.values[p] + 6.0 * std::sin(0.9 * c[0] + 0.4 * c[1]), 0.0, 255.0));
  }
  save_nrrd(g, (dir / "a" / "ball.nrrd").string());
  save_nrrd(g, (dir / "b" / "ball.nrrd").string());
  const Grid loaded = load_volume((dir / "a" / "ball.nrrd").string()).grid;

  const std::vector<float> isos = volume_study_isovalues(loaded);
  ASSERT_EQ(isos.size(), 3u);
  EXPECT_TRUE(isos[0] < isos[1] && isos[1] < isos[2]);
  for (float v : isos) {
    EXPECT_EQ(v, std::round(v));
    EXPECT_GT(v, 0.0f);
    EXPECT_LT(v, 255.0f);
  }
  EXPECT_EQ(volume_study_name("x/y/scan.nii.gz"), "scan");
  EXPECT_EQ(volume_study_name("lobster_kvs_120x120x34_uint8.raw.gz"), "lobster_kvs_120x120x34_uint8");

  VolumeStudyConfig cfg;
  cfg.files = {(dir / "a" / "ball.nrrd").string(), (dir / "b" / "ball.nrrd").string()};
  cfg.dropouts = {0.1};
  cfg.seed = 9;
  cfg.oracle = false;
  cfg.pictures = false;
  cfg.out_dir = (dir / "out").string();
  const Results r = run_volume_study(cfg);

  Results direct;
  streaming_study(loaded, StreamingCase{"ball", isos[1], 0.1, 9, -1, false},
                  {{MissingPolicy::Hole, Estimator::Spline}, {MissingPolicy::Estimate, Estimator::Spline},
                   {MissingPolicy::Estimate, Estimator::Auto}},
                  direct);
  std::size_t matched = 0;
  for (const Row& d : direct.rows()) {
    for (const char* name : {"ball", "ball-2"}) {
      const double v = r.get("streaming", name, d.param, d.method, d.metric);
      if (std::isnan(d.value)) EXPECT_TRUE(std::isnan(v)) << name << " " << d.method << " " << d.metric;
      else EXPECT_EQ(v, d.value) << name << " " << d.param << " " << d.method << " " << d.metric;
      ++matched;
    }
  }
  EXPECT_GT(matched, 20u);
  for (float iso : isos) {
    std::size_t found = 0;
    for (const Row& row : r.rows())
      if (row.dataset == "ball" && row.metric == "crossings_kept" && row.method == "estimate/auto" &&
          row.param.rfind("iso=", 0) == 0 && std::stof(row.param.substr(4)) == iso)
        ++found;
    EXPECT_EQ(found, 1u) << "isovalue " << iso;
  }
  for (const Row& row : r.rows()) {
    if (row.method == "estimate/auto" && row.metric == "undefined") {
      EXPECT_EQ(row.value, 0) << row.param;
    }
    if (row.metric == "crossings_kept" && row.method == "estimate/auto") {
      const double hole = r.get("streaming", row.dataset, row.param, "hole/spline", "crossings_kept");
      EXPECT_GT(row.value, hole) << row.dataset << " " << row.param;
    }
  }
  std::ifstream md(dir / "out" / "RESULTS.md");
  const std::string text((std::istreambuf_iterator<char>(md)), {});
  EXPECT_NE(text.find("### ball\n"), std::string::npos);
  EXPECT_NE(text.find("### ball-2\n"), std::string::npos);
  EXPECT_TRUE(fs::exists(dir / "out" / "results.tsv"));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace isostream::eval
