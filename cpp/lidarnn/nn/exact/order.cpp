// The order the exact engine walks its queries in: the caller's where it is coherent, else a
// Morton (Z-order) curve through the queries' positions (ExactSearch::Walker::order_queries).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include "lidarnn/nn/exact/walker.hpp"

namespace lidarnn::nn {

namespace {

// 33-bit keys, sorted in three passes of 11 bits: 2048 cells an axis, a few centimetres to a
// group's span across a street scene; queries in one cell keep the caller's order
constexpr int kAxisBits = 11;
constexpr int kDigitBits = 11, kPasses = 3;
constexpr uint64_t kKeyEnd = (uint64_t{1} << (3 * kAxisBits)) - 1;  // non-finite queries

// The bits of v spread to every third position (bit b to bit 3b).
uint64_t spread3(uint64_t v) {
  v &= 0x1FFFFF;
  v = (v | v << 32) & 0x1F00000000FFFFull;
  v = (v | v << 16) & 0x1F0000FF0000FFull;
  v = (v | v << 8) & 0x100F00F00F00F00Full;
  v = (v | v << 4) & 0x10C30C30C30C30C3ull;
  v = (v | v << 2) & 0x1249249249249249ull;
  return v;
}

// How many consecutive pairs of finite queries, taken in `order` (null: as they are), could
// share a group: within kGroupSpanM on every axis.
size_t close_pairs(const double* q, size_t n, const uint32_t* order) {
  size_t close = 0;
  const double* prev = nullptr;
  for (size_t i = 0; i < n; ++i) {
    const double* p = q + 3 * (order != nullptr ? order[i] : i);
    if (!finite3(p)) continue;
    if (prev != nullptr) {
      bool fits = true;
      for (int a = 0; a < 3; ++a) fits &= std::abs(p[a] - prev[a]) <= ExactSearch::kGroupSpanM;
      close += fits;
    }
    prev = p;
  }
  return close;
}

// The box of the finite queries (lo > hi: none).
void query_box(const double* q, size_t n, double lo[3], double hi[3]) {
  for (int a = 0; a < 3; ++a) lo[a] = kInf, hi[a] = -kInf;
  for (size_t i = 0; i < n; ++i) {
    const double* p = q + 3 * i;
    if (!finite3(p)) continue;
    for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], p[a]), hi[a] = std::max(hi[a], p[a]);
  }
}

// Each query's Morton code over cubic cells of the queries' box (non-finite queries last).
void morton_keys(const double* q, size_t n, const double lo[3], const double hi[3],
                 std::vector<uint64_t>& key) {
  const double extent = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 1e-9});
  const double scale = ((1u << kAxisBits) - 1) / extent;
  key.resize(n);
  for (size_t i = 0; i < n; ++i) {
    const double* p = q + 3 * i;
    if (!finite3(p)) {
      key[i] = kKeyEnd;
      continue;
    }
    uint64_t k = 0;
    for (int a = 0; a < 3; ++a) {
      const double c = std::clamp((p[a] - lo[a]) * scale, 0.0, (1u << kAxisBits) - 1.0);
      k |= spread3(static_cast<uint64_t>(c)) << a;
    }
    key[i] = k;
  }
}

// order: the query indices by key, stably (equal keys keep the caller's order): an LSD radix
// sort, skipping a digit that every key shares.
void radix_order(std::vector<uint64_t>& key, std::vector<uint32_t>& order) {
  constexpr size_t kDigits = size_t{1} << kDigitBits;
  constexpr uint64_t kMask = kDigits - 1;
  const size_t n = key.size();
  std::vector<uint32_t> count(kPasses * kDigits, 0);
  for (const uint64_t k : key)
    for (int p = 0; p < kPasses; ++p) ++count[p * kDigits + ((k >> (kDigitBits * p)) & kMask)];
  order.resize(n);
  for (size_t i = 0; i < n; ++i) order[i] = static_cast<uint32_t>(i);
  std::vector<uint64_t> key2(n);
  std::vector<uint32_t> order2(n);
  for (int p = 0; p < kPasses; ++p) {
    uint32_t* at = count.data() + p * kDigits;
    if (*std::max_element(at, at + kDigits) == n) continue;
    uint32_t sum = 0;
    for (size_t b = 0; b < kDigits; ++b) {
      const uint32_t c = at[b];
      at[b] = sum;
      sum += c;
    }
    for (size_t i = 0; i < n; ++i) {
      const uint32_t slot = at[(key[i] >> (kDigitBits * p)) & kMask]++;
      key2[slot] = key[i];
      order2[slot] = order[i];
    }
    key.swap(key2);
    order.swap(order2);
  }
}

}  // namespace

// A scan in storage order has about nine in ten consecutive queries within a group's span (the
// 16 x 900 drive: 0.90 ring-major, 0.37 in firing order, 0.80 along the curve), and walks
// about 10 % faster in its own order than along the curve: an order at least this coherent is
// kept without computing the curve. Below it, the curve is taken only if it is more coherent
// (the odometry's thinned frames, 0.2 in their own order, are less so along the curve).
bool ExactSearch::Walker::order_queries(const double* q, size_t n, std::vector<uint32_t>& order) {
  constexpr double kCoherent = 0.75;
  order.clear();
  if (n < 2 * kHintRun || n > std::numeric_limits<uint32_t>::max()) return false;
  const size_t close = close_pairs(q, n, nullptr);
  if (static_cast<double>(close) >= kCoherent * static_cast<double>(n - 1)) return false;
  double lo[3], hi[3];
  query_box(q, n, lo, hi);
  if (!(lo[0] <= hi[0])) return false;  // no finite query
  std::vector<uint64_t> key;
  morton_keys(q, n, lo, hi, key);
  radix_order(key, order);
  if (close_pairs(q, n, order.data()) > close) return true;
  order.clear();
  return false;
}

void ExactSearch::Walker::start_order(Query& Q, std::vector<uint32_t>& order,
                                      std::vector<double>& walk_q) {
  const std::vector<uint32_t>* walk = &order;
  if (Q.from_carry) {
    walk = &Q.carry->order;  // the carry's groups and per-query arrays are by walk position
  } else {
    order_queries(Q.q, Q.n, order);
    if (Q.carry != nullptr) Q.carry->order = order;
  }
  if (walk->empty()) return;
  walk_q.resize(3 * Q.n);
  for (size_t i = 0; i < Q.n; ++i) {
    const double* p = Q.q + 3 * static_cast<size_t>((*walk)[i]);
    std::copy(p, p + 3, walk_q.begin() + 3 * i);
  }
  Q.q = walk_q.data();
  Q.order = walk->data();
}

}  // namespace lidarnn::nn
