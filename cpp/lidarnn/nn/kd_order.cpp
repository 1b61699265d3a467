// A median split is a selection: put the item of rank m of a range in place, the smaller ones
// before it. Here, as in Floyd and Rivest's select, a sorted sample of the range gives two
// pivots that bracket rank m with high probability; one stable pass moves the items below,
// between and above them (with AVX-512, sixteen items per step compressed into the three
// outputs); the selection goes on in the part holding rank m, about a quarter of the range,
// until at most 64 items are left, which are ranked against each other in vectors. Measured on
// the 14,381 leaves of five simulated 16 x 900 bases (the exact engine's build, minimum of 40):
// 0.97 ms, against 1.48 ms for the previous split (a histogram, then a scatter moving 16-byte
// items one at a time, then nth_element in the median's bin). Without AVX-512 the same steps
// run as scalar loops (the same order results): about 2 ms for 13,600 centres alone, where
// the vector kernel takes 0.5-0.7 ms; a whole build without AVX-512 measured within the noise of
// the previous split's (4.3 ms against 3.6-4.5 over the 14,381 leaves, minimum of 30). With AVX2
// (no compress instruction) the pass moves eight items a step, each part's lanes packed by a
// permutation from a table of the 256 masks: the order step of the build over the 10,099 leaves
// of the 16 x 900 bench workload took 0.66-0.78 ms against 1.40-1.43 ms for the scalar loops
// (an AMD EPYC with AVX2 only, minima of 40, other jobs on the second core).
#include "lidarnn/nn/kd_order.hpp"

#include <algorithm>
#include <cstring>
#include <limits>
#include <vector>

#include "lidarnn/nn/pack.hpp"

#if defined(__AVX512F__)
#if defined(__GNUC__) && !defined(__clang__)
// GCC 12's AVX-512 headers trip -Wmaybe-uninitialized on their own masked intrinsics (GCC bug
// 105593)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
#include <immintrin.h>
#define LIDARNN_KD_AVX512 1
#elif defined(__AVX2__)
#include <immintrin.h>
#define LIDARNN_KD_AVX2 1
#endif

namespace lidarnn::nn {

namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr size_t kSmall = 64;  // ranges up to this size are ranked item against item (rank_small)
constexpr int kSamples = 64;
constexpr int kReach = 8;  // pivots kReach sample ranks either side of m: about 2 sigma at 64

struct Box {
  float lo[3] = {kInf, kInf, kInf}, hi[3] = {-kInf, -kInf, -kInf};
};

// a total order of float bit patterns that agrees with < on finite floats (-0 before +0)
inline uint32_t order_bits(float f) {
  uint32_t u;
  std::memcpy(&u, &f, 4);
  return (u & 0x80000000u) ? ~u : (u | 0x80000000u);
}

class Orderer {
 public:
  Orderer(KdItems& it, size_t n) {
    for (int a = 0; a < 3; ++a) c_[a] = it.c[a].data();
    id_ = it.id.data();
    // scratch for the middle and upper parts of a pass (+16: a vector store past the end)
    for (auto& s : mid_) s.resize(n + 16);
    for (auto& s : up_) s.resize(n + 16);
    mid_id_.resize(n + 16);
    up_id_.resize(n + 16);
  }

  Box box(size_t lo, size_t hi) const {
    Box b;
    for (int a = 0; a < 3; ++a) {
      const float* v = c_[a];
      size_t i = lo;
      float mn = kInf, mx = -kInf;
#if LIDARNN_KD_AVX512
      const __m512 inf = _mm512_set1_ps(kInf), ninf = _mm512_set1_ps(-kInf);
      __m512 vmn = inf, vmx = ninf;
      for (; i < hi; i += 16) {
        const __mmask16 t = lanes(hi - i);
        vmn = _mm512_min_ps(vmn, _mm512_mask_loadu_ps(inf, t, v + i));
        vmx = _mm512_max_ps(vmx, _mm512_mask_loadu_ps(ninf, t, v + i));
      }
      mn = _mm512_reduce_min_ps(vmn);
      mx = _mm512_reduce_max_ps(vmx);
#elif LIDARNN_KD_AVX2
      __m256 vmn = _mm256_set1_ps(kInf), vmx = _mm256_set1_ps(-kInf);
      for (; i + 8 <= hi; i += 8) {
        const __m256 x = _mm256_loadu_ps(v + i);
        vmn = _mm256_min_ps(vmn, x);
        vmx = _mm256_max_ps(vmx, x);
      }
      alignas(32) float mns[8], mxs[8];
      _mm256_store_ps(mns, vmn);
      _mm256_store_ps(mxs, vmx);
      for (; i < hi; ++i) mns[0] = std::min(mns[0], v[i]), mxs[0] = std::max(mxs[0], v[i]);
      for (int l = 0; l < 8; ++l) mn = std::min(mn, mns[l]), mx = std::max(mx, mxs[l]);
#else
      // eight independent minima and maxima: one chain would wait on each compare in turn
      float mns[8], mxs[8];
      std::fill(mns, mns + 8, kInf);
      std::fill(mxs, mxs + 8, -kInf);
      for (; i + 8 <= hi; i += 8)
        for (int l = 0; l < 8; ++l)
          mns[l] = std::min(mns[l], v[i + l]), mxs[l] = std::max(mxs[l], v[i + l]);
      for (; i < hi; ++i) mns[0] = std::min(mns[0], v[i]), mxs[0] = std::max(mxs[0], v[i]);
      for (int l = 0; l < 8; ++l) mn = std::min(mn, mns[l]), mx = std::max(mx, mxs[l]);
#endif
      b.lo[a] = mn;
      b.hi[a] = mx;
    }
    return b;
  }

  // afterwards every item of [lo, m) is <= every item of [m, hi) on `axis`
  void select(size_t lo, size_t hi, size_t m, int axis) {
    const float* key = c_[axis];
    while (hi - lo > kSmall) {
      const size_t n = hi - lo;
      float smp[kSamples];
      uint32_t key32[kSamples];
      uint8_t rank[kSamples];
      for (int j = 0; j < kSamples; ++j) {
        smp[j] = key[lo + (static_cast<size_t>(j) * n) / kSamples];
        key32[j] = unique_key(smp[j], static_cast<unsigned>(j));
      }
      rank_small(key32, kSamples, rank);
      const int r = static_cast<int>(((m - lo) * kSamples) / n);
      float p1 = -kInf, p2 = kInf;
      for (int j = 0; j < kSamples; ++j) {
        if (rank[j] == r - kReach) p1 = smp[j];
        if (rank[j] == r + kReach) p2 = smp[j];
      }
      // keys within 64 float steps are ranked by position (unique_key): the two may come out
      // reversed, and the three parts must not overlap
      if (p2 < p1) std::swap(p1, p2);
      size_t n0, n1;
      partition(lo, hi, axis, p1, p2, n0, n1);
      const size_t a = lo + n0, b = a + n1;
      if (m < a) {
        hi = a;  // the sample missed low (p1 is an item of the range, so a < hi: progress)
      } else if (m >= b) {
        lo = b;  // missed high (likewise b > lo)
      } else {
        if (p1 == p2) return;  // [a, b) all equal p1: any split of it is ordered
        if (n1 == n) {         // no progress (few distinct values): nth_element on all of it
          select_packed(lo, hi, m, axis);
          return;
        }
        lo = a;
        hi = b;
      }
    }
    if (hi - lo < 2) return;
    uint32_t key32[kSmall];
    uint8_t rank[kSmall];
    for (size_t i = lo; i < hi; ++i)
      key32[i - lo] = unique_key(key[i], static_cast<unsigned>(i - lo));
    rank_small(key32, hi - lo, rank);
    uint64_t first = 0;  // bit i: item lo + i goes before m
    for (size_t i = 0; i < hi - lo; ++i) first |= static_cast<uint64_t>(rank[i] < m - lo) << i;
    split_by_mask(lo, hi, first);
  }

 private:
  // The keys of at most 64 items made distinct: the order bits with their low 6 bits replaced
  // by the item's position. Items within 64 float steps of each other (about 1e-5 relative)
  // are ordered by position, not by key: the tree's boxes come from the leaves themselves, so
  // this changes no bound, and it halves the ranking's compares.
  static uint32_t unique_key(float f, unsigned pos) { return (order_bits(f) & ~63u) | pos; }

  // rank[i]: the place of key32[i] among key32[0..n) (n <= 64, keys distinct)
  static void rank_small(const uint32_t* key32, size_t n, uint8_t* rank) {
#if LIDARNN_KD_AVX512
    __m512i k[4];
    const int nv = static_cast<int>((n + 15) / 16);
    for (int v = 0; v < nv; ++v)  // absent lanes hold the largest key, which no key is above
      k[v] = _mm512_mask_loadu_epi32(_mm512_set1_epi32(-1), lanes(n - 16 * v), key32 + 16 * v);
    for (size_t i = 0; i < n; ++i) {
      const __m512i b = _mm512_set1_epi32(static_cast<int>(key32[i]));
      unsigned cnt = 0;
      for (int v = 0; v < nv; ++v)
        cnt += static_cast<unsigned>(__builtin_popcount(_mm512_cmplt_epu32_mask(k[v], b)));
      rank[i] = static_cast<uint8_t>(cnt);
    }
#else
    for (size_t i = 0; i < n; ++i) {  // the same counts; the compiler vectorises the inner loop
      unsigned cnt = 0;
      for (size_t j = 0; j < n; ++j) cnt += key32[j] < key32[i];
      rank[i] = static_cast<uint8_t>(cnt);
    }
#endif
  }

#if LIDARNN_KD_AVX512
  static __mmask16 lanes(size_t left) {  // the lanes of a block with `left` items to go
    return left >= 16 ? static_cast<__mmask16>(0xFFFF) : static_cast<__mmask16>((1u << left) - 1u);
  }

  // The items of one block [i, i + 16) (lanes t) moved by class: m0 compressed into place at o0
  // (under a mask: it must not write past its count; a write never passes the read), m1 into
  // the middle scratch at o1 (if kMiddle), m2 into the upper scratch at o2.
  template <bool kMiddle>
  void move_block(size_t i, __mmask16 t, __mmask16 m0, __mmask16 m1, __mmask16 m2, size_t& o0,
                  size_t& o1, size_t& o2) {
    const unsigned c0 = static_cast<unsigned>(__builtin_popcount(m0));
    const __mmask16 s0 = static_cast<__mmask16>((1u << c0) - 1u);
    for (int a = 0; a < 3; ++a) {
      const __m512 v = _mm512_maskz_loadu_ps(t, c_[a] + i);
      _mm512_mask_storeu_ps(c_[a] + o0, s0, _mm512_maskz_compress_ps(m0, v));
      if (kMiddle) _mm512_storeu_ps(mid_[a].data() + o1, _mm512_maskz_compress_ps(m1, v));
      _mm512_storeu_ps(up_[a].data() + o2, _mm512_maskz_compress_ps(m2, v));
    }
    const __m512i vi = _mm512_maskz_loadu_epi32(t, id_ + i);
    _mm512_mask_storeu_epi32(id_ + o0, s0, _mm512_maskz_compress_epi32(m0, vi));
    if (kMiddle) _mm512_storeu_si512(mid_id_.data() + o1, _mm512_maskz_compress_epi32(m1, vi));
    _mm512_storeu_si512(up_id_.data() + o2, _mm512_maskz_compress_epi32(m2, vi));
    o0 += c0;
    if (kMiddle) o1 += static_cast<unsigned>(__builtin_popcount(m1));
    o2 += static_cast<unsigned>(__builtin_popcount(m2));
  }
#endif

#if LIDARNN_KD_AVX2
  // The items of one block [i, i + 8) moved by class (bits of m0, m1, m2): each part's lanes
  // packed to the front and stored whole, m0's in place at o0, m1's into the middle scratch at
  // o1 (if kMiddle), m2's into the upper scratch at o2 (the lanes past a part's count are
  // overwritten later; in place they land on items already read).
  template <bool kMiddle>
  void move8(size_t i, unsigned m0, unsigned m1, unsigned m2, size_t& o0, size_t& o1, size_t& o2) {
    const __m256i s0 = pack_lanes(m0), s1 = pack_lanes(m1), s2 = pack_lanes(m2);
    for (int a = 0; a < 3; ++a) {
      const __m256 v = _mm256_loadu_ps(c_[a] + i);
      _mm256_storeu_ps(c_[a] + o0, _mm256_permutevar8x32_ps(v, s0));
      if (kMiddle) _mm256_storeu_ps(mid_[a].data() + o1, _mm256_permutevar8x32_ps(v, s1));
      _mm256_storeu_ps(up_[a].data() + o2, _mm256_permutevar8x32_ps(v, s2));
    }
    auto at = [](uint32_t* p) { return reinterpret_cast<__m256i*>(p); };
    const __m256i vi = _mm256_loadu_si256(at(id_ + i));
    _mm256_storeu_si256(at(id_ + o0), _mm256_permutevar8x32_epi32(vi, s0));
    if (kMiddle) _mm256_storeu_si256(at(mid_id_.data() + o1), _mm256_permutevar8x32_epi32(vi, s1));
    _mm256_storeu_si256(at(up_id_.data() + o2), _mm256_permutevar8x32_epi32(vi, s2));
    o0 += static_cast<size_t>(__builtin_popcount(m0));
    if (kMiddle) o1 += static_cast<size_t>(__builtin_popcount(m1));
    o2 += static_cast<size_t>(__builtin_popcount(m2));
  }
#endif

  // stable: the items whose bit is set in `first` before the others (hi - lo <= 64)
  void split_by_mask(size_t lo, size_t hi, uint64_t first) {
#if LIDARNN_KD_AVX512
    size_t o0 = lo, o1 = 0, o2 = 0;
    for (size_t i = lo; i < hi; i += 16) {
      const __mmask16 t = lanes(hi - i);
      const __mmask16 m0 = static_cast<__mmask16>((first >> (i - lo)) & t);
      move_block<false>(i, t, m0, 0, static_cast<__mmask16>(t & ~m0), o0, o1, o2);
    }
    for (int a = 0; a < 3; ++a) std::memcpy(c_[a] + o0, up_[a].data(), o2 * sizeof(float));
    std::memcpy(id_ + o0, up_id_.data(), o2 * sizeof(uint32_t));
#else
    size_t i = lo, o0 = lo, o2 = 0;
#if LIDARNN_KD_AVX2
    for (size_t o1 = 0; i + 8 <= hi; i += 8) {
      const unsigned m0 = static_cast<unsigned>(first >> (i - lo)) & 0xFFu;
      move8<false>(i, m0, 0, 0xFFu & ~m0, o0, o1, o2);
    }
#endif
    split_stable(i, hi, o0, o2, [&](size_t j) { return ((first >> (j - lo)) & 1u) != 0; });
#endif
  }

  // stable: the items i of [lo, hi) for which first(i) holds before the others, after those of
  // an earlier part of the range (o0: where the next first one goes, o2 others already in the
  // upper scratch). Branch-free: both places are written and one advances (a write to the
  // first never passes the read).
  template <class First>
  void split_stable(size_t lo, size_t hi, size_t o0, size_t o2, First first) {
    for (size_t i = lo; i < hi; ++i) {
      const float x = c_[0][i], y = c_[1][i], z = c_[2][i];
      const uint32_t d = id_[i];
      const bool f = first(i);
      c_[0][o0] = x, c_[1][o0] = y, c_[2][o0] = z, id_[o0] = d;
      up_[0][o2] = x, up_[1][o2] = y, up_[2][o2] = z, up_id_[o2] = d;
      o0 += f;
      o2 += !f;
    }
    for (int a = 0; a < 3; ++a) std::memcpy(c_[a] + o0, up_[a].data(), o2 * sizeof(float));
    std::memcpy(id_ + o0, up_id_.data(), o2 * sizeof(uint32_t));
  }

  // nth_element on (key, position) packed in 64 bits, then the same stable split
  void select_packed(size_t lo, size_t hi, size_t m, int axis) {
    const size_t n = hi - lo;
    packed_.resize(n);
    const float* key = c_[axis];
    for (size_t i = 0; i < n; ++i) packed_[i] = (uint64_t{order_bits(key[lo + i])} << 32) | i;
    std::vector<uint64_t> sorted = packed_;
    std::nth_element(sorted.begin(), sorted.begin() + (m - lo), sorted.end());
    const uint64_t cut = sorted[m - lo];
    split_stable(lo, hi, lo, 0, [&](size_t i) { return packed_[i - lo] < cut; });
  }

  // Stable three-way partition of [lo, hi) by c[axis]: below p1 (written in place, from lo:
  // a write never passes the read), p1 .. p2 and above p2 (into scratch, then copied back).
  void partition(size_t lo, size_t hi, int axis, float p1, float p2, size_t& n0, size_t& n1) {
    const float* key = c_[axis];
    float* mf[3] = {mid_[0].data(), mid_[1].data(), mid_[2].data()};
    float* uf[3] = {up_[0].data(), up_[1].data(), up_[2].data()};
    uint32_t* mi = mid_id_.data();
    uint32_t* ui = up_id_.data();
    size_t o0 = lo, o1 = 0, o2 = 0;
    size_t i = lo;
#if LIDARNN_KD_AVX512
    const __m512 vp1 = _mm512_set1_ps(p1), vp2 = _mm512_set1_ps(p2);
    for (; i < hi; i += 16) {
      const __mmask16 t = lanes(hi - i);
      const __m512 k = _mm512_maskz_loadu_ps(t, key + i);
      const __mmask16 m0 = _mm512_mask_cmp_ps_mask(t, k, vp1, _CMP_LT_OQ);
      const __mmask16 m2 = _mm512_mask_cmp_ps_mask(t, k, vp2, _CMP_GT_OQ);
      move_block<true>(i, t, m0, static_cast<__mmask16>(t & ~(m0 | m2)), m2, o0, o1, o2);
    }
#elif LIDARNN_KD_AVX2
    // eight items a step, each part's lanes packed to the front and stored whole (the lanes
    // past a part's count are overwritten later; in place they land on items already read)
    const __m256 vp1 = _mm256_set1_ps(p1), vp2 = _mm256_set1_ps(p2);
    for (; i + 8 <= hi; i += 8) {
      const __m256 k = _mm256_loadu_ps(key + i);
      const auto m0 = static_cast<unsigned>(_mm256_movemask_ps(_mm256_cmp_ps(k, vp1, _CMP_LT_OQ)));
      const auto m2 = static_cast<unsigned>(_mm256_movemask_ps(_mm256_cmp_ps(k, vp2, _CMP_GT_OQ)));
      move8<true>(i, m0, 0xFFu & ~(m0 | m2), m2, o0, o1, o2);  // NaN in the middle, as below
    }
#endif
#if !LIDARNN_KD_AVX512
    for (; i < hi; ++i) {
      const float k = key[i];
      const float x = c_[0][i], y = c_[1][i], z = c_[2][i];
      const uint32_t d = id_[i];
      if (k < p1) {
        c_[0][o0] = x, c_[1][o0] = y, c_[2][o0] = z, id_[o0] = d;
        ++o0;
      } else if (k > p2) {
        uf[0][o2] = x, uf[1][o2] = y, uf[2][o2] = z, ui[o2] = d;
        ++o2;
      } else {  // NaN in the middle, as the vector compare
        mf[0][o1] = x, mf[1][o1] = y, mf[2][o1] = z, mi[o1] = d;
        ++o1;
      }
    }
#endif
    for (int a = 0; a < 3; ++a) {
      std::memcpy(c_[a] + o0, mf[a], o1 * sizeof(float));
      std::memcpy(c_[a] + o0 + o1, uf[a], o2 * sizeof(float));
    }
    std::memcpy(id_ + o0, mi, o1 * sizeof(uint32_t));
    std::memcpy(id_ + o0 + o1, ui, o2 * sizeof(uint32_t));
    n0 = o0 - lo;
    n1 = o1;
  }

  float* c_[3];
  uint32_t* id_;
  Buffer<float> mid_[3], up_[3];
  Buffer<uint32_t> mid_id_, up_id_;
  std::vector<uint64_t> packed_;
};

}  // namespace

void kd_order(KdItems& items, size_t fanout) {
  const size_t n = items.size();
  if (n <= fanout || fanout < 2) return;
  Orderer ord(items, n);
  size_t top_chunk = 1;  // items per child of the root
  while (top_chunk * fanout < n) top_chunk *= fanout;
  struct Range {
    size_t lo, hi, chunk;
    Box box;  // of its centres
  };
  std::vector<Range> todo;
  todo.push_back({0, n, top_chunk, ord.box(0, n)});
  while (!todo.empty()) {
    const Range r = todo.back();
    todo.pop_back();
    const size_t chunks = (r.hi - r.lo + r.chunk - 1) / r.chunk;
    if (chunks <= 1) {  // one node: order its children, unless they are the lowest level's
      if (r.chunk > fanout) todo.push_back({r.lo, r.hi, r.chunk / fanout, r.box});
      continue;
    }
    int axis = 0;
    for (int a = 1; a < 3; ++a)
      axis = r.box.hi[a] - r.box.lo[a] > r.box.hi[axis] - r.box.lo[axis] ? a : axis;
    const size_t mid = r.lo + (chunks / 2) * r.chunk;
    ord.select(r.lo, r.hi, mid, axis);
    todo.push_back({r.lo, mid, r.chunk, ord.box(r.lo, mid)});
    todo.push_back({mid, r.hi, r.chunk, ord.box(mid, r.hi)});
  }
}

}  // namespace lidarnn::nn
