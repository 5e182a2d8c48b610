// parallel.hpp: run fn(i) for i in [0, n) on up to `threads` threads. The
// threads live only for the call: core/ owns no background threads.
#pragma once
#include <algorithm>
#include <atomic>
#include <cstddef>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace isostream {

template <class Fn>
void parallel_for(std::size_t n, int threads, Fn&& fn) {
  const int t = std::max(1, std::min<int>(threads, int(n)));
  if (t <= 1) {
    for (std::size_t i = 0; i < n; ++i) fn(i, 0);
    return;
  }
  std::atomic<std::size_t> next{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto work = [&](int worker) {
    try {
      for (std::size_t i; (i = next.fetch_add(1)) < n;) fn(i, worker);
    } catch (...) {
      std::lock_guard lock(error_mutex);
      if (!error) error = std::current_exception();
      next = n;
    }
  };
  std::vector<std::thread> pool;
  for (int w = 1; w < t; ++w) pool.emplace_back(work, w);
  work(0);
  for (auto& th : pool) th.join();
  if (error) std::rethrow_exception(error);
}

// Hardware threads, at least 1.
inline int hardware_threads() { return std::max(1u, std::thread::hardware_concurrency()); }

}  // namespace isostream
