// The exact engine's inner loops, each in a scalar, an AVX2 and an AVX-512 form that give the
// same values bit for bit: the distances of a leaf's points to a query (all of them, or only the
// nearest for k = 1), and the lower bounds of a node's children to a group's box with the walk's
// step into the nearest of them. Internal to nn/exact/.
//
// The bound, and why skipping is safe without any rounding slack.
//
// Every box holds float bounds lo <= hi per axis with lo <= v <= hi for the double world
// coordinate v of every point below it (leaf bounds are the points' min / max rounded outwards
// to float, parents' the min / max of their children's, both exact). For a query q (double)
// the box's lower bound is computed in float64, in the order sq_dist_m2 uses:
//   a_x = max(0, lo_x - q_x, q_x - hi_x) (each difference rounded), lb = (a_x*a_x + a_y*a_y) +
//   a_z*a_z.
// Claim: lb <= sq_dist_m2(q, p), both as computed, for every point p in the box. Per axis:
// if q_x < lo_x <= p_x then p_x - q_x >= lo_x - q_x exactly, and IEEE round-to-nearest is
// monotone, so fl(lo_x - q_x) <= fl(p_x - q_x) = |fl(q_x - p_x)| (rounding is sign-symmetric);
// the same with hi_x when q_x > hi_x; otherwise both differences are <= 0, so a_x = 0. Hence
// 0 <= a_x <= |dx| as computed, and fl(a*a) and fl(a + b) are monotone in nonnegative operands
// (gradual underflow keeps this; the library is built without fast-math and with
// -ffp-contract=off, so no fused operation differs between the two formulas). So the computed
// lb is below every computed candidate distance of the box, not only the exact one.
// Groups: queries searched together (ExactSearch::kGroup) use the bound of the box [glo, ghi]
// of their coordinates (the exact min / max of doubles), a_x = max(0, lo_x - ghi_x, glo_x - hi_x).
// For each query q of the group glo_x <= q_x <= ghi_x, so lo_x - ghi_x <= lo_x - q_x exactly and,
// rounding being monotone, fl(lo_x - ghi_x) <= fl(lo_x - q_x) (the same for hi_x): the group's lb
// is below each query's own lb, hence below every computed candidate distance of the box for
// every query. A node is skipped only if its group lb exceeds the largest w of the group, so it
// could change no query's answer; every leaf reached is offered to each query against its own w.
// A candidate enters the KBest only if its distance is <= w = KBest::worst() (the k-th best, or
// the cut-off max_distance^2 while fewer than k are known; an equal distance can still win on
// the (base, index) tie rule), so a box with lb > w (strict) holds no point that could change the
// answer, and skipping it is exact. w only shrinks during a query, so a box skipped stays
// skippable; a box taken from the stack is tested again against the current w.
//
// The order of the walk (nearest box first, the k-d order of the leaves, where a leaf ends,
// the seed leaves visited first: a caller's hint, the previous group's leaves)
// only decides how fast w shrinks, never which points can be skipped.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>

#if defined(__AVX512F__) && defined(__AVX512VL__)
#if defined(__GNUC__) && !defined(__clang__)
// GCC 12's AVX-512 headers trip -Wmaybe-uninitialized on their own masked intrinsics (GCC bug
// 105593)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
#include <immintrin.h>
#define LIDARNN_EXACT_AVX512 1
#elif defined(__AVX2__)
#include <immintrin.h>
#define LIDARNN_EXACT_AVX2 1
#endif

#include "lidarnn/nn/exact_search.hpp"

namespace lidarnn::nn::exact {

using Leaf = ExactSearch::Leaf;
using Siblings = ExactSearch::Siblings;
constexpr int kBlock = ExactSearch::kBlock;
constexpr int kFanout = ExactSearch::kFanout;

#if LIDARNN_EXACT_AVX512
/// The squared distances of p to the leaf's eight lanes (the same operations as sq_dist_m2).
inline __m512d leaf_distances(const double* p, const Leaf& lf) {
  const __m512d dx = _mm512_sub_pd(_mm512_set1_pd(p[0]), _mm512_load_pd(lf.x));
  const __m512d dy = _mm512_sub_pd(_mm512_set1_pd(p[1]), _mm512_load_pd(lf.y));
  const __m512d dz = _mm512_sub_pd(_mm512_set1_pd(p[2]), _mm512_load_pd(lf.z));
  const __m512d dv = _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy)),
                                   _mm512_mul_pd(dz, dz));
  return dv;
}
#endif

/// Calls offer(lane, d) for each point of the leaf whose distance d to p (the same operations as
/// sq_dist_m2) is <= w, in lane order; offer may shrink w. NaN padding never passes <=.
template <class Offer>
inline void leaf_candidates(const double* p, const Leaf& lf, const double& w, Offer&& offer) {
  double d[kBlock];
#if LIDARNN_EXACT_AVX512
  const __m512d dv = leaf_distances(p, lf);
  _mm512_storeu_pd(d, dv);
  // only the lanes that can enter the k best
  for (unsigned lanes = _mm512_cmp_pd_mask(dv, _mm512_set1_pd(w), _CMP_LE_OQ); lanes != 0;
       lanes &= lanes - 1) {
    const int l = __builtin_ctz(lanes);
    if (d[l] <= w) offer(l, d[l]);
  }
#elif LIDARNN_EXACT_AVX2
  const __m256d px = _mm256_set1_pd(p[0]), py = _mm256_set1_pd(p[1]), pz = _mm256_set1_pd(p[2]);
  const __m256d wv = _mm256_set1_pd(w);
  unsigned lanes = 0;
  for (int h = 0; h < kBlock; h += 4) {
    const __m256d dx = _mm256_sub_pd(px, _mm256_load_pd(lf.x + h));
    const __m256d dy = _mm256_sub_pd(py, _mm256_load_pd(lf.y + h));
    const __m256d dz = _mm256_sub_pd(pz, _mm256_load_pd(lf.z + h));
    const __m256d dv = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)),
                                     _mm256_mul_pd(dz, dz));
    _mm256_storeu_pd(d + h, dv);
    lanes |= static_cast<unsigned>(_mm256_movemask_pd(_mm256_cmp_pd(dv, wv, _CMP_LE_OQ))) << h;
  }
  for (; lanes != 0; lanes &= lanes - 1) {  // only the lanes that can enter the k best
    const int l = __builtin_ctz(lanes);
    if (d[l] <= w) offer(l, d[l]);
  }
#else
  for (int l = 0; l < kBlock; ++l)  // vectorised
    d[l] = sq_dist_m2(p[0], p[1], p[2], lf.x[l], lf.y[l], lf.z[l]);
  for (int l = 0; l < kBlock; ++l)
    if (d[l] <= w) offer(l, d[l]);
#endif
}

/// The least distance of the leaf's points to p (the same operations as sq_dist_m2) and the
/// first lane holding it (lane -1, distance inf: no point, or none finite). For k = 1 this is
/// all a leaf can give a query: within a leaf the lanes run in cell order, so of equal
/// distances the first wins the (base, index) tie rule too.
struct Nearest {
  double d;
  int lane;
};
inline Nearest leaf_nearest(const double* p, const Leaf& lf) {
#if LIDARNN_EXACT_AVX512
  const __m512d dv = leaf_distances(p, lf);
  const double m = _mm512_reduce_min_pd(_mm512_min_pd(dv, _mm512_set1_pd(kInf)));  // NaN: inf
  const unsigned eq = _mm512_cmp_pd_mask(dv, _mm512_set1_pd(m), _CMP_EQ_OQ);
  return {m, eq != 0 ? __builtin_ctz(eq) : -1};
#elif LIDARNN_EXACT_AVX2
  const __m256d px = _mm256_set1_pd(p[0]), py = _mm256_set1_pd(p[1]), pz = _mm256_set1_pd(p[2]);
  const __m256d inf = _mm256_set1_pd(kInf);
  __m256d dv[2];
  for (int h = 0; h < 2; ++h) {
    const __m256d dx = _mm256_sub_pd(px, _mm256_load_pd(lf.x + 4 * h));
    const __m256d dy = _mm256_sub_pd(py, _mm256_load_pd(lf.y + 4 * h));
    const __m256d dz = _mm256_sub_pd(pz, _mm256_load_pd(lf.z + 4 * h));
    // min(d, inf) takes inf where d is NaN (the padding)
    dv[h] = _mm256_min_pd(_mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)),
                                        _mm256_mul_pd(dz, dz)),
                          inf);
  }
  __m256d m = _mm256_min_pd(dv[0], dv[1]);
  m = _mm256_min_pd(m, _mm256_permute2f128_pd(m, m, 1));
  m = _mm256_min_pd(m, _mm256_permute_pd(m, 5));  // the least in every lane
  const unsigned eq =
      static_cast<unsigned>(_mm256_movemask_pd(_mm256_cmp_pd(dv[0], m, _CMP_EQ_OQ))) |
      static_cast<unsigned>(_mm256_movemask_pd(_mm256_cmp_pd(dv[1], m, _CMP_EQ_OQ))) << 4;
  const double md = _mm256_cvtsd_f64(m);
  return {md, md < kInf ? __builtin_ctz(eq) : -1};
#else
  Nearest best{kInf, -1};
  for (int l = 0; l < kBlock; ++l) {
    const double d = sq_dist_m2(p[0], p[1], p[2], lf.x[l], lf.y[l], lf.z[l]);
    if (d < best.d) best = {d, l};
  }
  return best;
#endif
}

/// The walk's stack: lower bound, and node << 5 | level (levels < 32).
struct Stack {
  double* lb;
  uint32_t* node;
  size_t sp = 0;
};

#if LIDARNN_EXACT_AVX512 || LIDARNN_EXACT_AVX2
// The three cache lines of every child in `keep` (its Siblings or Leaf), requested at once.
template <class Prefetch>
inline void prefetch_children(unsigned keep, uint32_t first_child, Prefetch&& prefetch) {
  for (unsigned pk = keep; pk != 0; pk &= pk - 1) {
    const char* a = prefetch(first_child + __builtin_ctz(pk));
    _mm_prefetch(a, _MM_HINT_T0);
    _mm_prefetch(a + 64, _MM_HINT_T0);
    _mm_prefetch(a + 128, _MM_HINT_T0);
  }
}
#endif

/// The walk's step from one node (level >= 1): the lower bounds of its `real` children, boxes
/// `sb`, to the group's box (below every query's own bound, see the top); of those <= thr, the
/// nearest (the first of the least) is returned and the others are pushed, in child order; -1:
/// none qualifies. prefetch(child): the address of a qualifying child's three cache lines.
#if LIDARNN_EXACT_AVX512
/// The group's box, broadcast once per group.
struct GroupBox {
  __m512d lo_x, lo_y, lo_z, hi_x, hi_y, hi_z, zero;
  GroupBox(const double* glo, const double* ghi)
      : lo_x(_mm512_set1_pd(glo[0])),
        lo_y(_mm512_set1_pd(glo[1])),
        lo_z(_mm512_set1_pd(glo[2])),
        hi_x(_mm512_set1_pd(ghi[0])),
        hi_y(_mm512_set1_pd(ghi[1])),
        hi_z(_mm512_set1_pd(ghi[2])),
        zero(_mm512_setzero_pd()) {}
};

inline __m512d child_bounds(const GroupBox& g, const Siblings& sb) {
  const __m512d ax = _mm512_max_pd(
      g.zero, _mm512_max_pd(_mm512_sub_pd(_mm512_cvtps_pd(_mm256_load_ps(sb.lo_x)), g.hi_x),
                            _mm512_sub_pd(g.lo_x, _mm512_cvtps_pd(_mm256_load_ps(sb.hi_x)))));
  const __m512d ay = _mm512_max_pd(
      g.zero, _mm512_max_pd(_mm512_sub_pd(_mm512_cvtps_pd(_mm256_load_ps(sb.lo_y)), g.hi_y),
                            _mm512_sub_pd(g.lo_y, _mm512_cvtps_pd(_mm256_load_ps(sb.hi_y)))));
  const __m512d az = _mm512_max_pd(
      g.zero, _mm512_max_pd(_mm512_sub_pd(_mm512_cvtps_pd(_mm256_load_ps(sb.lo_z)), g.hi_z),
                            _mm512_sub_pd(g.lo_z, _mm512_cvtps_pd(_mm256_load_ps(sb.hi_z)))));
  return _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(ax, ax), _mm512_mul_pd(ay, ay)),
                       _mm512_mul_pd(az, az));
}

/// The first lane of `keep` holding the least of `lb` over `keep` (keep != 0).
inline int least_lane(__m512d lb, __mmask8 keep) {
  const double m = _mm512_mask_reduce_min_pd(keep, lb);
  return __builtin_ctz(_mm512_mask_cmp_pd_mask(keep, lb, _mm512_set1_pd(m), _CMP_EQ_OQ));
}

template <class Prefetch>
inline int descend(const GroupBox& g, const Siblings& sb, int real, double thr,
                   uint32_t first_child, uint32_t cl, Stack& st, Prefetch&& prefetch) {
  const __m512d lbv = child_bounds(g, sb);
  unsigned keep = _mm512_mask_cmp_pd_mask(static_cast<__mmask8>((1u << real) - 1u), lbv,
                                          _mm512_set1_pd(thr), _CMP_LE_OQ);
  if (keep == 0) return -1;
  // every qualifying child's memory requested at once (the walk reaches most of them soon, and
  // their loads then overlap instead of following each other; measured: the odometry's search
  // about 10 % faster on the 10 m/s street)
  prefetch_children(keep, first_child, prefetch);
  const int lane =
      (keep & (keep - 1)) == 0 ? __builtin_ctz(keep) : least_lane(lbv, static_cast<__mmask8>(keep));
  keep &= ~(1u << lane);
  if (keep != 0) {
    const __m256i ids = _mm256_add_epi32(_mm256_set1_epi32(static_cast<int>(first_child)),
                                         _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
    _mm512_mask_compressstoreu_pd(st.lb + st.sp, static_cast<__mmask8>(keep), lbv);
    _mm256_mask_compressstoreu_epi32(
        st.node + st.sp, static_cast<__mmask8>(keep),
        _mm256_or_si256(_mm256_slli_epi32(ids, 5), _mm256_set1_epi32(static_cast<int>(cl))));
    st.sp += __builtin_popcount(keep);
  }
  return lane;
}
#elif LIDARNN_EXACT_AVX2
/// The group's box, broadcast once per group.
struct GroupBox {
  __m256d lo[3], hi[3];
  GroupBox(const double* glo, const double* ghi) {
    for (int a = 0; a < 3; ++a) lo[a] = _mm256_set1_pd(glo[a]), hi[a] = _mm256_set1_pd(ghi[a]);
  }
};

// The bound of one axis for children h .. h + 3: max(0, max(lo - ghi, glo - hi)).
inline __m256d axis_gap(const GroupBox& g, int a, const float* lo, const float* hi) {
  return _mm256_max_pd(_mm256_setzero_pd(),
                       _mm256_max_pd(_mm256_sub_pd(_mm256_cvtps_pd(_mm_load_ps(lo)), g.hi[a]),
                                     _mm256_sub_pd(g.lo[a], _mm256_cvtps_pd(_mm_load_ps(hi)))));
}

template <class Prefetch>
inline int descend(const GroupBox& g, const Siblings& sb, int real, double thr,
                   uint32_t first_child, uint32_t cl, Stack& st, Prefetch&& prefetch) {
  alignas(32) double lb[kFanout];
  const __m256d tv = _mm256_set1_pd(thr);
  unsigned keep = 0;
  for (int h = 0; h < kFanout; h += 4) {
    const __m256d ax = axis_gap(g, 0, sb.lo_x + h, sb.hi_x + h);
    const __m256d ay = axis_gap(g, 1, sb.lo_y + h, sb.hi_y + h);
    const __m256d az = axis_gap(g, 2, sb.lo_z + h, sb.hi_z + h);
    const __m256d v = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(ax, ax), _mm256_mul_pd(ay, ay)),
                                    _mm256_mul_pd(az, az));
    _mm256_store_pd(lb + h, v);
    keep |= static_cast<unsigned>(_mm256_movemask_pd(_mm256_cmp_pd(v, tv, _CMP_LE_OQ))) << h;
  }
  keep &= (1u << real) - 1u;
  if (keep == 0) return -1;
  // every qualifying child's memory requested at once (see the AVX-512 form)
  prefetch_children(keep, first_child, prefetch);
  int lane = __builtin_ctz(keep);  // the first of the least
  for (unsigned k = keep & (keep - 1); k != 0; k &= k - 1) {
    const int o = __builtin_ctz(k);
    if (lb[o] < lb[lane]) lane = o;
  }
  for (unsigned k = keep & ~(1u << lane); k != 0; k &= k - 1) {  // the others, in child order
    const int o = __builtin_ctz(k);
    st.lb[st.sp] = lb[o];
    st.node[st.sp++] = (first_child + static_cast<uint32_t>(o)) << 5 | cl;
  }
  return lane;
}
#else
/// The group's box.
struct GroupBox {
  const double *glo, *ghi;
  GroupBox(const double* lo, const double* hi) : glo(lo), ghi(hi) {}
};

template <class Prefetch>
inline int descend(const GroupBox& g, const Siblings& s, int real, double thr, uint32_t first_child,
                   uint32_t cl, Stack& st, Prefetch&&) {
  const double *glo = g.glo, *ghi = g.ghi;
  double lb[kFanout];
  for (int o = 0; o < kFanout; ++o) {  // vectorised
    const double ax = std::max(0.0, std::max(static_cast<double>(s.lo_x[o]) - ghi[0],
                                             glo[0] - static_cast<double>(s.hi_x[o])));
    const double ay = std::max(0.0, std::max(static_cast<double>(s.lo_y[o]) - ghi[1],
                                             glo[1] - static_cast<double>(s.hi_y[o])));
    const double az = std::max(0.0, std::max(static_cast<double>(s.lo_z[o]) - ghi[2],
                                             glo[2] - static_cast<double>(s.hi_z[o])));
    lb[o] = ax * ax + ay * ay + az * az;
  }
  int lane = -1;
  for (int o = 0; o < real; ++o)  // the first of the least
    if (lb[o] <= thr && (lane < 0 || lb[o] < lb[lane])) lane = o;
  if (lane < 0) return -1;
  for (int o = 0; o < real; ++o) {  // branch-free
    st.lb[st.sp] = lb[o];
    st.node[st.sp] = (first_child + o) << 5 | cl;
    st.sp += lb[o] <= thr && o != lane;
  }
  return lane;
}
#endif

}  // namespace lidarnn::nn::exact
