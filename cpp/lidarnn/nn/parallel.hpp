// Work split between threads: blocks of a range taken in turn by the calling thread and the
// helpers of one process-wide pool (nn/parallel.cpp).
#pragma once

#include <cstddef>
#include <functional>
#include <memory>

namespace lidarnn::nn {

/// Blocks of [0, n) a parallel_for splits each thread's share into.
inline constexpr size_t kBlocksPerThread = 8;

/// Runs f(begin, end) over [0, n) in contiguous blocks (about kBlocksPerThread per thread),
/// taken in turn by the calling thread and up to threads - 1 helpers; returns when every block
/// is done, rethrowing the first exception a block threw. Results must not depend on the split:
/// every caller writes only its own items' rows. Safe to call from several threads at once.
void parallel_for(size_t n, int threads, const std::function<void(size_t, size_t)>& f);

struct Job;

/// A function run by a pool helper while the caller goes on, or by wait() when no helper has
/// taken it by then (a helper on a busy machine may start late: the caller does not wait for
/// it to turn up). Destroying or replacing a pending Task waits for it.
class Task {
 public:
  Task() = default;
  explicit Task(std::function<void()> f);
  Task(Task&&) noexcept = default;
  Task& operator=(Task&& o) noexcept;
  Task(const Task&) = delete;
  Task& operator=(const Task&) = delete;
  ~Task();
  /// Returns once the function has run (here, if no helper took it), rethrowing what it threw.
  void wait();
  bool pending() const { return job_ != nullptr; }

 private:
  void finish() noexcept;  // wait(), its exception dropped
  std::shared_ptr<Job> job_;
};

}  // namespace lidarnn::nn
