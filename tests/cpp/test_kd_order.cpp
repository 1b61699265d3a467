// kd_order (the exact engine's leaf order): a permutation whose every node is a k-d split of
// its range, checked by walking the same recursion over the result. Fixed seeds.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

#include "lidarnn/nn/kd_order.hpp"

namespace {

using lidarnn::nn::kd_order;
using lidarnn::nn::KdItems;

// the distance of two floats in float steps (both finite)
int64_t steps(float a, float b) {
  auto ordered = [](float f) {
    int32_t i;
    std::memcpy(&i, &f, 4);
    return i < 0 ? int64_t{INT32_MIN} - i : int64_t{i};
  };
  return std::llabs(ordered(a) - ordered(b));
}

KdItems make(const std::vector<float>& xyz) {
  KdItems it;
  const size_t n = xyz.size() / 3;
  it.resize(n);
  for (size_t i = 0; i < n; ++i) {
    for (int a = 0; a < 3; ++a) it.c[a][i] = xyz[3 * i + a];
    it.id[i] = static_cast<uint32_t>(i);
  }
  return it;
}

// The result against its input: a permutation that carries every item's centre with it, and
// the splits the header promises (items before a split at most those after it on the axis of
// the longest extent, up to 64 float steps, where kd_order.cpp ranks small ranges by position).
void expect_kd(const std::vector<float>& xyz, const KdItems& it, size_t fanout) {
  const size_t n = xyz.size() / 3;
  ASSERT_EQ(it.size(), n);
  std::vector<char> seen(n, 0);
  for (size_t i = 0; i < n; ++i) {
    const uint32_t id = it.id[i];
    ASSERT_LT(id, n);
    ASSERT_FALSE(seen[id]) << "id " << id << " twice";
    seen[id] = 1;
    for (int a = 0; a < 3; ++a) ASSERT_EQ(it.c[a][i], xyz[3 * id + a]) << "item " << i;
  }
  if (n <= fanout) return;
  size_t top_chunk = 1;
  while (top_chunk * fanout < n) top_chunk *= fanout;
  struct Range {
    size_t lo, hi, chunk;
  };
  std::vector<Range> todo{{0, n, top_chunk}};
  size_t splits = 0;
  while (!todo.empty()) {
    const Range r = todo.back();
    todo.pop_back();
    const size_t chunks = (r.hi - r.lo + r.chunk - 1) / r.chunk;
    if (chunks <= 1) {
      if (r.chunk > fanout) todo.push_back({r.lo, r.hi, r.chunk / fanout});
      continue;
    }
    float lo[3], hi[3];
    for (int a = 0; a < 3; ++a) {
      lo[a] = *std::min_element(it.c[a].begin() + r.lo, it.c[a].begin() + r.hi);
      hi[a] = *std::max_element(it.c[a].begin() + r.lo, it.c[a].begin() + r.hi);
    }
    int axis = 0;
    for (int a = 1; a < 3; ++a) axis = hi[a] - lo[a] > hi[axis] - lo[axis] ? a : axis;
    const size_t mid = r.lo + (chunks / 2) * r.chunk;
    const auto& k = it.c[axis];
    const float left_max = *std::max_element(k.begin() + r.lo, k.begin() + mid);
    const float right_min = *std::min_element(k.begin() + mid, k.begin() + r.hi);
    EXPECT_TRUE(left_max <= right_min || steps(left_max, right_min) < 64)
        << "range " << r.lo << ".." << r.hi << " split " << mid << ": " << left_max << " > "
        << right_min;
    ++splits;
    todo.push_back({r.lo, mid, r.chunk});
    todo.push_back({mid, r.hi, r.chunk});
  }
  EXPECT_GT(splits, 0u);
}

void order_and_check(const std::vector<float>& xyz, size_t fanout = 8) {
  KdItems it = make(xyz);
  kd_order(it, fanout);
  expect_kd(xyz, it, fanout);
}

TEST(KdOrder, RandomCloudsOfManySizes) {
  std::mt19937 rng(21);
  std::normal_distribution<float> g(0.0f, 10.0f);
  for (size_t n : {2, 8, 9, 63, 64, 65, 100, 511, 512, 513, 4097, 14400}) {
    std::vector<float> xyz(3 * n);
    for (size_t i = 0; i < n; ++i)
      xyz[3 * i] = g(rng), xyz[3 * i + 1] = 0.5f * g(rng), xyz[3 * i + 2] = 0.1f * g(rng);
    order_and_check(xyz);
  }
}

TEST(KdOrder, DuplicatesAndFewDistinctValues) {
  std::mt19937 rng(22);
  std::uniform_int_distribution<int> pick(0, 3);
  for (size_t n : {70, 1000, 9000}) {
    order_and_check(std::vector<float>(3 * n, 1.5f));  // every centre the same
    std::vector<float> few(3 * n);  // four values per axis (an axis-aligned simulated wall)
    for (auto& v : few) v = 0.25f * static_cast<float>(pick(rng));
    order_and_check(few);
  }
}

TEST(KdOrder, FarFromTheOriginWhereFloatsAreCoarse) {
  // 3,000 km out a float step is 0.25 m: most centres of a scan share a few values per axis,
  // and keys within 64 steps of each other are many
  std::mt19937 rng(23);
  std::uniform_real_distribution<double> u(-30.0, 30.0);
  const size_t n = 20000;
  std::vector<float> xyz(3 * n);
  for (size_t i = 0; i < n; ++i) {
    xyz[3 * i] = static_cast<float>(3.0e6 + u(rng));
    xyz[3 * i + 1] = static_cast<float>(-2.1e6 + u(rng));
    xyz[3 * i + 2] = static_cast<float>(3.0e4 + 0.1 * u(rng));
  }
  order_and_check(xyz);
}

TEST(KdOrder, DeterministicAndOtherFanouts) {
  std::mt19937 rng(24);
  std::uniform_real_distribution<float> u(-50.0f, 50.0f);
  const size_t n = 3000;
  std::vector<float> xyz(3 * n);
  for (auto& v : xyz) v = u(rng);
  KdItems a = make(xyz), b = make(xyz);
  kd_order(a, 8);
  kd_order(b, 8);
  EXPECT_EQ(std::vector<uint32_t>(a.id.begin(), a.id.end()),
            std::vector<uint32_t>(b.id.begin(), b.id.end()));
  for (size_t fanout : {2, 4, 16}) order_and_check(xyz, fanout);
}

}  // namespace
