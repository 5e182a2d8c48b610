// timeline.cpp: see timeline.hpp.
#include "isostream/eval/timeline.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <tuple>

#include "isostream/eval/prediction_floor.hpp"
#include "isostream/eval/report.hpp"
#include "isostream/eval/streaming.hpp"
#include "isostream/marching_cubes.hpp"
#include "isostream/mesh.hpp"
#include "isostream/server/live_surface.hpp"

namespace isostream::eval {

namespace {

std::string evolution_name(gateway::Evolution e) {
  switch (e) {
    case gateway::Evolution::None: return "none";
    case gateway::Evolution::Pulse: return "pulse";
    case gateway::Evolution::Drift: return "drift";
  }
  return "?";
}

// One method's daemon surface and the meshes it has published, by brick.
struct Follower {
  std::string method;
  server::LiveSurface surface;
  std::map<int, Mesh> bricks;
  void remesh() {
    for (auto& c : surface.remesh(1)) {
      if (c.removed) bricks.erase(c.brick);
      else bricks[c.brick] = std::move(c.mesh);
    }
  }
  Mesh merged() const {
    Mesh m;
    for (const auto& [b, mesh] : bricks) append_merged(m, mesh);
    return m;
  }
};

server::MissingOptions options(MissingPolicy policy, int history_frames, std::int64_t hold_ms) {
  server::MissingOptions mo;
  mo.policy = policy;
  mo.history_frames = history_frames;
  mo.hold_ms = hold_ms;
  return mo;
}

// A case's frames, sweep by sweep: every box of the grid built by the
// gateway's own fault model at the sweep's time, and the truth (the same
// frames without faults, as last sent; what --save-truth writes). The daemon
// surfaces and the truth start knowing nothing (start()).
class Sweeps {
 public:
  Sweeps(const gateway::SampleSource& source, const gateway::FaultModel& faults, const TimelineCase& c)
      : source_(source), faults_(faults), dt_(c.period_s / 32), truth_(start()) {
    fb_.box = c.box;
    tiles_ = gateway::tiles_in_part(source.geometry().dims, fb_);
  }
  // The source's geometry with every sample missing.
  Grid start() const {
    Grid g = source_.geometry();
    g.valid.assign(g.size(), false);
    for (float& v : g.values) v = std::numeric_limits<float>::quiet_NaN();
    return g;
  }
  double time(int sweep) const { return dt_ * sweep; }
  // Sends sweep `sweep`: write(frame) for each of its frames, in tile order.
  template <class Write>
  void send(int sweep, Write&& write) {
    const double t = time(sweep);
    for (std::size_t i = 0; i < tiles_; ++i) {
      const std::uint64_t index = std::uint64_t(sweep) * tiles_ + i;
      gateway::apply_frame(truth_, gateway::build_frame(source_, gateway::FaultModel{}, fb_, index, t, index + 1));
      write(gateway::build_frame(source_, faults_, fb_, index, t, index + 1));
    }
  }
  const Grid& truth() const { return truth_; }

 private:
  const gateway::SampleSource& source_;
  gateway::FaultModel faults_;
  gateway::FrameBuilder fb_;
  std::size_t tiles_ = 0;
  double dt_;
  Grid truth_;
};

}  // namespace

Grid timeline_crop(const Grid& g, int max_edge) {
  PointBox box{{0, 0, 0}, g.dims};
  for (int a = 0; a < 3; ++a)
    if (g.dims[a] > max_edge) {
      box.lo[a] = (g.dims[a] - max_edge) / 2;
      box.size[a] = max_edge;
    }
  return crop_grid(g, box);
}

std::vector<TimelineCase> timeline_cases(const std::string& dataset, float iso, bool quick) {
  std::vector<TimelineCase> out;
  for (gateway::Evolution e : {gateway::Evolution::Drift, gateway::Evolution::Pulse}) {
    if (quick && e != gateway::Evolution::Drift) continue;
    for (double p : {0.05, 0.2}) {
      TimelineCase c;
      c.dataset = dataset;
      c.iso = iso;
      c.p = p;
      c.evolve = e;
      out.push_back(c);
    }
  }
  return out;
}

void timeline_study(const gateway::SampleSource& source, const TimelineCase& c, Results& out) {
  gateway::FaultModel faults;
  faults.dropout = c.p;
  faults.seed = c.seed;
  if (c.windows) {
    faults.burst = 0.1;
    faults.burst_size = 6;
    faults.sensor_failure = 0.01;
    faults.failure_frames = 12;
  }
  Sweeps sweeps(source, faults, c);
  const std::int64_t forever = std::int64_t(1000 * sweeps.time(c.sweeps + 1)) + 1000;
  const Grid start = sweeps.start();
  NormalOptions auto_normals;
  auto_normals.method = Estimator::Auto;
  const int history = c.history_frames >= 0 ? c.history_frames : server::kDefaultHistoryFrames;
  std::vector<Follower> followers;
  followers.reserve(4);
  followers.push_back({"hole", server::LiveSurface(start, c.iso, auto_normals, 16, options(MissingPolicy::Hole, 0, 0)), {}});
  followers.push_back({"hold", server::LiveSurface(start, c.iso, auto_normals, 16, options(MissingPolicy::Hold, 0, forever)), {}});
  followers.push_back({"spatial", server::LiveSurface(start, c.iso, auto_normals, 16, options(MissingPolicy::Estimate, 0, 0)), {}});
  followers.push_back(
      {"space-time", server::LiveSurface(start, c.iso, auto_normals, 16, options(MissingPolicy::Estimate, history, 0)), {}});
  const Follower& hole = followers[0];
  const Follower& spatial = followers[2];

  std::map<std::string, std::map<std::string, double>> sums;  // method -> metric -> sum over measured sweeps
  auto add = [&](const std::string& method, const SurfaceScore& s) {
    auto& m = sums[method];
    m["area_kept"] += s.area_kept;
    m["crossings_kept"] += s.crossings_kept;
    m["extra_crossings"] += s.extra_crossings;
    m["displacement_voxels"] += s.displacement_voxels;
    m["rms_vs_cd"] += s.rms_vs_cd;
    m["undefined"] += double(s.undefined);
  };
  int measured = 0;
  for (int sweep = 0; sweep < c.sweeps; ++sweep) {
    const std::int64_t now_ms = std::int64_t(std::llround(sweeps.time(sweep) * 1000));
    sweeps.send(sweep, [&](const proto::SensorFrame& f) {
      for (Follower& w : followers) w.surface.write(f.box, f.samples, now_ms);
    });
    for (Follower& w : followers) {
      w.surface.expire_holds(now_ms);
      w.remesh();
    }
    if (sweep < c.sweeps - c.measured) continue;
    ++measured;
    const Grid& truth = sweeps.truth();
    const SurfaceReference ref = surface_reference(truth, c.iso);
    for (const Follower& w : followers) add(w.method, score_surface(ref, w.merged()));
    // The spatial oracle on the same lost samples: the least-squares linear
    // predictor fitted on the complete current field and handed the
    // neighbours' true values; samples it cannot reach keep our estimate.
    const Grid oracle = apply_linear_predictor(fit_linear_predictor(truth), truth, hole.surface.grid(),
                                               spatial.surface.surface_grid());
    const Classes cls = classify(oracle, c.iso);
    Mesh m = extract(oracle, cls, c.iso);
    estimate_mesh_normals(oracle, cls, c.iso, m, auto_normals);
    add("oracle", score_surface(ref, m));
  }
  std::ostringstream ps;
  ps << "iso=" << c.iso << ";p=" << c.p << ";evolve=" << evolution_name(c.evolve);
  for (const auto& [method, metrics] : sums)
    for (const auto& [metric, sum] : metrics)
      out.add({"timeline", c.dataset, ps.str(), method, metric, sum / std::max(1, measured)});
}

void history_age_study(const gateway::SampleSource& source, const TimelineCase& c, Results& out) {
  gateway::FaultModel faults;
  faults.dropout = c.p;
  faults.seed = c.seed;
  faults.sensor_failure = 0.05;
  faults.failure_frames = 64;
  Sweeps sweeps(source, faults, c);
  const Grid start = sweeps.start();
  server::LiveSurface spatial(start, c.iso, NormalOptions{}, 16, options(MissingPolicy::Estimate, 0, 0));
  server::LiveSurface st(start, c.iso, NormalOptions{}, 16,
                         options(MissingPolicy::Estimate, int(kMaxHistoryAge) - 1, 0));
  const int edges[] = {0, 1, 4, 8, 16, 32, 64, 1 << 30};
  constexpr int kBuckets = 7;
  double sum_st[kBuckets] = {}, sum_sp[kBuckets] = {};
  std::size_t count[kBuckets] = {};
  for (int sweep = 0; sweep < c.sweeps; ++sweep) {
    sweeps.send(sweep, [&](const proto::SensorFrame& f) {
      spatial.write(f.box, f.samples);
      st.write(f.box, f.samples);
    });
    spatial.remesh(1);
    st.remesh(1);
    if (sweep < 8) continue;
    const Grid& truth = sweeps.truth();
    for (std::size_t q = 0; q < truth.size(); ++q) {
      const std::uint32_t h = st.history(q);
      if (!has_history(h) || !st.surface_grid().valid.get(q) || !spatial.surface_grid().valid.get(q)) continue;
      const int age = int(history_age(h));
      int b = 0;
      while (age >= edges[b + 1]) ++b;
      const double e1 = double(st.surface_grid().values[q]) - double(truth.values[q]);
      const double e2 = double(spatial.surface_grid().values[q]) - double(truth.values[q]);
      sum_st[b] += e1 * e1;
      sum_sp[b] += e2 * e2;
      ++count[b];
    }
  }
  for (int b = 0; b < kBuckets; ++b) {
    if (!count[b]) continue;
    std::ostringstream ps;
    ps << "age=" << edges[b] << "-" << (b + 1 < kBuckets ? std::to_string(edges[b + 1] - 1) : std::string("")) << ";evolve="
       << evolution_name(c.evolve);
    out.add({"history_age", c.dataset, ps.str(), "space-time", "rms_error", std::sqrt(sum_st[b] / double(count[b]))});
    out.add({"history_age", c.dataset, ps.str(), "spatial", "rms_error", std::sqrt(sum_sp[b] / double(count[b]))});
    out.add({"history_age", c.dataset, ps.str(), "space-time", "samples", double(count[b])});
  }
}

std::string timeline_report(const Results& r) {
  // (dataset, param) -> method -> metric -> value
  std::map<std::pair<std::string, std::string>, std::map<std::string, std::map<std::string, double>>> rows;
  std::vector<std::string> order;
  for (const Row& row : r.rows()) {
    if (row.experiment != "timeline" && row.experiment != "history_age") continue;
    if (std::find(order.begin(), order.end(), row.dataset) == order.end()) order.push_back(row.dataset);
    if (row.experiment != "timeline") continue;
    rows[{row.dataset, row.param}][row.method][row.metric] = row.value;
  }
  if (rows.empty()) return "";
  auto num = [](double v, int prec = 3) { return format_number(v, prec); };
  std::ostringstream o;
  o << "\n## Streaming over time: space-time estimation\n\n"
       "Real volumes are cropped to their central 96^3 samples (at most; `timeline_crop`). Each source is put in motion (`drift`: shifted along x by up to half a sample, `pulse`: the level set moves "
       "in and out, period 8 s) and sent as sweeps of 32^3 boxes 0.25 s apart, each box one frame of the gateway's "
       "fault model: every sample lost with probability p per frame, 10 % of frames losing a 6^3 sub-box, and 1 % "
       "of sensors down for 12-frame failure windows. Each method runs in the daemon's own surface code "
       "(LiveSurface, auto normals), starting from nothing; after each of the last 4 of 24 sweeps its surface is "
       "measured against the complete current field and the four are averaged. `hole`: cells with a lost corner "
       "are holes; `hold`: a lost sample keeps its last value; `spatial`: estimated from its neighbours only "
       "(`--history-frames 0`); `space-time`: the default `--missing estimate` (its own history, moved as its "
       "neighbours move: docs/ALGORITHMS.md); `oracle`: the least-squares linear predictor fitted on the complete "
       "current field and handed the true neighbours (a bound for any spatial rule). *Crossings* and *area*: "
       "fractions of the complete surface's kept; *RMS*: angle to central differences on the complete field at "
       "the kept crossings (rad).\n\n"
       "Targets (space-time): crossings >= 0.995 at 5 %, >= 0.99 at 20 %; RMS <= 0.03 rad at 5 %, <= 0.05 at "
       "20 %; above the oracle.\n\n"
       "| dataset | motion | p | crossings hole | hold | spatial | **space-time** | oracle | area space-time | "
       "RMS hold | spatial | **space-time** | oracle |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (const std::string& d : order)
    for (const auto& [key, methods] : rows) {
      if (key.first != d) continue;
      const std::string& param = key.second;
      const auto field = [&](const std::string& name) {
        const auto at = param.find(name + "=");
        const auto end = param.find(';', at);
        return param.substr(at + name.size() + 1, end == std::string::npos ? std::string::npos : end - at - name.size() - 1);
      };
      auto get = [&](const char* m, const char* k) {
        const auto mi = methods.find(m);
        if (mi == methods.end()) return std::nan("");
        const auto ki = mi->second.find(k);
        return ki == mi->second.end() ? std::nan("") : ki->second;
      };
      o << "| " << d << " (iso " << field("iso") << ") | " << field("evolve") << " | "
        << num(100 * std::stod(field("p"))) << " % | " << num(get("hole", "crossings_kept")) << " | "
        << num(get("hold", "crossings_kept")) << " | " << num(get("spatial", "crossings_kept")) << " | **"
        << num(get("space-time", "crossings_kept")) << "** | " << num(get("oracle", "crossings_kept")) << " | "
        << num(get("space-time", "area_kept")) << " | " << num(get("hold", "rms_vs_cd")) << " | "
        << num(get("spatial", "rms_vs_cd")) << " | **" << num(get("space-time", "rms_vs_cd")) << "** | "
        << num(get("oracle", "rms_vs_cd")) << " |\n";
    }
  // Error by the age of a history, where measured.
  std::map<std::pair<std::string, std::string>, std::map<std::string, std::array<double, 3>>> ages;  // (dataset, evolve) -> bucket -> st, sp, n
  std::vector<std::string> buckets;
  for (const Row& row : r.rows()) {
    if (row.experiment != "history_age") continue;
    const std::string bucket = row.param.substr(4, row.param.find(';') - 4);
    const std::string evolve = row.param.substr(row.param.find("evolve=") + 7);
    auto& cell = ages[{row.dataset, evolve}][bucket];
    if (row.metric == "rms_error") cell[row.method == "space-time" ? 0 : 1] = row.value;
    if (row.metric == "samples") cell[2] = row.value;
    if (std::find(buckets.begin(), buckets.end(), bucket) == buckets.end()) buckets.push_back(bucket);
  }
  if (!ages.empty()) {
    std::sort(buckets.begin(), buckets.end(), [](const std::string& a, const std::string& b) { return std::stoi(a) < std::stoi(b); });
    o << "\nError by the age of a history (`history_age` rows): 5 % of sensors down for 64-frame windows "
         "beside 5 % transient dropouts, histories never dropped, 96 sweeps; per age (frames the sample has "
         "been missing), the space-time estimate's RMS error against the complete current field over the "
         "spatial-only estimate's at the same samples (below 1: the history helps). `--history-frames`' default, "
         "32, lies inside the ages at which it helps on every real volume in both motions; where a field moves "
         "a sample or more per frame (the analytic fields' drift above) the neighbours alone do better from the "
         "first frame, and `--history-frames 0` is the setting.\n\n| dataset | motion |";
    for (const std::string& b : buckets) o << " age " << b << " |";
    o << "\n|---|---|";
    for (std::size_t i = 0; i < buckets.size(); ++i) o << "---|";
    o << "\n";
    for (const std::string& d : order)
      for (const auto& [key, cells] : ages) {
        if (key.first != d) continue;
        o << "| " << d << " | " << key.second << " |";
        for (const std::string& b : buckets) {
          const auto it = cells.find(b);
          if (it == cells.end() || !(it->second[1] > 0)) o << " |";
          else o << " " << num(it->second[0] / it->second[1], 2) << " |";
        }
        o << "\n";
      }
  }
  return o.str();
}

}  // namespace isostream::eval
