// Large arrays of the engines (leaves, boxes, cell maps) are rebuilt whenever the base frames
// change: in odometry, at every new base. Fresh memory from the kernel is page-faulted and zeroed
// on first touch, which was two thirds of the exact engine's leaf step (measured with
// bench/nn_query.cpp: about 6 of its 9 ms were faults on this machine's VM). Blocks freed by
// one engine are kept here, up to a cap, and handed to the next one, already mapped.
#pragma once

#include <cstddef>
#include <new>
#include <type_traits>
#include <utility>
#include <vector>

namespace lidarnn::nn {

/// At least `bytes`, 64-byte aligned. Blocks of 64 KiB and more come from the recycled pool
/// (sizes rounded up to a power of two), smaller ones from the heap. Thread-safe.
void* buffer_allocate(size_t bytes);
void buffer_free(void* p, size_t bytes) noexcept;
/// Bytes held by the pool for reuse (at most kBufferPoolCapBytes: one odometry engine over five
/// 28,800-point bases uses about 15 MiB).
size_t buffer_pool_bytes();
/// Gives every held block back to the heap.
void buffer_pool_release();
inline constexpr size_t kBufferPoolCapBytes = size_t{64} << 20;

template <typename T>
struct BufferAllocator {
  using value_type = T;
  BufferAllocator() = default;
  template <typename U>
  BufferAllocator(const BufferAllocator<U>&) noexcept {}
  T* allocate(size_t n) { return static_cast<T*>(buffer_allocate(n * sizeof(T))); }
  /// resize() default-initialises: trivial elements are left as they are, not zeroed (the
  /// engines write every element they size; zeroing megabytes first was measurable). assign()
  /// and resize(n, value) still fill.
  template <typename U>
  void construct(U* p) noexcept(std::is_nothrow_default_constructible_v<U>) {
    ::new (static_cast<void*>(p)) U;
  }
  template <typename U, typename... A>
  void construct(U* p, A&&... a) {
    ::new (static_cast<void*>(p)) U(std::forward<A>(a)...);
  }
  void deallocate(T* p, size_t n) noexcept { buffer_free(p, n * sizeof(T)); }
  template <typename U>
  bool operator==(const BufferAllocator<U>&) const noexcept {
    return true;
  }
  template <typename U>
  bool operator!=(const BufferAllocator<U>&) const noexcept {
    return false;
  }
};

/// A std::vector whose storage is recycled across engines.
template <typename T>
using Buffer = std::vector<T, BufferAllocator<T>>;

}  // namespace lidarnn::nn
