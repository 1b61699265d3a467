// Work split between threads: blocks of a range taken in turn by the calling thread and the
// helpers of one process-wide pool (nn/parallel.cpp).
#pragma once

#include <cstddef>
#include <functional>

namespace lidarnn::nn {

/// Blocks of [0, n) a parallel_for splits each thread's share into.
inline constexpr size_t kBlocksPerThread = 8;

/// Runs f(begin, end) over [0, n) in contiguous blocks (about kBlocksPerThread per thread),
/// taken in turn by the calling thread and up to threads - 1 helpers; returns when every block
/// is done, rethrowing the first exception a block threw. Results must not depend on the split:
/// every caller writes only its own items' rows. Safe to call from several threads at once.
void parallel_for(size_t n, int threads, const std::function<void(size_t, size_t)>& f);

}  // namespace lidarnn::nn
