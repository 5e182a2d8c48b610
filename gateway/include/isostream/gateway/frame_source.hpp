// gateway.hpp: what a sensor gateway does. A source gives the array's true
// readings over time; a fault model turns them into what the sensors
// report; the frame builder tiles the grid into boxes and makes one
// SensorFrame per box (proto's codec encodes it, densely or sparsely,
// whichever is smaller). Everything random is counter-based and seeded.
#pragma once
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "isostream/fields.hpp"
#include "isostream/grid.hpp"
#include "isostream/proto/messages.hpp"

namespace isostream::gateway {

// True readings of the array at time t (seconds).
class SampleSource {
 public:
  virtual ~SampleSource() = default;
  virtual const Grid& geometry() const = 0;  // dims, spacing, origin (values: t = 0)
  virtual float value(int x, int y, int z, double t) const = 0;
};

enum class Evolution { None, Pulse, Drift };

// A built-in field that evolves: Pulse moves the level set in and out
// (F + a sin(2 pi t / T)), Drift translates the field along x and back.
std::unique_ptr<SampleSource> make_field_source(Field f, int n, Evolution e, double period_s);
// A volume file as the array's readings: still, or put in motion. Drift
// shifts it along x by up to half a sample (sub-voxel; linear along x
// between the samples either side, NaN where either is missing), Pulse
// adds 2 % of its value range (the intensity breathes), each as
// sin(2 pi t / period_s).
std::unique_ptr<SampleSource> make_volume_source(Grid grid, Evolution e = Evolution::None, double period_s = 8);

struct FaultModel {
  double dropout = 0;          // independent per-sample loss per frame
  double sensor_failure = 0;   // probability a sensor is down in a failure window
  int failure_frames = 50;     // length of a failure window, in frames of that box
  double burst = 0;            // probability a frame loses a random sub-box
  int burst_size = 4;          // edge of the lost sub-box
  double stuck = 0;            // fraction of sensors stuck at their t = 0 value
  double noise = 0;            // additive Gaussian sigma, in value units
  std::uint64_t seed = 1;
};

struct FrameBuilder {
  std::string gateway_id = "gateway-1";
  std::uint32_t array_id = 0;
  int box = 16;                // box edge in samples
  // This gateway owns part `part` (1-based) of `parts` contiguous runs of
  // the tiles (z-major, so slabs along z): real gateways own disjoint parts
  // of the array, and two simulated ones must not write each other's.
  int part = 1, parts = 1;
};

// Boxes of `box` samples tiling the grid, in x-fastest order.
std::vector<std::pair<Index3, Index3>> tile_boxes(const Index3& dims, int box);
// The tiles of the builder's part: frames 0..n-1 are one sweep over them.
std::size_t tiles_in_part(const Index3& dims, const FrameBuilder& fb);

// Builds frame number `frame_index` (0-based): the part's tile frame_index % (its tiles) at
// time t; its samples are what the sensors said (NaN = dropout), x fastest.
proto::SensorFrame build_frame(const SampleSource& src, const FaultModel& faults, const FrameBuilder& fb,
                     std::uint64_t frame_index, double t, std::uint64_t frame_seq);

// Writes a frame's samples into `grid` (NaN = dropout), e.g. to mirror what
// a gateway has sent.
void apply_frame(Grid& grid, const proto::SensorFrame& frame);

}  // namespace isostream::gateway
