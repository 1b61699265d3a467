#include "lidarnn/nn/brute_force.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <vector>

#include "lidarnn/error.hpp"

namespace lidarnn::nn {

void check_options(const QueryOptions& opt) {
  if (opt.k < 1 || opt.k > 64) throw Error("k must be in 1..64, got " + std::to_string(opt.k));
  if (!(opt.max_distance_m > 0)) throw Error("max_distance must be > 0");
  if (opt.threads < 1) throw Error("threads must be >= 1");
  if (opt.lookahead < 0) throw Error("lookahead must be >= 0");
  if (!(opt.nnt_m >= 0)) throw Error("nnt must be >= 0");
}

// The float32 pass, and why it misses no candidate.
//
// c is a centre of the points (double). A base point p is stored as f_i = fl32(fl64(p_i - c_i)),
// a query q as g_i = fl32(fl64(q_i - c_i)). With u32 = 2^-24, u64 = 2^-53 (round to nearest),
// |f_i - (p_i - c_i)| <= (u32 + 2 u64) S_p + 2^-149 with S_p >= |p_i - c_i| for every point, and
// the same for g with S_q = max_i |q_i - c_i|; so the float difference vector is within
// sqrt(3) e of q - p, e = (u32 + 2 u64)(S_p + S_q) + 2^-148, and its exact length
// D_f <= D + sqrt(3) e, D = |q - p|. The float32 squared distance (3 differences, 3 squares, 2 sums,
// each rounded: relative error u32, plus 2^-149 absolute per operation near underflow) is
// d32 <= D_f^2 (1 + 6 u32) + 1e-44. A point can enter the KBest only if its float64 distance
// d64 <= w; d64 >= D^2 (1 - u64)^5, so D <= sqrt(w) (1 + 3 u64). Hence every such point has
// d32 <= T(w) = (sqrt(w) (1 + 1e-12) + 2 e)^2 (1 + 1e-6) + 1e-30, even after T is rounded to
// float (another u32): the float pass flags every point the float64 pass would offer, and
// each flagged point is then offered with its float64 distance, exactly as before. The float
// pass runs only while S_p <= kMaxFloatSpreadM (beyond, e and so T grow: the float64 pass runs
// alone). Built without fast-math and with -ffp-contract=off (no fused operations).
namespace {
constexpr size_t kBlock = 1024;  // base points per block: 3 x 8 KiB of coordinates, in L1
constexpr size_t kTile = 4;      // queries sharing one pass over a block (unrolled below)
constexpr double kU32 = 5.9604644775390625e-8;   // 2^-24
constexpr double kU64 = 1.1102230246251565e-16;  // 2^-53
constexpr double kMaxFloatSpreadM = 1e7;

inline float sq_dist_f(float qx, float qy, float qz, float bx, float by, float bz) {
  const float dx = qx - bx, dy = qy - by, dz = qz - bz;
  return dx * dx + dy * dy + dz * dz;
}

// T(w) of the proof above, as a float: every point with float64 distance <= w has its float32
// distance <= T(w); -1 (nothing passes) for a padding query (w < 0)
float float_threshold(double w, double e) {
  if (!(w >= 0)) return -1.0f;
  const double r = std::sqrt(w) * (1 + 1e-12) + 2 * e;
  const double t = r * r * (1 + 1e-6) + 1e-30;
  return t < static_cast<double>(std::numeric_limits<float>::max()) ? static_cast<float>(t)
                                                                     : std::numeric_limits<float>::infinity();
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
  if (!(spread <= kMaxFloatSpreadM)) return;
  // S_p: |fl64(p_i - c_i)| <= spread rounded up once more (the subtraction's own rounding)
  float_err_m_ = spread * (1 + 4 * kU64);
  std::vector<float>* f[3] = {&fx_, &fy_, &fz_};
  for (int a = 0; a < 3; ++a) {
    f[a]->resize(m);
    for (size_t j = 0; j < m; ++j) (*f[a])[j] = static_cast<float>((*w[a])[j] - centre_m_[a]);
  }
}

void BruteForce::query(const double* q, size_t n, const QueryOptions& opt, QueryResult& out) const {
  check_options(opt);
  out.reset(n, opt.k);
  const size_t m = set_.points();
  const double* bx = set_.wx().data();
  const double* by = set_.wy().data();
  const double* bz = set_.wz().data();
  const int32_t* base_of = set_.base_of().data();
  const int32_t* cell_of = set_.cell_of().data();
  const float* fx = fx_.data();
  const float* fy = fy_.data();
  const float* fz = fz_.data();
  const bool float_pass = !fx_.empty();
  const double limit = opt.max_distance_m * opt.max_distance_m;
  parallel_for(n, opt.threads, [&](size_t begin, size_t end) {
    KBest best[kTile];
    for (size_t t0 = begin; t0 < end; t0 += kTile) {
      const size_t nt = std::min(kTile, end - t0);
      // padded tile: missing or non-finite queries get a radius of -1 and so never hit
      double qx[kTile] = {}, qy[kTile] = {}, qz[kTile] = {}, err[kTile] = {};
      float gx[kTile] = {}, gy[kTile] = {}, gz[kTile] = {};
      bool finite[kTile] = {};
      for (size_t t = 0; t < nt; ++t) {
        const double* p = q + 3 * (t0 + t);
        qx[t] = p[0];
        qy[t] = p[1];
        qz[t] = p[2];
        finite[t] = finite3(p);
        best[t].init(opt.k, limit);
        if (float_pass && finite[t]) {
          const double d[3] = {qx[t] - centre_m_[0], qy[t] - centre_m_[1], qz[t] - centre_m_[2]};
          const double s_q = std::max({std::abs(d[0]), std::abs(d[1]), std::abs(d[2])}) * (1 + 4 * kU64);
          err[t] = (kU32 + 2 * kU64) * (float_err_m_ + s_q) * (1 + 1e-9) + 1e-44;
          gx[t] = static_cast<float>(d[0]);  // beyond the float range: inf, and T(w) is inf too
          gy[t] = static_cast<float>(d[1]);
          gz[t] = static_cast<float>(d[2]);
        }
      }
      for (size_t j0 = 0; j0 < m; j0 += kBlock) {
        const size_t nb = std::min(kBlock, m - j0);
        double w[kTile];
        for (size_t t = 0; t < kTile; ++t) w[t] = t < nt && finite[t] ? best[t].worst() : -1.0;
        // pass 1, vectorised: count candidates within each query's current radius; the base
        // coordinates are loaded once for the whole tile
        int64_t h0 = 0, h1 = 0, h2 = 0, h3 = 0;
        float th[kTile] = {-1.0f, -1.0f, -1.0f, -1.0f};
        if (float_pass) {
          for (size_t t = 0; t < kTile; ++t) th[t] = float_threshold(w[t], err[t]);
          for (size_t j = j0; j < j0 + nb; ++j) {  // float32: twice the lanes of float64
            const float x = fx[j], y = fy[j], z = fz[j];
            h0 += sq_dist_f(gx[0], gy[0], gz[0], x, y, z) <= th[0];
            h1 += sq_dist_f(gx[1], gy[1], gz[1], x, y, z) <= th[1];
            h2 += sq_dist_f(gx[2], gy[2], gz[2], x, y, z) <= th[2];
            h3 += sq_dist_f(gx[3], gy[3], gz[3], x, y, z) <= th[3];
          }
        } else {
          for (size_t j = j0; j < j0 + nb; ++j) {
            const double x = bx[j], y = by[j], z = bz[j];
            h0 += sq_dist_m2(qx[0], qy[0], qz[0], x, y, z) <= w[0];
            h1 += sq_dist_m2(qx[1], qy[1], qz[1], x, y, z) <= w[1];
            h2 += sq_dist_m2(qx[2], qy[2], qz[2], x, y, z) <= w[2];
            h3 += sq_dist_m2(qx[3], qy[3], qz[3], x, y, z) <= w[3];
          }
        }
        const int64_t hits[kTile] = {h0, h1, h2, h3};
        // pass 2, rare once a good neighbour is known: offer the block's candidates in order,
        // each with its float64 distance
        for (size_t t = 0; t < nt; ++t) {
          if (hits[t] == 0) continue;
          double wt = w[t];
          float tt = th[t];
          for (size_t j = j0; j < j0 + nb; ++j) {
            if (float_pass && !(sq_dist_f(gx[t], gy[t], gz[t], fx[j], fy[j], fz[j]) <= tt)) continue;
            const double dd = sq_dist_m2(qx[t], qy[t], qz[t], bx[j], by[j], bz[j]);
            if (dd <= wt) {  // <= keeps equal distances for the (base, index) tie rule
              best[t].offer(dd, base_of[j], cell_of[j]);
              const double nw = best[t].worst();
              if (float_pass && nw != wt) tt = float_threshold(nw, err[t]);
              wt = nw;
            }
          }
        }
      }
      for (size_t t = 0; t < nt; ++t) {
        best[t].store(out, t0 + t);
        out.computations[t0 + t] = finite[t] ? static_cast<int64_t>(m) : 0;
      }
    }
  });
}

double brute_force_peak_pairs_per_s() {
  std::vector<double> x(kBlock), y(kBlock), z(kBlock);
  for (size_t j = 0; j < kBlock; ++j) {
    x[j] = 0.001 * j;
    y[j] = 1.0 - 0.002 * j;
    z[j] = 0.5;
  }
  constexpr int kPasses = 4000;
  int64_t sink = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int it = 0; it < kPasses; ++it) {
    const double e = 1e-12 * it;  // new query coordinates every pass: nothing can be hoisted
    const double w = 0.25;
    int64_t h0 = 0, h1 = 0, h2 = 0, h3 = 0;
    for (size_t j = 0; j < kBlock; ++j) {
      h0 += sq_dist_m2(0.1 + e, 0.2, 0.3, x[j], y[j], z[j]) <= w;
      h1 += sq_dist_m2(1.0 + e, 2.0, 3.0, x[j], y[j], z[j]) <= w;
      h2 += sq_dist_m2(-1.0 + e, 0.0, 2.0, x[j], y[j], z[j]) <= w;
      h3 += sq_dist_m2(5.0 + e, 5.0, 5.0, x[j], y[j], z[j]) <= w;
    }
    sink += h0 + h1 + h2 + h3;
  }
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  [[maybe_unused]] static volatile int64_t observed;  // used: the loop cannot be dropped
  observed = sink;
  return 4.0 * kBlock * kPasses / s;
}

}  // namespace lidarnn::nn
