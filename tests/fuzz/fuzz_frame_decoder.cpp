// libFuzzer target: the daemon's frame decoder (server/frame_decoder.hpp),
// which every byte a gateway sends goes through. The input is cut into up to
// five parts and a grid size; whatever it is, the decoder must either reject
// it with a reason or return a frame that fits the grid, whose samples are
// finite within the sample bound or NaN (= dropout).
#include <fuzzer/FuzzedDataProvider.h>

#include <cmath>
#include <string>
#include <vector>

#include "isostream/server/frame_decoder.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  FuzzedDataProvider in(data, size);
  const isostream::Index3 dims{in.ConsumeIntegralInRange<int>(1, 96), in.ConsumeIntegralInRange<int>(1, 96),
                         in.ConsumeIntegralInRange<int>(1, 96)};
  const std::size_t parts_seen = in.ConsumeIntegralInRange<std::size_t>(0, 5);
  std::vector<std::string> parts;
  for (std::size_t i = 0; i + 1 < parts_seen; ++i) parts.push_back(in.ConsumeRandomLengthString(256));
  if (parts_seen) parts.push_back(in.ConsumeRemainingBytesAsString());  // the payload takes the rest
  std::vector<std::string_view> views(parts.begin(), parts.end());
  const auto r = isostream::server::decode_frame(views, parts_seen, dims, std::size_t(1) << 20);
  if (const auto* f = std::get_if<isostream::server::DecodedFrame>(&r)) {
    const auto& b = f->frame.box;
    for (int a = 0; a < 3; ++a)
      if (b.lo[a] < 0 || b.size[a] < 1 || b.lo[a] + b.size[a] > dims[a]) __builtin_trap();
    if (f->frame.samples.size() != b.count()) __builtin_trap();
    for (float v : f->frame.samples)
      if (!std::isnan(v) && !(std::fabs(v) <= isostream::server::kMaxSampleMagnitude)) __builtin_trap();
  } else if (std::get<isostream::server::Rejection>(r).detail.size() > 4096) {
    __builtin_trap();  // rejections quote peer bytes only as a bounded prefix
  }
  return 0;
}
