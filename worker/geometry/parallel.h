#pragma once
// The geometry's one worker pool: fn(0) .. fn(n - 1) on `threads` threads
// (0 = one per core), handed out `chunk` items at a time. After the first
// exception no further chunk is started; once every thread has stopped, that
// exception is rethrown.

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace matscan::geometry {

inline int ThreadsOrCores(int threads) {
  return threads > 0 ? threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

template <typename F>
void ParallelFor(size_t n, F fn, int threads = 0, size_t chunk = 1) {
  const size_t workers = std::max<size_t>(1, std::min<size_t>((n + chunk - 1) / chunk, ThreadsOrCores(threads)));
  std::atomic<size_t> next{0};
  std::exception_ptr failure;
  std::mutex failure_mutex;
  auto work = [&] {
    for (size_t begin; (begin = next.fetch_add(chunk)) < n;) {
      try {
        for (size_t i = begin; i < std::min(n, begin + chunk); ++i) fn(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(failure_mutex);
        if (!failure) failure = std::current_exception();
        next = n;  // hand out nothing more
      }
    }
  };
  std::vector<std::thread> pool;
  for (size_t w = 1; w < workers; ++w) pool.emplace_back(work);
  work();  // this thread is one of the workers
  for (std::thread& t : pool) t.join();
  if (failure) std::rethrow_exception(failure);
}

}  // namespace matscan::geometry
