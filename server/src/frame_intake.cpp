// frame_intake.cpp: see frame_intake.hpp.
#include "isostream/server/frame_intake.hpp"

#include <sys/eventfd.h>
#include <unistd.h>

#include <algorithm>
#include <stdexcept>

namespace isostream::server {

int frame_pipe_messages(const FrameIntakeLimits& limits, std::size_t max_message_bytes) {
  const std::size_t per_pipe = limits.max_bytes / 16;
  return int(std::clamp<std::size_t>(per_pipe / std::max<std::size_t>(1, max_message_bytes), 16, 1000));
}

FrameIntake::FrameIntake(zmq::socket_t& pull, FrameIntakeLimits limits, Metrics& metrics)
    : pull_(pull), limits_(limits), metrics_(metrics) {
  event_fd_ = eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (event_fd_ < 0) throw std::runtime_error("eventfd failed");
}

FrameIntake::~FrameIntake() {
  stop();
  ::close(event_fd_);
}

void FrameIntake::start() {
  if (running_) return;
  running_ = true;
  thread_ = std::thread([this] { run(); });
}

void FrameIntake::stop() {
  if (!running_) return;
  running_ = false;
  room_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void FrameIntake::run() {
  const auto full = [&] { return bytes_ >= limits_.max_bytes || queue_.size() >= limits_.max_messages; };
  while (running_) {
    {
      std::unique_lock lock(mutex_);
      if (full()) {
        // Backpressure: nothing is read until the loop has taken some.
        ++metrics_.ingest_full;
        room_.wait_for(lock, std::chrono::milliseconds(100), [&] { return !running_ || !full(); });
        continue;
      }
    }
    zmq::pollitem_t item{pull_.handle(), 0, ZMQ_POLLIN, 0};
    if (zmq::poll(&item, 1, std::chrono::milliseconds(100)) <= 0) continue;
    bool added = false;
    for (int n = 0; n < 4096 && running_; ++n) {
      auto msg = proto::receive(pull_, true);
      if (!msg) break;
      std::size_t size = 0;
      for (const auto& p : msg->parts) size += p.size();
      std::lock_guard lock(mutex_);
      bytes_ += size;
      queue_.emplace_back(std::move(*msg), size);
      metrics_.ingest_queue_bytes = bytes_;
      added = true;
      if (full()) break;
    }
    if (added) {
      const std::uint64_t one = 1;
      (void)!::write(event_fd_, &one, sizeof one);
    }
  }
}

std::optional<proto::Received> FrameIntake::take() {
  std::optional<proto::Received> out;
  {
    std::lock_guard lock(mutex_);
    if (queue_.empty()) {
      std::uint64_t drain;
      (void)!::read(event_fd_, &drain, sizeof drain);  // level: readable only while something waits
      return out;
    }
    out.emplace(std::move(queue_.front().first));
    bytes_ -= queue_.front().second;
    queue_.pop_front();
    metrics_.ingest_queue_bytes = bytes_;
  }
  room_.notify_one();
  return out;
}

}  // namespace isostream::server
