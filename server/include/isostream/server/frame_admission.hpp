// frame_admission.hpp: whether a received frame is applied. In order:
// decode_frame (shape, sizes, values), the sender's identity (with an
// authenticating transport a gateway writes only under its own name), then
// the FrameSequencer (order, duplicates, jumps, the stream table's bound).
// Every refusal is counted in Metrics::frames_rejected by reason and logged,
// rate-limited, with a detail that names what was wrong. Streams that are
// owed an acknowledgement are marked in the AckLedger.
#pragma once
#include <chrono>
#include <memory>
#include <optional>

#include "isostream/server/ack_ledger.hpp"
#include "isostream/server/daemon_transport.hpp"
#include "isostream/server/frame_decoder.hpp"
#include "isostream/server/frame_sequencer.hpp"
#include "isostream/server/logging.hpp"
#include "isostream/server/metrics.hpp"

namespace isostream::server {

class FrameAdmission {
 public:
  using Clock = std::chrono::steady_clock;
  FrameAdmission(SequencerLimits limits, std::size_t max_frame_bytes, Metrics& metrics,
                 std::shared_ptr<spdlog::logger> log);

  // The frame to apply, or empty when it was refused (counted and logged).
  std::optional<DecodedFrame> admit(const InboundMessage& msg, const Index3& dims, AckLedger& acks, Clock::time_point now);

  FrameSequencer& sequencer() { return sequencer_; }
  const FrameSequencer& sequencer() const { return sequencer_; }

 private:
  void refuse(Reject r, const std::string& detail);
  FrameSequencer sequencer_;
  std::size_t max_frame_bytes_;
  Metrics& metrics_;
  std::shared_ptr<spdlog::logger> log_;
  RateLimitedLog rate_log_;
};

}  // namespace isostream::server
