#include "lidarnn/nn/buffer.hpp"

#include <cstdlib>
#include <mutex>
#include <new>

namespace lidarnn::nn {

namespace {
constexpr size_t kPoolMinBytes = size_t{64} << 10;
constexpr int kClasses = 48;  // 2^16 .. 2^63

struct Pool {
  std::mutex mu;
  std::vector<void*> free[kClasses];
  size_t held = 0;
};
Pool& pool() {
  static Pool* p = new Pool;  // never destroyed: engines may be freed during static destruction
  return *p;
}
int size_class(size_t bytes) {  // the power of two >= bytes, as an index from 2^16
  int c = 0;
  while ((kPoolMinBytes << c) < bytes) ++c;
  return c;
}
}  // namespace

void* buffer_allocate(size_t bytes) {
  if (bytes < kPoolMinBytes) {
    void* p = std::aligned_alloc(64, (bytes + 63) / 64 * 64 + (bytes == 0 ? 64 : 0));
    if (!p) throw std::bad_alloc();
    return p;
  }
  const int c = size_class(bytes);
  if (c >= kClasses) throw std::bad_alloc();
  Pool& pl = pool();
  {
    std::lock_guard<std::mutex> lock(pl.mu);
    if (!pl.free[c].empty()) {
      void* p = pl.free[c].back();
      pl.free[c].pop_back();
      pl.held -= kPoolMinBytes << c;
      return p;
    }
  }
  void* p = std::aligned_alloc(64, kPoolMinBytes << c);
  if (!p) throw std::bad_alloc();
  return p;
}

void buffer_free(void* p, size_t bytes) noexcept {
  if (p == nullptr) return;
  if (bytes >= kPoolMinBytes) {
    const int c = size_class(bytes);
    Pool& pl = pool();
    std::lock_guard<std::mutex> lock(pl.mu);
    if (pl.held + (kPoolMinBytes << c) <= kBufferPoolCapBytes) {
      try {
        pl.free[c].push_back(p);
        pl.held += kPoolMinBytes << c;
        return;
      } catch (...) {  // no room to remember it: give it back
      }
    }
  }
  std::free(p);
}

void buffer_pool_release() {
  Pool& pl = pool();
  std::lock_guard<std::mutex> lock(pl.mu);
  for (auto& list : pl.free) {
    for (void* p : list) std::free(p);
    list.clear();
  }
  pl.held = 0;
}

size_t buffer_pool_bytes() {
  Pool& pl = pool();
  std::lock_guard<std::mutex> lock(pl.mu);
  return pl.held;
}

}  // namespace lidarnn::nn
