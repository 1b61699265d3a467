// The order of the exact engine's leaves (ExactSearch, step 2): k-d median splits of their
// centres, so that every aligned run of fanout^l items is a compact node of an implicit
// fanout-ary tree. Apart from the engine because it is the build's largest cost at every new
// odometry base, and has its own vector kernel.
#pragma once

#include <cstddef>
#include <cstdint>

#include "lidarnn/nn/buffer.hpp"

namespace lidarnn::nn {

/// n items by their centres, as a structure of arrays (the split kernel reads one axis and
/// moves four words per item); `id` travels with its item.
struct KdItems {
  Buffer<float> c[3];
  Buffer<uint32_t> id;
  size_t size() const { return id.size(); }
  void resize(size_t n) {
    for (auto& a : c) a.resize(n);
    id.resize(n);
  }
};

/// Reorders `items` so that every run of fanout^l items starting at a multiple of fanout^l
/// (l >= 1) holds the items of one node of a k-d tree: a range is split at such a multiple (the
/// one nearest its middle) along the longest axis of its centres' box, every item before the
/// split at most every item after it on that axis (within 64 float steps, where ranges of up to
/// 64 items order such near-ties by position). The order within a run of `fanout` items
/// (the children of one node of the lowest level) is left as it comes. Deterministic: the same
/// items in the same order give the same order, with or without the vector kernel.
void kd_order(KdItems& items, size_t fanout);

}  // namespace lidarnn::nn
