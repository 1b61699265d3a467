#include "lidarnn/nn/brute_force.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <type_traits>
#include <limits>
#include <vector>

#include "lidarnn/error.hpp"

namespace lidarnn::nn {

void check_options(const QueryOptions& opt) {
  if (opt.k < 1 || opt.k > 64) throw Error("k must be in 1..64, got " + std::to_string(opt.k));
  if (!(opt.max_distance_m > 0)) throw Error("max_distance must be > 0");
  if (opt.threads < 1) throw Error("threads must be >= 1");
}

// The float32 pass, and why it misses no candidate.
//
// c is a centre of the points (double). A base point p is stored as f_i = fl32(fl64(p_i - c_i)),
// a query q as g_i = fl32(fl64(q_i - c_i)). With u32 = 2^-24, u64 = 2^-53 (round to nearest),
// |f_i - (p_i - c_i)| <= (u32 + 2 u64) S_p + 2^-149 with S_p >= |p_i - c_i| for every point, and
// the same for g with S_q = max_i |q_i - c_i|; so the float difference vector is within
// sqrt(3) e of q - p, e = (u32 + 2 u64)(S_p + S_q) + 2^-148, and its exact length
// D_f <= D + sqrt(3) e, D = |q - p|. The float32 squared distance (3 differences, 3 squares, 2
// sums, each rounded: relative error u32, plus 2^-149 absolute per operation near underflow) is d32
// <= D_f^2 (1 + 6 u32) + 1e-44. A point can enter the KBest only if its float64 distance d64 <= w;
// d64 >= D^2 (1 - u64)^5, so D <= sqrt(w) (1 + 3 u64). Hence every such point has d32 <= T(w) =
// (sqrt(w) (1 + 1e-12) + 2 e)^2 (1 + 1e-6) + 1e-30, even after T is rounded to float (another u32):
// the float pass flags every point the float64 pass would offer, and each flagged point is then
// offered with its float64 distance, exactly as before. The float pass runs only while S_p <=
// kMaxFloatSpreadM (beyond, e and so T grow: the float64 pass runs alone). Built without fast-math
// and with -ffp-contract=off (no fused operations).
//
// The search, and why it is exact. Two phases per chunk of queries. A: for each block of
// kBlock base points, each query's least float32 distance to it (a branch-free vector min; the
// block stays in L1 while every query of the chunk takes it). B: per query, the blocks in
// increasing order of that least distance, each scanned (float32 test, then float64 distance
// offered to the KBest) while its least distance is <= T(w) for the current k-th best w. A
// block whose least float distance exceeds T(w) holds no point the float64 pass would offer
// (the proof above), and w only shrinks, so every later block in that order is skipped too.
// The KBest keeps the k least under a total order (distance, then base, then index), so the
// order of the offers does not change the answer. Without the float pass (spread too large)
// the same runs on float64 with T(w) = w. Why two phases: the base points lie in scan order,
// not near any query, so a single pass that offers as it goes improved w in many blocks and
// rescanned each of them; phase B scans about one block a query.
namespace {
constexpr size_t kBlock =
    256;                     // base points per block: B scans one block a query, A's min per block
constexpr size_t kTile = 4;  // queries sharing one pass over a block (unrolled below)
constexpr size_t kChunk = 64;  // queries taking each block in turn while it is in L1
constexpr double kU32 = 5.9604644775390625e-8;   // 2^-24
constexpr double kU64 = 1.1102230246251565e-16;  // 2^-53
constexpr double kMaxFloatSpreadM = 1e7;

// 64-byte vectors (GCC / Clang vector extensions): 16 floats or 8 doubles, lane-wise IEEE
// operations in the order of sq_dist_m2, so a lane's distance equals the scalar one bit for bit
typedef float VecF __attribute__((vector_size(64)));
typedef double VecD __attribute__((vector_size(64)));
template <typename T>
struct VecOf;
template <>
struct VecOf<float> {
  using type = VecF;
};
template <>
struct VecOf<double> {
  using type = VecD;
};

template <typename T>
inline T sq_dist(T qx, T qy, T qz, T bx, T by, T bz) {
  const T dx = qx - bx, dy = qy - by, dz = qz - bz;
  return dx * dx + dy * dy + dz * dz;
}

// T(w) of the proof above, as a float: every point with float64 distance <= w has its float32
// distance <= T(w); -1 (nothing passes) for a padding query (w < 0)
float float_threshold(double w, double e) {
  if (!(w >= 0)) return -1.0f;
  const double r = std::sqrt(w) * (1 + 1e-12) + 2 * e;
  const double t = r * r * (1 + 1e-6) + 1e-30;
  return t < static_cast<double>(std::numeric_limits<float>::max())
             ? static_cast<float>(t)
             : std::numeric_limits<float>::infinity();
}

// Phase A's kernel: the least distance of each of 4 queries (g: x, y, z of each) to the block
// [j0, j0 + kBlock) (NaN padding never wins a min). The ceiling brute force is measured against.
template <typename T>
inline void block_mins(const T* x, const T* y, const T* z, size_t j0, const T* g, T* out) {
  using V = typename VecOf<T>::type;
  constexpr size_t kLanes = sizeof(V) / sizeof(T);
  const T inf = std::numeric_limits<T>::infinity();
  V m0 = V{} + inf, m1 = m0, m2 = m0, m3 = m0;
  for (size_t j = j0; j < j0 + kBlock; j += kLanes) {
    V px, py, pz;
    std::memcpy(&px, x + j, sizeof(V));
    std::memcpy(&py, y + j, sizeof(V));
    std::memcpy(&pz, z + j, sizeof(V));
    const V d0 = sq_dist<V>(V{} + g[0], V{} + g[1], V{} + g[2], px, py, pz);
    const V d1 = sq_dist<V>(V{} + g[3], V{} + g[4], V{} + g[5], px, py, pz);
    const V d2 = sq_dist<V>(V{} + g[6], V{} + g[7], V{} + g[8], px, py, pz);
    const V d3 = sq_dist<V>(V{} + g[9], V{} + g[10], V{} + g[11], px, py, pz);
    m0 = d0 < m0 ? d0 : m0;  // NaN (padding) compares false: the min stays
    m1 = d1 < m1 ? d1 : m1;
    m2 = d2 < m2 ? d2 : m2;
    m3 = d3 < m3 ? d3 : m3;
  }
  T r[4] = {inf, inf, inf, inf};
  for (size_t l = 0; l < kLanes; ++l) {
    r[0] = std::min(r[0], m0[l]);
    r[1] = std::min(r[1], m1[l]);
    r[2] = std::min(r[2], m2[l]);
    r[3] = std::min(r[3], m3[l]);
  }
  std::memcpy(out, r, sizeof r);
}

// The coordinates phase A reads, padded with NaN to whole blocks: float32 minus the centre, or
// (without the float pass) the float64 world coordinates themselves
template <typename T>
void fill_padded(const Buffer<double>& src, double centre, std::vector<T>& dst) {
  const size_t m = src.size(), padded = (m + kBlock - 1) / kBlock * kBlock;
  dst.assign(padded, std::numeric_limits<T>::quiet_NaN());
  for (size_t j = 0; j < m; ++j) dst[j] = static_cast<T>(src[j] - centre);
}
}  // namespace

BruteForce::BruteForce(const BaseSet& bases) : set_(bases) {
  const size_t m = bases.points();
  if (m == 0) return;
  const Buffer<double>* w[3] = {&bases.wx(), &bases.wy(), &bases.wz()};
  double spread = 0;
  for (int a = 0; a < 3; ++a) {
    const auto [lo, hi] = std::minmax_element(w[a]->begin(), w[a]->end());
    centre_m_[a] = 0.5 * *lo + 0.5 * *hi;
    spread = std::max({spread, std::abs(*lo - centre_m_[a]), std::abs(*hi - centre_m_[a])});
  }
  if (!(spread <= kMaxFloatSpreadM)) {
    for (int a = 0; a < 3; ++a) centre_m_[a] = 0;  // exact copies: x - 0 == x
    for (int a = 0; a < 3; ++a) fill_padded(*w[a], 0.0, d_[a]);
    return;
  }
  // S_p: |fl64(p_i - c_i)| <= spread rounded up once more (the subtraction's own rounding)
  float_err_m_ = spread * (1 + 4 * kU64);
  for (int a = 0; a < 3; ++a) fill_padded(*w[a], centre_m_[a], f_[a]);
}

namespace {
// One chunk of at most kChunk queries; T: float (the float pass) or double. Writes best[].
template <typename T>
void search_chunk(const T* const* c, size_t m, const BaseSet& set, const double* centre,
                  double float_err, const double* q, size_t nc, const QueryOptions& opt,
                  KBest* best, std::vector<T>& bm, bool* finite) {
  constexpr bool kFloat = std::is_same_v<T, float>;
  const double* bx = set.wx().data();
  const double* by = set.wy().data();
  const double* bz = set.wz().data();
  const int32_t* base_of = set.base_of().data();
  const int32_t* cell_of = set.cell_of().data();
  const size_t blocks = (m + kBlock - 1) / kBlock;
  const size_t np = (nc + kTile - 1) / kTile * kTile;  // padded to whole tiles
  const double limit = cutoff_m2(opt);
  T g[3 * kChunk];
  double err[kChunk];
  for (size_t t = 0; t < np; ++t) {
    const double* p = q + 3 * t;
    finite[t] = t < nc && finite3(p);
    err[t] = 0;
    for (int a = 0; a < 3; ++a) g[3 * t + a] = 0;
    if (t < nc) best[t].init(opt.k, limit);  // a non-finite query: found nothing
    if (!finite[t]) continue;
    const double d[3] = {p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]};
    if (kFloat) {
      const double s_q =
          std::max({std::abs(d[0]), std::abs(d[1]), std::abs(d[2])}) * (1 + 4 * kU64);
      err[t] = (kU32 + 2 * kU64) * (float_err + s_q) * (1 + 1e-9) + 1e-44;
    }
    // beyond the float range: inf, and T(w) is inf too (the query is answered, slowly)
    for (int a = 0; a < 3; ++a) g[3 * t + a] = static_cast<T>(d[a]);
  }
  // phase A: bm[block * kChunk + t], each query's least distance to each block
  bm.resize(blocks * kChunk);
  for (size_t b = 0; b < blocks; ++b)
    for (size_t t0 = 0; t0 < np; t0 += kTile)
      block_mins(c[0], c[1], c[2], b * kBlock, g + 3 * t0, &bm[b * kChunk + t0]);
  // phase B: per query, blocks by increasing least distance while that is within T(w)
  for (size_t t = 0; t < nc; ++t) {
    if (!finite[t]) continue;
    KBest& kb = best[t];
    double w = kb.worst();
    T th = kFloat ? static_cast<T>(float_threshold(w, err[t])) : static_cast<T>(w);
    for (;;) {
      size_t pick = blocks;
      T least = std::numeric_limits<T>::infinity();
      for (size_t b = 0; b < blocks; ++b) {  // NaN marks a block already scanned
        const T v = bm[b * kChunk + t];
        if (v < least || (pick == blocks && v == least)) least = v, pick = b;
      }
      if (pick == blocks || !(least <= th)) break;
      bm[pick * kChunk + t] = std::numeric_limits<T>::quiet_NaN();
      const size_t j1 = std::min(m, (pick + 1) * kBlock);
      for (size_t j = pick * kBlock; j < j1; ++j) {
        if (kFloat &&
            !(sq_dist(g[3 * t], g[3 * t + 1], g[3 * t + 2], c[0][j], c[1][j], c[2][j]) <= th))
          continue;
        const double dd = sq_dist_m2(q[3 * t], q[3 * t + 1], q[3 * t + 2], bx[j], by[j], bz[j]);
        if (dd <= w) {  // <= keeps equal distances for the (base, index) tie rule
          kb.offer(dd, base_of[j], cell_of[j]);
          const double nw = kb.worst();
          if (nw != w)
            th = kFloat ? static_cast<T>(float_threshold(nw, err[t])) : static_cast<T>(nw);
          w = nw;
        }
      }
    }
  }
}
}  // namespace

void BruteForce::query(const double* q, size_t n, const QueryOptions& opt, QueryResult& out) const {
  check_options(opt);
  out.reset(n, opt.k);
  const size_t m = set_.points();
  if (m == 0) return;
  parallel_for(n, opt.threads, [&](size_t begin, size_t end) {
    std::vector<KBest> best(kChunk);
    std::vector<float> bm_f;
    std::vector<double> bm_d;
    bool finite[kChunk];
    const float* cf[3] = {f_[0].data(), f_[1].data(), f_[2].data()};
    const double* cd[3] = {d_[0].data(), d_[1].data(), d_[2].data()};
    for (size_t c0 = begin; c0 < end; c0 += kChunk) {
      const size_t nc = std::min(kChunk, end - c0);
      if (!f_[0].empty())
        search_chunk<float>(cf, m, set_, centre_m_, float_err_m_, q + 3 * c0, nc, opt, best.data(),
                            bm_f, finite);
      else
        search_chunk<double>(cd, m, set_, centre_m_, 0.0, q + 3 * c0, nc, opt, best.data(), bm_d,
                             finite);
      for (size_t t = 0; t < nc; ++t) {
        best[t].store(out, c0 + t);
        out.computations[c0 + t] = finite[t] ? static_cast<int64_t>(m) : 0;
      }
    }
  });
}

double brute_force_peak_pairs_per_s() {
  // phase A's kernel, as query() runs it, on one block that stays in L1, with new query
  // coordinates every pass (nothing can be hoisted); the faster of float32 and float64
  auto rate = [](auto zero) {
    using T = decltype(zero);
    std::vector<T> x(kBlock), y(kBlock), z(kBlock);
    for (size_t j = 0; j < kBlock; ++j) {
      x[j] = static_cast<T>(0.001 * j);
      y[j] = static_cast<T>(1.0 - 0.002 * j);
      z[j] = static_cast<T>(0.5);
    }
    T g[12] = {0, 0.2f, 0.3f, 1, 2, 3, 2, 0, 2, 3, 5, 5}, out[4];
    constexpr int kPasses = 16000;
    T sink = 0;
    const auto t0 = std::chrono::steady_clock::now();
    for (int it = 0; it < kPasses; ++it) {
      for (int t = 0; t < 4; ++t)
        g[3 * t] = static_cast<T>(t + 1e-6 * (it & 255));  // every query moves
      block_mins(x.data(), y.data(), z.data(), 0, g, out);
      sink += out[0] + out[1] + out[2] + out[3];
    }
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    [[maybe_unused]] static volatile double observed;  // used: the loop cannot be dropped
    observed = static_cast<double>(sink);
    return static_cast<double>(kTile) * kBlock * kPasses / s;
  };
  return std::max(rate(0.0), rate(0.0f));
}

}  // namespace lidarnn::nn
