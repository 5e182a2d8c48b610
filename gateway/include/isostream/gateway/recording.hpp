// recording.hpp: the frame recording format of `isostream gateway --record`
// and `--replay`: the magic line "ISOFRAMES1\n", then per frame a 4-byte
// little-endian length and that many bytes of an encoded SensorFrame.
#pragma once
#include <fstream>
#include <string>
#include <vector>

#include "isostream/proto/messages.hpp"

namespace isostream::gateway {

class RecordingWriter {
 public:
  explicit RecordingWriter(const std::string& path);  // throws std::runtime_error if it cannot be opened
  void write(const std::string& encoded_frame);

 private:
  std::ofstream out_;
  std::string path_;
};

// Every frame of a recording, decoded. Throws std::runtime_error naming the
// file on a bad magic, a truncated record, or a frame that does not decode.
std::vector<proto::SensorFrame> read_recording(const std::string& path);

}  // namespace isostream::gateway
