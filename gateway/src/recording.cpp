// recording.cpp: see recording.hpp.
#include "isostream/gateway/recording.hpp"

#include <cstdint>
#include <cstring>
#include <stdexcept>

#include "isostream/io/volume_io.hpp"
#include "isostream/proto/codec.hpp"

namespace isostream::gateway {

namespace {
constexpr char kMagic[] = "ISOFRAMES1\n";
constexpr std::size_t kMagicLen = sizeof kMagic - 1;
}  // namespace

RecordingWriter::RecordingWriter(const std::string& path) : out_(path, std::ios::binary), path_(path) {
  if (!out_) throw std::runtime_error(path + ": cannot open for writing");
  out_.write(kMagic, kMagicLen);
}

void RecordingWriter::write(const std::string& frame) {
  const std::uint32_t len = std::uint32_t(frame.size());
  const unsigned char le[4] = {std::uint8_t(len), std::uint8_t(len >> 8), std::uint8_t(len >> 16), std::uint8_t(len >> 24)};
  out_.write(reinterpret_cast<const char*>(le), 4);
  out_.write(frame.data(), std::streamsize(frame.size()));
  if (!out_) throw std::runtime_error(path_ + ": write failed");
}

std::vector<proto::SensorFrame> read_recording(const std::string& path) {
  const std::string b = read_file_bytes(path, false);
  if (b.compare(0, kMagicLen, kMagic) != 0) throw std::runtime_error(path + ": not an isostream frame recording");
  std::vector<proto::SensorFrame> frames;
  for (std::size_t off = kMagicLen; off < b.size();) {
    if (b.size() - off < 4) throw std::runtime_error(path + ": truncated recording");
    const auto* p = reinterpret_cast<const unsigned char*>(b.data() + off);
    const std::uint32_t len = std::uint32_t(p[0]) | std::uint32_t(p[1]) << 8 | std::uint32_t(p[2]) << 16 |
                              std::uint32_t(p[3]) << 24;
    off += 4;
    if (b.size() - off < len) throw std::runtime_error(path + ": truncated recording");
    try {
      frames.push_back(proto::decode_frame(std::string_view(b).substr(off, len)));
    } catch (const proto::DecodeError& e) {
      throw std::runtime_error(path + ": frame " + std::to_string(frames.size() + 1) + ": " + e.what());
    }
    off += len;
  }
  return frames;
}

}  // namespace isostream::gateway
