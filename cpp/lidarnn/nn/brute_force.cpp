#include "lidarnn/nn/brute_force.hpp"

#include <cmath>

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
constexpr size_t kBlock = 512;  // base points per block: 3 x 4 KiB of coordinates
constexpr size_t kTile = 4;     // queries sharing one block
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
    alignas(64) double d[kTile][kBlock];
    KBest best[kTile];
    for (size_t t0 = begin; t0 < end; t0 += kTile) {
      const size_t nt = std::min(kTile, end - t0);
      double qx[kTile], qy[kTile], qz[kTile];
      bool finite[kTile];
      for (size_t t = 0; t < nt; ++t) {
        const double* p = q + 3 * (t0 + t);
        qx[t] = p[0];
        qy[t] = p[1];
        qz[t] = p[2];
        finite[t] = std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]);
        best[t].init(opt.k, limit);
      }
      for (size_t j0 = 0; j0 < m; j0 += kBlock) {
        const size_t nb = std::min(kBlock, m - j0);
        for (size_t t = 0; t < nt; ++t) {
          if (!finite[t]) continue;
          double* dt = d[t];
          const double x = qx[t], y = qy[t], z = qz[t];
          double w = best[t].worst();
          int64_t hits = 0;
          for (size_t j = 0; j < nb; ++j) {  // vectorised: no branch; hits counts candidates
            dt[j] = sq_dist_m2(x, y, z, bx[j0 + j], by[j0 + j], bz[j0 + j]);
            hits += dt[j] <= w;
          }
          if (hits == 0) continue;  // the common case once a good neighbour is known
          for (size_t j = 0; j < nb; ++j)
            if (dt[j] <= w) {  // <= keeps equal distances for the (base, index) tie rule
              best[t].offer(dt[j], base_of[j0 + j], cell_of[j0 + j]);
              w = best[t].worst();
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

}  // namespace lidarnn::nn
