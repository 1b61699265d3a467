// The exact engine's build: leaves from each base's scan order, their k-d order, and the boxes
// of the implicit tree over that order (ExactSearch, exact_search.hpp).
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#if defined(__AVX2__)
#include <immintrin.h>
#endif

#include "lidarnn/nn/exact_search.hpp"
#include "lidarnn/nn/kd_order.hpp"

namespace lidarnn::nn {

namespace {

using Run = ExactSearch::Run;
using Leaf = ExactSearch::Leaf;
using LeafIds = ExactSearch::LeafIds;
using BaseLeaves = ExactSearch::BaseLeaves;
using Siblings = ExactSearch::Siblings;
constexpr int kBlock = ExactSearch::kBlock;
constexpr int kFanout = ExactSearch::kFanout;
constexpr float kFInf = std::numeric_limits<float>::infinity();

// float bounds of a double: round_down(v) <= v <= round_up(v), by one step of the float's bit
// pattern where the conversion (round to nearest) went the wrong way, about every other time:
// chosen without a branch (a zero steps to the least subnormal of the right sign, an infinity to
// the largest float, every other float away from or towards zero by its sign)
inline float step_if(float f, bool wrong, bool up) {
  uint32_t bits;
  std::memcpy(&bits, &f, 4);
  const bool away = (bits >> 31 != 0) != up;  // up and positive, or down and negative
  const uint32_t stepped = f == 0 ? (up ? 1u : 0x80000001u) : bits + (away ? 1u : ~0u);
  bits = wrong ? stepped : bits;
  std::memcpy(&f, &bits, 4);
  return f;
}
inline float round_down(double v) {
  const float f = static_cast<float>(v);
  return step_if(f, static_cast<double>(f) > v, false);
}
inline float round_up(double v) {
  const float f = static_cast<float>(v);
  return step_if(f, static_cast<double>(f) < v, true);
}

void clear(Siblings& s) {
  std::fill(std::begin(s.lo_x), std::end(s.lo_x), kFInf);
  std::fill(std::begin(s.lo_y), std::end(s.lo_y), kFInf);
  std::fill(std::begin(s.lo_z), std::end(s.lo_z), kFInf);
  std::fill(std::begin(s.hi_x), std::end(s.hi_x), -kFInf);
  std::fill(std::begin(s.hi_y), std::end(s.hi_y), -kFInf);
  std::fill(std::begin(s.hi_z), std::end(s.hi_z), -kFInf);
}

// Where a leaf must start: brk[j] = 1 at a ring's first valid point and where point j is farther
// from point j - 1 than the jump allows (a depth edge); 1 past the end (8 bytes of padding, so
// that a leaf's end is found 8 bytes at a time). The depth edges in one pass without branches.
size_t find_breaks(const Base& b, Buffer<uint8_t>& brk) {
  constexpr double kJump2 = ExactSearch::kJumpM * ExactSearch::kJumpM;
  constexpr double kPerRange2 = ExactSearch::kJumpPerRange * ExactSearch::kJumpPerRange;
  const size_t m = b.cell.size();
  const Eigen::Vector3d o = b.T_world_base.translation();  // the base's sensor, in world
  const double ox = o.x(), oy = o.y(), oz = o.z();
  const double *wx = b.wx.data(), *wy = b.wy.data(), *wz = b.wz.data();
  brk.resize(m + 8);
  uint8_t* out = brk.data();
  for (size_t j = 1; j < m; ++j) {
    const double jump2 = std::max(kJump2, kPerRange2 * sq_dist_m2(wx[j], wy[j], wz[j], ox, oy, oz));
    out[j] = !(sq_dist_m2(wx[j], wy[j], wz[j], wx[j - 1], wy[j - 1], wz[j - 1]) <= jump2);
  }
  for (size_t j = 0; j < m;) {  // the rings' first points
    const int32_t ring_end = (b.cell[j] / b.columns + 1) * b.columns;
    out[j] = 1;
    while (j < m && b.cell[j] < ring_end) ++j;
  }
  std::fill(out + m, out + m + 8, uint8_t{1});
  size_t breaks = 0;
  for (size_t j = 0; j < m; ++j) breaks += out[j];
  return breaks;
}

#if defined(__AVX2__)
inline double least4(__m256d v) {
  v = _mm256_min_pd(v, _mm256_permute2f128_pd(v, v, 1));
  return _mm256_cvtsd_f64(_mm256_min_pd(v, _mm256_permute_pd(v, 5)));
}
inline double largest4(__m256d v) {
  v = _mm256_max_pd(v, _mm256_permute2f128_pd(v, v, 1));
  return _mm256_cvtsd_f64(_mm256_max_pd(v, _mm256_permute_pd(v, 5)));
}

// round_down (up false) or round_up of four doubles at once: the same floats, bit for bit. `up`
// is a template argument: the compare's predicate must be a constant (clang rejects a runtime one)
template <bool up>
inline __m128 round4(__m256d v) {
  const __m128 f = _mm256_cvtpd_ps(v);
  const __m256d wrong64 = _mm256_cmp_pd(_mm256_cvtps_pd(f), v, up ? _CMP_LT_OQ : _CMP_GT_OQ);
  const __m128i wrong = _mm256_castsi256_si128(_mm256_permutevar8x32_epi32(
      _mm256_castpd_si256(wrong64), _mm256_setr_epi32(0, 2, 4, 6, 0, 2, 4, 6)));
  const __m128i bits = _mm_castps_si128(f);
  const __m128i neg2 = _mm_add_epi32(_mm_srai_epi32(bits, 31), _mm_srai_epi32(bits, 31));
  // away from zero (+1) if up and positive or down and negative, else towards it (-1)
  const __m128i delta =
      up ? _mm_add_epi32(_mm_set1_epi32(1), neg2) : _mm_sub_epi32(_mm_set1_epi32(-1), neg2);
  const __m128i zero = _mm_castps_si128(_mm_cmpeq_ps(f, _mm_setzero_ps()));
  const __m128i stepped = _mm_blendv_epi8(
      _mm_add_epi32(bits, delta), _mm_set1_epi32(up ? 1 : static_cast<int>(0x80000001u)), zero);
  return _mm_castsi128_ps(_mm_blendv_epi8(bits, stepped, wrong));
}

// fill_leaf's lanes and box, eight at a time (kBlock points readable from `first` on).
void fill_lanes(const Base& b, size_t first, size_t count, Leaf& lf, LeafIds& li, double* lo,
                double* hi) {
  const __m256d n = _mm256_set1_pd(static_cast<double>(count));
  const __m256d real[2] = {_mm256_cmp_pd(_mm256_setr_pd(0, 1, 2, 3), n, _CMP_LT_OQ),
                           _mm256_cmp_pd(_mm256_setr_pd(4, 5, 6, 7), n, _CMP_LT_OQ)};
  const __m256d nan = _mm256_set1_pd(NAN), inf = _mm256_set1_pd(kInf), ninf = _mm256_set1_pd(-kInf);
  const double* src[3] = {b.wx.data() + first, b.wy.data() + first, b.wz.data() + first};
  double* dst[3] = {lf.x, lf.y, lf.z};
  for (int a = 0; a < 3; ++a) {
    __m256d mn = inf, mx = ninf;
    for (int h = 0; h < 2; ++h) {
      const __m256d v = _mm256_loadu_pd(src[a] + 4 * h);
      _mm256_store_pd(dst[a] + 4 * h, _mm256_blendv_pd(nan, v, real[h]));
      mn = _mm256_min_pd(mn, _mm256_blendv_pd(inf, v, real[h]));
      mx = _mm256_max_pd(mx, _mm256_blendv_pd(ninf, v, real[h]));
    }
    lo[a] = least4(mn);
    hi[a] = largest4(mx);
  }
  const __m256i in = _mm256_cmpgt_epi32(_mm256_set1_epi32(static_cast<int>(count)),
                                        _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
  const __m256i cells = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(b.cell.data() + first));
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(li.cell),
                      _mm256_blendv_epi8(_mm256_set1_epi32(-1), cells, in));
}
#endif

// Leaf r: points first .. first + count - 1 of base b (NaN padding: its distance never passes
// <=), its ids, its box rounded outwards to float, and its cells' run.
void fill_leaf(const Base& b, size_t first, size_t count, size_t r, BaseLeaves& bl) {
  Leaf& lf = bl.leaves[r];
  LeafIds& li = bl.ids[r];
  li.count = static_cast<int32_t>(count);
  li.base = -1;
  double lo[3] = {kInf, kInf, kInf}, hi[3] = {-kInf, -kInf, -kInf};
#if defined(__AVX2__)
  const bool lanes = first + kBlock <= b.cell.size();  // the last leaf of a base: the loop
  if (lanes) fill_lanes(b, first, count, lf, li, lo, hi);
#else
  const bool lanes = false;
#endif
  for (size_t l = 0; l < static_cast<size_t>(kBlock) && !lanes; ++l) {
    const bool real = l < count;
    const size_t src = real ? first + l : first;
    const double x = b.wx[src], y = b.wy[src], z = b.wz[src];
    lf.x[l] = real ? x : NAN;
    lf.y[l] = real ? y : NAN;
    lf.z[l] = real ? z : NAN;
    li.cell[l] = real ? b.cell[src] : -1;
    lo[0] = std::min(lo[0], x), lo[1] = std::min(lo[1], y), lo[2] = std::min(lo[2], z);
    hi[0] = std::max(hi[0], x), hi[1] = std::max(hi[1], y), hi[2] = std::max(hi[2], z);
  }
  for (size_t l = 0; l < count; ++l) bl.run_of_cell[b.cell[first + l]] = static_cast<int32_t>(r);
  Run& u = bl.runs[r];
#if defined(__AVX2__)
  alignas(16) float flo[4], fhi[4];
  _mm_store_ps(flo, round4<false>(_mm256_setr_pd(lo[0], lo[1], lo[2], lo[2])));
  _mm_store_ps(fhi, round4<true>(_mm256_setr_pd(hi[0], hi[1], hi[2], hi[2])));
  u = {{flo[0], flo[1], flo[2]}, {fhi[0], fhi[1], fhi[2]}, 0, 0};
#else
  u = {{round_down(lo[0]), round_down(lo[1]), round_down(lo[2])},
       {round_up(hi[0]), round_up(hi[1]), round_up(hi[2])},
       0,
       0};
#endif
  u.first = static_cast<uint32_t>(first);
  u.count = static_cast<uint32_t>(count);
}

// The leaves of base b: runs of consecutive valid points of one ring, at most kBlock, cut at
// depth edges (find_breaks), in Leaf form with their boxes.
void cut_leaves(const Base& b, BaseLeaves& bl) {
  Buffer<uint8_t> brk;
  const size_t m = b.cell.size();
  const size_t most = find_breaks(b, brk) + m / kBlock + 1;  // every break and every 8th point
  bl.runs.resize(most);
  bl.leaves.resize(most);
  bl.ids.resize(most);
  bl.run_of_cell.assign(static_cast<size_t>(b.rings) * b.columns, -1);
  size_t r = 0;
  for (size_t j = 0; j < m; ++r) {
    uint64_t next;  // bytes j + 1 .. j + 7: where the next break is, if within this leaf
    std::memcpy(&next, brk.data() + j + 1, 8);
    next &= 0x00FFFFFFFFFFFFFFull;
    const size_t count = next != 0 ? 1 + static_cast<size_t>(__builtin_ctzll(next)) / 8 : 8;
    fill_leaf(b, j, count, r, bl);
    j += count;
  }
  bl.runs.resize(r);
  bl.leaves.resize(r);
  bl.ids.resize(r);
}

}  // namespace

ExactSearch::ExactSearch(const BaseSet& set, const ExactSearch* reuse) {
  const auto t0 = std::chrono::steady_clock::now();
  take_base_leaves(set, reuse);
  KdItems cs;
  Buffer<uint32_t> run_base;
  order_leaves(cs, run_base);
  place_leaves(cs, run_base, reuse != nullptr);
  build_parents();
  static std::atomic<uint64_t> builds{0};
  build_id_ = ++builds;
  build_ms_ =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

// 1. Leaves: runs of consecutive valid points of one ring of one base, at most kBlock, cut at
// depth edges; their boxes rounded outwards to float, their points in Leaf form. They depend on
// their base alone: a keyed base of `reuse` shares them.
void ExactSearch::take_base_leaves(const BaseSet& set, const ExactSearch* reuse) {
  base_leaves_.clear();
  for (size_t bi = 0; bi < set.size(); ++bi) {
    const Base& b = set.base(bi);
    std::shared_ptr<const BaseLeaves> old;
    if (reuse != nullptr && b.key != 0)
      for (const auto& o : reuse->base_leaves_)
        if (o->key == b.key) old = o;
    if (old != nullptr) {
      base_leaves_.push_back(std::move(old));
      continue;
    }
    auto bl = std::make_shared<BaseLeaves>();
    bl->key = b.key;
    cut_leaves(b, *bl);
    base_leaves_.push_back(std::move(bl));
  }
}

// 2. The order of the leaves, so that every run of kFanout^l leaves starting at a multiple of
// kFanout^l (a node of the implicit tree) is compact: k-d median splits of their centres (of
// the float box: only the order uses them; nn/kd_order.hpp). cs.id: the run over all bases;
// run_base: its base.
void ExactSearch::order_leaves(KdItems& cs, Buffer<uint32_t>& run_base) {
  std::vector<uint32_t> run_first(1, 0);  // per base: its first run over all bases
  for (const auto& bl : base_leaves_)
    run_first.push_back(run_first.back() + static_cast<uint32_t>(bl->runs.size()));
  const size_t nl = run_first.back();
  cs.resize(nl);
  run_base.resize(nl);
  size_t g = 0;
  for (size_t bi = 0; bi < base_leaves_.size(); ++bi)
    for (const Run& u : base_leaves_[bi]->runs) {
      for (int a = 0; a < 3; ++a) cs.c[a][g] = 0.5f * u.lo[a] + 0.5f * u.hi[a];
      cs.id[g] = static_cast<uint32_t>(g);
      run_base[g++] = static_cast<uint32_t>(bi);
    }
  run_first_ = std::move(run_first);
  kd_order(cs, kFanout);
}

// 3. Leaves in that order, and their boxes (level 0). A one-off engine copies the leaves there
// from their bases, so that the leaves of a node are next to each other in memory too
// (measured: twice as fast on the 145,000-point Helios bases as reading the points in scan
// order from the BaseSet). An engine built with `reuse` is one of a sequence of rebuilds (an
// odometry, at every new base), where the copy is paid again and again for the kept bases: it
// points at its bases' leaves instead (measured on the simulated drives at 10 and 20 m/s: the
// rebuild over 12,000 leaves 0.3-0.4 ms shorter, the same search time; but the whole-scan query
// on the dense Helios bases 17 % slower that way, hence the copy for one-off engines).
void ExactSearch::place_leaves(const KdItems& cs, const Buffer<uint32_t>& run_base, bool share) {
  const size_t nl = cs.size();
  own_leaves_.clear();
  if (!share) own_leaves_.resize(nl);
  leaves_.resize(nl);  // every element is written below (Buffer leaves them uninitialised)
  leaf_ids_.resize(nl);
  leaf_of_run_.resize(nl);
  boxes_.clear();
  level_size_.clear();
  boxes_.emplace_back((nl + kFanout - 1) / kFanout);
  level_size_.push_back(nl);
  for (Siblings& s : boxes_[0]) clear(s);
  constexpr size_t kAhead = 8;  // the leaves come from all over their bases: requested early
  for (size_t i = 0; i < nl; ++i) {
    if (i + kAhead < nl) {
      const uint32_t g = cs.id[i + kAhead], bi = run_base[g];
      const BaseLeaves& bl = *base_leaves_[bi];
      const uint32_t r = g - run_first_[bi];
      const char* lf = reinterpret_cast<const char*>(&bl.leaves[r]);
      __builtin_prefetch(lf);
      __builtin_prefetch(lf + 64);
      __builtin_prefetch(lf + 128);
      __builtin_prefetch(&bl.ids[r]);
      __builtin_prefetch(&bl.runs[r]);
    }
    const uint32_t g = cs.id[i], bi = run_base[g], r = g - run_first_[bi];
    const BaseLeaves& bl = *base_leaves_[bi];
    leaf_of_run_[g] = static_cast<int32_t>(i);
    if (share) {
      leaves_[i] = &bl.leaves[r];
    } else {
      std::memcpy(&own_leaves_[i], &bl.leaves[r], sizeof(Leaf));
      leaves_[i] = &own_leaves_[i];
    }
    leaf_ids_[i] = bl.ids[r];
    leaf_ids_[i].base = static_cast<int32_t>(bi);
    const Run& u = bl.runs[r];
    Siblings& s = boxes_[0][i / kFanout];
    const size_t o = i % kFanout;
    s.lo_x[o] = u.lo[0];
    s.lo_y[o] = u.lo[1];
    s.lo_z[o] = u.lo[2];
    s.hi_x[o] = u.hi[0];
    s.hi_y[o] = u.hi[1];
    s.hi_z[o] = u.hi[2];
  }
}

// 4. Parents: the box of every kFanout consecutive nodes, up to a single root.
void ExactSearch::build_parents() {
  while (level_size_.back() > 1) {
    const Buffer<Siblings>& below = boxes_.back();
    const size_t n_up = below.size();
    Buffer<Siblings> up((n_up + kFanout - 1) / kFanout);
    for (Siblings& s : up) clear(s);
    for (size_t i = 0; i < n_up; ++i) {
      const Siblings& c = below[i];
      Siblings& s = up[i / kFanout];
      const size_t o = i % kFanout;
      s.lo_x[o] = *std::min_element(c.lo_x, c.lo_x + kFanout);
      s.lo_y[o] = *std::min_element(c.lo_y, c.lo_y + kFanout);
      s.lo_z[o] = *std::min_element(c.lo_z, c.lo_z + kFanout);
      s.hi_x[o] = *std::max_element(c.hi_x, c.hi_x + kFanout);
      s.hi_y[o] = *std::max_element(c.hi_y, c.hi_y + kFanout);
      s.hi_z[o] = *std::max_element(c.hi_z, c.hi_z + kFanout);
    }
    boxes_.push_back(std::move(up));
    level_size_.push_back(n_up);
  }
}

}  // namespace lidarnn::nn
