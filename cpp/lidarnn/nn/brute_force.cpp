#include "lidarnn/nn/brute_force.hpp"

#include <chrono>
#include <cmath>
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

namespace {
constexpr size_t kBlock = 1024;  // base points per block: 3 x 8 KiB of coordinates, in L1
constexpr size_t kTile = 4;      // queries sharing one pass over a block (unrolled below)
}  // namespace

void BruteForce::query(const double* q, size_t n, const QueryOptions& opt, QueryResult& out) const {
  check_options(opt);
  out.reset(n, opt.k);
  const size_t m = set_.points();
  const double* bx = set_.wx().data();
  const double* by = set_.wy().data();
  const double* bz = set_.wz().data();
  const int32_t* base_of = set_.base_of().data();
  const int32_t* cell_of = set_.cell_of().data();
  const double limit = opt.max_distance_m * opt.max_distance_m;
  parallel_for(n, opt.threads, [&](size_t begin, size_t end) {
    KBest best[kTile];
    for (size_t t0 = begin; t0 < end; t0 += kTile) {
      const size_t nt = std::min(kTile, end - t0);
      // padded tile: missing or non-finite queries get a radius of -1 and so never hit
      double qx[kTile] = {}, qy[kTile] = {}, qz[kTile] = {};
      bool finite[kTile] = {};
      for (size_t t = 0; t < nt; ++t) {
        const double* p = q + 3 * (t0 + t);
        qx[t] = p[0];
        qy[t] = p[1];
        qz[t] = p[2];
        finite[t] = finite3(p);
        best[t].init(opt.k, limit);
      }
      for (size_t j0 = 0; j0 < m; j0 += kBlock) {
        const size_t nb = std::min(kBlock, m - j0);
        double w[kTile];
        for (size_t t = 0; t < kTile; ++t) w[t] = t < nt && finite[t] ? best[t].worst() : -1.0;
        // pass 1, vectorised: count candidates within each query's current radius; the base
        // coordinates are loaded once for the whole tile
        int64_t h0 = 0, h1 = 0, h2 = 0, h3 = 0;
        for (size_t j = j0; j < j0 + nb; ++j) {
          const double x = bx[j], y = by[j], z = bz[j];
          h0 += sq_dist_m2(qx[0], qy[0], qz[0], x, y, z) <= w[0];
          h1 += sq_dist_m2(qx[1], qy[1], qz[1], x, y, z) <= w[1];
          h2 += sq_dist_m2(qx[2], qy[2], qz[2], x, y, z) <= w[2];
          h3 += sq_dist_m2(qx[3], qy[3], qz[3], x, y, z) <= w[3];
        }
        const int64_t hits[kTile] = {h0, h1, h2, h3};
        // pass 2, rare once a good neighbour is known: offer the block's candidates in order
        for (size_t t = 0; t < nt; ++t) {
          if (hits[t] == 0) continue;
          double wt = w[t];
          for (size_t j = j0; j < j0 + nb; ++j) {
            const double dd = sq_dist_m2(qx[t], qy[t], qz[t], bx[j], by[j], bz[j]);
            if (dd <= wt) {  // <= keeps equal distances for the (base, index) tie rule
              best[t].offer(dd, base_of[j], cell_of[j]);
              wt = best[t].worst();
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
