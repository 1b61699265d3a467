#include <gtest/gtest.h>

#include <cstdint>
#include <thread>
#include <vector>

#include "lidarnn/nn/buffer.hpp"

namespace {
using namespace lidarnn::nn;

// A freed large block is handed to the next request of its size class, already mapped; small
// ones come from the heap; every block is 64-byte aligned.
TEST(Buffer, LargeBlocksAreRecycledAndAligned) {
  buffer_pool_release();  // whatever earlier tests left
  EXPECT_EQ(buffer_pool_bytes(), 0u);
  const size_t big = (size_t{1} << 20) + 100;
  void* a = buffer_allocate(big);
  ASSERT_NE(a, nullptr);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(a) % 64, 0u);
  static_cast<char*>(a)[big - 1] = 1;  // the whole request is usable
  const size_t held = buffer_pool_bytes();
  buffer_free(a, big);
  EXPECT_GT(buffer_pool_bytes(), held);
  void* b = buffer_allocate(big + 1000);  // same class (2 MiB)
  EXPECT_EQ(b, a);
  EXPECT_EQ(buffer_pool_bytes(), held);
  buffer_free(b, big + 1000);
  for (size_t small : {size_t{0}, size_t{1}, size_t{100}, size_t{65535}}) {
    void* s = buffer_allocate(small);
    ASSERT_NE(s, nullptr);
    EXPECT_EQ(reinterpret_cast<uintptr_t>(s) % 64, 0u);
    buffer_free(s, small);
  }
  buffer_free(nullptr, big);  // no-op
}

// The pool never holds more than its cap, however much is freed.
TEST(Buffer, PoolStaysWithinItsCap) {
  const size_t block = size_t{32} << 20;
  std::vector<void*> blocks;
  for (size_t i = 0; i < kBufferPoolCapBytes / block + 4; ++i)
    blocks.push_back(buffer_allocate(block));
  for (void* p : blocks) buffer_free(p, block);
  EXPECT_LE(buffer_pool_bytes(), kBufferPoolCapBytes);
  EXPECT_GE(buffer_pool_bytes(), kBufferPoolCapBytes - block);  // it did keep what fitted
  buffer_pool_release();
  EXPECT_EQ(buffer_pool_bytes(), 0u);
}

// Vectors on it behave as std::vector, from several threads at once (run under TSan by make tsan).
TEST(Buffer, VectorsFromSeveralThreads) {
  auto work = [](int seed) {
    for (int r = 0; r < 50; ++r) {
      Buffer<double> v(20000 + 1000 * seed, 1.5);
      v.push_back(2.5);
      double sum = 0;
      for (double x : v) sum += x;
      EXPECT_EQ(sum, 1.5 * (20000 + 1000 * seed) + 2.5);
    }
  };
  std::thread t1(work, 1), t2(work, 2);
  work(3);
  t1.join();
  t2.join();
}

}  // namespace
