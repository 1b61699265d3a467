// nn::parallel_for: blocks of a range over the calling thread and
// helpers from one process-wide pool.
//
// The helpers live as long as the process: a thread started per call waited, on a loaded
// machine, a whole scheduler slice before it first ran (a new thread is queued behind the
// running ones), and the call waited for it to finish. A pool's helpers sleep on a condition
// variable; woken, they take blocks from the call's counter. The call waits only for blocks
// that were taken, never for a helper to turn up: one that wakes after the caller took every
// block finds none and goes back to sleep, so a busy second core delays nothing. A helper that
// finished looks for the next job for a moment before it sleeps: an ICP's searches come one
// iteration (a fraction of a millisecond) apart, and a sleeping helper takes tens of
// microseconds to wake; it yields its core meanwhile, so another thread (the pipeline's reader)
// that needs the core gets it.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <exception>
#include <memory>
#include <mutex>
#include <thread>
#include <unistd.h>

#include "lidarnn/nn/parallel.hpp"

namespace lidarnn::nn {

// One parallel_for call or Task: its blocks, taken by whoever comes first. `f` is only called
// for a block that was taken, and the caller returns only after every taken block is done, so a
// helper holding the job after that never touches `f`.
struct Job {
  const std::function<void(size_t, size_t)>* f = nullptr;
  std::function<void(size_t, size_t)> owned;  // a Task's function (f points here)
  size_t n = 0, blocks = 0, block = 0;
  std::atomic<size_t> next{0}, done{0};
  std::mutex mutex;
  std::condition_variable finished;
  std::exception_ptr error;

  // Takes blocks until none is left.
  void work() {
    for (size_t b = next.fetch_add(1); b < blocks; b = next.fetch_add(1)) {
      try {
        (*f)(b * block, std::min(n, (b + 1) * block));
      } catch (...) {
        const std::lock_guard<std::mutex> lock(mutex);
        if (!error) error = std::current_exception();
      }
      if (done.fetch_add(1) + 1 == blocks) {
        const std::lock_guard<std::mutex> lock(mutex);
        finished.notify_all();
      }
    }
  }
  void wait() {
    std::unique_lock<std::mutex> lock(mutex);
    finished.wait(lock, [&] { return done.load() == blocks; });
  }
};

namespace {

class Pool {
 public:
  // The pool of this process: a child forked from a process with helpers has none of them
  // (fork copies the calling thread only), so it starts its own.
  static Pool& get() {
    static std::mutex mutex;
    static Pool* pool = nullptr;
    const std::lock_guard<std::mutex> lock(mutex);
    if (pool == nullptr || pool->pid_ != getpid())
      pool = new Pool();  // never destroyed: its helpers sleep until the process exits
    return *pool;
  }

  // Offers the job to `helpers` sleeping helpers, starting helpers up to that many.
  void offer(const std::shared_ptr<Job>& job, size_t helpers) {
    const std::lock_guard<std::mutex> lock(mutex_);
    while (threads_ < helpers) {
      std::thread(&Pool::serve, this).detach();
      ++threads_;
    }
    for (size_t i = 0; i < helpers; ++i) queue_.push_back(job);
    queued_.store(queue_.size());
    wake_.notify_all();
  }

 private:
  Pool() : pid_(getpid()) {}
  void serve() {
    for (;;) {
      linger();
      std::shared_ptr<Job> job;
      {
        std::unique_lock<std::mutex> lock(mutex_);
        wake_.wait(lock, [&] { return !queue_.empty(); });
        job = std::move(queue_.front());
        queue_.pop_front();
        queued_.store(queue_.size());
      }
      job->work();
    }
  }
  // Waits a moment for the next job without sleeping (see the top of the file).
  void linger() const {
    const auto until = std::chrono::steady_clock::now() + kLinger;
    while (queued_.load() == 0 && std::chrono::steady_clock::now() < until)
      std::this_thread::yield();
  }

  static constexpr std::chrono::microseconds kLinger{200};

  const pid_t pid_;
  std::mutex mutex_;
  std::condition_variable wake_;
  std::deque<std::shared_ptr<Job>> queue_;  // one entry per helper a job asked for
  std::atomic<size_t> queued_{0};           // queue_.size(), read without the lock
  size_t threads_ = 0;
};

}  // namespace

void parallel_for(size_t n, int threads, const std::function<void(size_t, size_t)>& f) {
  const size_t t = static_cast<size_t>(std::max(1, threads));
  if (t == 1 || n < 2 * t) {
    f(0, n);
    return;
  }
  auto job = std::make_shared<Job>();
  job->f = &f;
  job->n = n;
  job->blocks = std::min(n, t * kBlocksPerThread);
  job->block = (n + job->blocks - 1) / job->blocks;
  job->blocks = (n + job->block - 1) / job->block;  // none empty
  Pool::get().offer(job, t - 1);
  job->work();
  job->wait();
  if (job->error) std::rethrow_exception(job->error);
}

Task::Task(std::function<void()> f) : job_(std::make_shared<Job>()) {
  job_->owned = [g = std::move(f)](size_t, size_t) { g(); };
  job_->f = &job_->owned;
  job_->n = job_->blocks = job_->block = 1;
  Pool::get().offer(job_, 1);
}

Task& Task::operator=(Task&& o) noexcept {
  if (this != &o) {
    finish();
    job_ = std::move(o.job_);
  }
  return *this;
}

Task::~Task() { finish(); }

void Task::wait() {
  if (!job_) return;
  const std::shared_ptr<Job> job = std::move(job_);
  job->work();  // runs it here if no helper has taken it yet
  job->wait();
  if (job->error) std::rethrow_exception(job->error);
}

void Task::finish() noexcept {
  try {
    wait();
  } catch (...) {  // a task dropped unwaited: nobody asked for its outcome
  }
}

}  // namespace lidarnn::nn
