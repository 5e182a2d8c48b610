// frame_intake.hpp: the daemon's frames socket (PULL), read on a thread of
// its own into a queue bounded in bytes and in messages.
//
// Why a thread: libzmq bounds each connection's receive pipe in messages
// only (ZMQ_RCVHWM): with long pipes (10,000 one-MiB frames each) a flood
// from a few connections would take gigabytes. The pipes are kept short
// here (frame_pipe_messages() each, derived from the bytes budget), and
// this thread drains them into a queue counted in bytes, so a busy event
// loop does not stall the pipes, which short pipes alone would: libzmq's
// I/O thread waits whenever its pipe is full. When the queue is
// full the thread stops reading: the pipes fill, then TCP's window, and the
// senders wait (backpressure); nothing accepted is dropped.
//
// Memory on ingest is then at most max_bytes (the queue) plus, per
// connection, (pipe_messages + 1) messages of at most the socket's
// ZMQ_MAXMSGSIZE parts in libzmq, plus the kernel's socket buffers.
//
// The socket belongs to the thread between start() and stop(); the caller
// (the event loop) may touch it only outside that interval.
#pragma once
#include <zmq.hpp>

#include <atomic>
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <mutex>
#include <optional>
#include <thread>

#include "isostream/proto/transport.hpp"
#include "isostream/server/metrics.hpp"

namespace isostream::server {

struct FrameIntakeLimits {
  std::size_t max_bytes = 256u << 20;  // queued message bytes (all parts)
  std::size_t max_messages = 100000;   // queued messages
};

// ZMQ_RCVHWM for the frames socket: the pipe of one connection holds at
// most this many messages of up to `max_message_bytes`: 1/16 of the queue's
// bytes, at least 16 (with fewer, libzmq's I/O thread and the intake thread
// hand over every message or two) and at most 1000.
int frame_pipe_messages(const FrameIntakeLimits& limits, std::size_t max_message_bytes);

class FrameIntake {
 public:
  // Throws std::runtime_error when the eventfd cannot be made.
  FrameIntake(zmq::socket_t& pull, FrameIntakeLimits limits, Metrics& metrics);
  ~FrameIntake();  // stop()
  FrameIntake(const FrameIntake&) = delete;
  FrameIntake& operator=(const FrameIntake&) = delete;

  void start();  // the socket is the thread's until stop()
  void stop();   // joins the thread; what is queued stays for take()
  // Readable (level: until the queue is empty) while messages wait.
  int fd() const { return event_fd_; }
  // The oldest queued message, or nothing.
  std::optional<proto::Received> take();

 private:
  void run();
  zmq::socket_t& pull_;
  FrameIntakeLimits limits_;
  Metrics& metrics_;
  int event_fd_ = -1;
  std::mutex mutex_;
  std::condition_variable room_;  // the loop took something: the thread may read again
  std::deque<std::pair<proto::Received, std::size_t>> queue_;  // message, its bytes
  std::size_t bytes_ = 0;
  std::atomic<bool> running_{false};
  std::thread thread_;
};

}  // namespace isostream::server
