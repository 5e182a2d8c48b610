// timeline.hpp: the streaming evaluation over time — what a dashboard shows
// while a sensor array streams with faults. A source (a built-in field or a
// volume, put in motion: sub-voxel drift or a breathing intensity) is sent
// as sweeps of boxes, each box one frame built by the gateway's own fault
// model (transient dropouts per frame, bursts that lose a sub-box, sensors
// down for a failure window) into the daemon's own LiveSurface under each
// missing-sample method; after each of the last sweeps every surface is
// measured against the complete current field (the truth as last sent, what
// `isostream gateway --save-truth` writes), beside the spatial oracle
// (prediction_floor.hpp) on the same lost samples.
#pragma once
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "isostream/eval/experiments.hpp"
#include "isostream/gateway/frame_source.hpp"

namespace isostream::eval {

struct TimelineCase {
  std::string dataset;
  float iso = 0;
  double p = 0.05;               // transient per-sample loss per frame
  bool windows = true;           // plus bursts (10 % of frames lose a 6^3 sub-box) and failure windows (1 %, 12 frames)
  gateway::Evolution evolve = gateway::Evolution::Drift;
  double period_s = 8;           // of the motion
  int sweeps = 24;               // sweeps of every box sent, 1/32 of the period apart
  int measured = 4;              // the last sweeps measured (metrics are their mean)
  int box = 32;                  // box edge, samples
  std::uint64_t seed = 7;
  int history_frames = -1;       // space-time's bound; -1 = the daemon's default
};

// A volume's central box of at most `max_edge` samples a side (crop_grid:
// its samples keep their world positions): the timeline runs
// four daemon surfaces for 24 sweeps, which on a whole 256^3 scan takes
// minutes per case.
inline constexpr int kTimelineMaxEdge = 96;
Grid timeline_crop(const Grid& g, int max_edge = kTimelineMaxEdge);

// The cases the report runs per dataset: drift and pulse at p = 5 % and
// 20 % (quick: drift only).
std::vector<TimelineCase> timeline_cases(const std::string& dataset, float iso, bool quick);

// One case: rows under experiment "timeline", method one of "hole"; "hold"
// (the last value for as long as the case runs); "spatial" (estimation
// from the neighbours only, --history-frames 0); "space-time" (the daemon's
// estimation); "oracle" (the spatial oracle),
// param "iso=..;p=..;evolve=..", metrics those of score_surface (streaming.hpp)
// with auto normals, each the mean over the measured sweeps.
void timeline_study(const gateway::SampleSource& source, const TimelineCase& c, Results& out);

// How the space-time estimate's error grows with the age of a history, the
// measurement behind --history-frames' default: sensors down for windows of
// 64 frames (5 % of them, beside the case's transient dropouts), histories
// never dropped (bound kMaxHistoryAge - 1), and at every sweep after the 8th
// the RMS error against the complete current field of every estimated
// sample with a history, by its age (buckets 0, 1-3, 4-7, 8-15, 16-31,
// 32-63, 64+), beside the spatial-only estimate's at the same samples. Rows:
// experiment "history_age", param "age=LO-HI;evolve=..", methods
// "space-time" and "spatial", metric "rms_error" (data units; also "samples").
void history_age_study(const gateway::SampleSource& source, const TimelineCase& c, Results& out);

// The report section: per dataset, motion and p, each method's crossings and
// area kept and auto RMS, beside the targets. Markdown; empty without rows.
std::string timeline_report(const Results& r);

}  // namespace isostream::eval
