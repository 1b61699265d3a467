// The bound, and why skipping is safe.
//
// Notation: for one base, p is a base point and q the query, both in that base's sensor frame
// (p from the frame's own float32 xyz, q = T_base_world * q_world); |.| is the Euclidean norm;
// az(v) = atan2(-v_y, v_x) in [0, 360 deg) (clockwise, as the frame contract),
// el(v) = atan2(v_z, |v_xy|). r = sqrt(KBest::worst()) is the current pruning radius. A point
// enters the KBest only if its distance is <= r, so points may be skipped once a lower bound L
// on their distance to q satisfies L > r (strictly: an equal distance could still win a tie).
//
// 1. Azimuth. p lies in the closed vertical half-plane H = {v : az(v) = az(p)} (the z axis
//    included, so a point on it may carry any azimuth). The distance from q to H is
//    |q_xy| sin(d) with d = min(circular |az(q) - az(p)|, 90 deg), so |p - q| >= |q_xy| sin(d).
// 2. Elevation. The polar angles of p and q differ by |el(p) - el(q)|, and the angle psi
//    between p and q is at least that (triangle inequality on the sphere). The distance from
//    q to the ray through p is |q| sin(psi) for psi <= 90 deg and |q| beyond, nondecreasing in
//    psi, hence |p - q| >= |q| sin(min(|el(p) - el(q)|, 90 deg)).
// 3. Range. ||p| - |q|| <= |p - q| (triangle inequality).
// For a block (or ring) the differences are taken to its interval [min, max] of its points'
// angles / ranges, computed at build from the points' real coordinates (so horizontal channel
// offsets and the lens offset are included) and rounded outwards to float. With R < |q_xy|,
// |q_xy| sin(d) > R <=> d > asin(R / |q_xy|); we test d against the larger
// tan(asin(R / |q_xy|)) = R / sqrt(|q_xy|^2 - R^2) (tan t >= t on [0, 90 deg)), so a block is
// skipped only if its gap exceeds an upper bound of that asin; for R >= |q_xy| the azimuth skips
// nothing. The same for the elevation with |q|.
//
// The scan. A ring's blocks hold its points in scan order, starting at the smallest azimuth.
// az_lo[u] (the least azimuth in blocks u, u+1, ...) and az_hi[u] (the largest in blocks
// ..., u-1, u) are nondecreasing in u, whatever the points' order. With bs the first block
// whose az_hi >= az(q) (m, the block count, if none), every point of a block < bs lies behind q
// (az < az(q)). The clockwise scan visits u = bs, bs+1, ..., u >= m meaning block u - m one lap
// on (azimuths + 360 deg), and stops at the first u whose az_lo (+ 360 deg past the lap)
// exceeds az(q) + threshold: every point it leaves is more than the threshold clockwise of q.
// The counter-clockwise scan visits bs-1, bs-2, ... (u < 0: block u + m, a lap back) and stops
// at the first az_hi (- 360 deg past the lap) below az(q) - threshold: every point it leaves is
// more than the threshold counter-clockwise of q. A scan that stops before its lap also covers
// the blocks it never reached: the clockwise stop gives az(q) + threshold < az_lo <= 360 deg,
// so a point behind q is 360 deg - az(q) + az(p) > threshold clockwise away; the
// counter-clockwise stop gives az(q) - threshold > az_hi >= 0, so a point ahead is
// az(q) + 360 deg - az(p) > threshold counter-clockwise away. Hence a point left by both scans
// differs from q by more than the threshold both ways round. The two scans (interleaved) visit
// each block at most once (all of them at most). A group of kGroup blocks whose range or
// elevation interval fails is skipped whole; that only leaves out points the bounds exclude.
// The rings are walked the same way by index, up from the first one while el_lo (the least
// elevation of this and every higher ring) <= el(q) + threshold, down while el_hi (the largest
// of this and every lower ring) >= el(q) - threshold; a ring past either stop has every point
// beyond the elevation threshold.
//
// Floating point. A candidate's distance is sq_dist_m2 on the world coordinates, exactly as the
// oracle computes it; only the skipping uses the sensor frame. The angles come from
// approx_atan2_rad, whose error E = kApproxAtan2ErrorRad (checked by the tests against
// std::atan2) can make a computed angular gap 2E smaller than the real one: every angle
// threshold gets + 2E + 1e-9 rad. The world distance differs from the sensor-frame one by the
// rounding of T_world_base * p and T_base_world * q_world (~1e-15 of the coordinates'
// magnitude), the computed squared distance from the exact one by a few ulps: every bound is
// compared with R = r (1 + 1e-9) + 1e-9 (1 + |q_world| + |q| + max |p| + |t_world_base|)
// instead of r. The floats of the block bounds are rounded outwards (nextafter).
#include "lidarnn/nn/exact_search.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "lidarnn/nn/brute_force.hpp"

namespace lidarnn::nn {

namespace {

constexpr double kTwoPi = 6.283185307179586476925286766559;
constexpr double kHalfPi = 1.5707963267948966192313216916398;
constexpr double kPi = 3.1415926535897932384626433832795;
constexpr double kRelSlack = 1e-9;
constexpr double kAngSlackRad = 2 * kApproxAtan2ErrorRad + 1e-9;

float round_down(double v) {
  float f = static_cast<float>(v);
  if (static_cast<double>(f) > v) f = std::nextafter(f, -std::numeric_limits<float>::infinity());
  return f;
}
float round_up(double v) {
  float f = static_cast<float>(v);
  if (static_cast<double>(f) < v) f = std::nextafter(f, std::numeric_limits<float>::infinity());
  return f;
}

inline double atan2_poly(double y, double x) {  // see approx_atan2_rad
  const double ax = std::abs(x), ay = std::abs(y);
  const double hi = std::max(ax, ay), lo = std::min(ax, ay);
  const double t = hi > 0 ? lo / hi : 0.0, t2 = t * t;
  // atan(t) / t on [0, 1], |error| <= 2e-8 (A&S 4.4.49)
  double a = t * (1 + t2 * (-0.3333314528 + t2 * (0.1999355085 + t2 * (-0.1420889944 +
             t2 * (0.1065626393 + t2 * (-0.0752896400 + t2 * (0.0429096138 +
             t2 * (-0.0161657367 + t2 * 0.0028662257))))))));
  if (ay > ax) a = kHalfPi - a;
  if (x < 0) a = kPi - a;
  return y < 0 ? -a : a;
}

// az in [0, 2 pi), clockwise seen from above
double azimuth_rad(double x, double y) {
  double a = atan2_poly(-y, x);
  if (a < 0) a += kTwoPi;
  return a < kTwoPi ? a : 0.0;
}

// Upper bound of asin(R / len) plus slack; infinite when the angle skips nothing.
double angle_threshold_rad(double R, double len) {
  if (!(R < len)) return kInf;
  return R / std::sqrt((len - R) * (len + R)) + kAngSlackRad;
}

}  // namespace

double approx_atan2_rad(double y, double x) { return atan2_poly(y, x); }

ExactSearch::ExactSearch(const BaseSet& set) {
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<double> az, el, range;
  for (const Base& b : set.bases()) {
    SearchBase s;
    const Eigen::Matrix3d R = b.T_base_world.linear();
    const Eigen::Vector3d t = b.T_base_world.translation();
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) s.R_bw[3 * i + j] = R(i, j);
      s.t_bw[i] = t[i];
      s.origin_w[i] = b.T_world_base.translation()[i];
    }
    const size_t np = b.cell.size();
    az.resize(np);
    el.resize(np);
    range.resize(np);
    double r_max = 0;
    for (size_t j = 0; j < np; ++j) {
      const float* p = &b.xyz_m[3 * static_cast<size_t>(b.cell[j])];
      const double x = p[0], y = p[1], z = p[2], rxy = std::sqrt(x * x + y * y);
      az[j] = azimuth_rad(x, y);
      el[j] = atan2_poly(z, rxy);
      range[j] = std::sqrt(x * x + y * y + z * z);
      r_max = std::max(r_max, range[j]);
    }
    s.slack_scale_m = r_max + b.T_world_base.translation().norm();
    s.r_min_m = kInf;
    s.r_max_m = 0;
    s.start.assign(static_cast<size_t>(b.rings) * kBuckets, 0);
    size_t j0 = 0;  // valid points are in cell order, so a ring's are contiguous
    for (int ring = 0; ring < b.rings; ++ring) {
      size_t j1 = j0;
      while (j1 < np && b.cell[j1] / b.columns == ring) ++j1;
      const size_t cnt = j1 - j0;
      const size_t first = cnt ? static_cast<size_t>(std::min_element(az.begin() + j0, az.begin() + j1) - az.begin()) - j0 : 0;
      constexpr float kFInf = std::numeric_limits<float>::infinity();
      Ring rg{kFInf, -kFInf, kFInf, 0.0f, 0.0f, 0.0f, static_cast<int32_t>(blocks_.size()), 0,
              static_cast<int32_t>(groups_.size())};
      for (size_t f = 0; f < cnt; f += kBlock) {
        const size_t e = std::min(cnt, f + kBlock);
        double a0 = kInf, a1 = -kInf, e0 = kInf, e1 = -kInf, r0 = kInf, r1 = 0;
        for (size_t i = f; i < f + kBlock; ++i) {
          const bool real = i < e;
          const size_t j = j0 + (first + i) % (cnt ? cnt : 1);
          px_.push_back(real ? b.wx[j] : NAN);  // NaN padding: its distance never passes <=
          py_.push_back(real ? b.wy[j] : NAN);
          pz_.push_back(real ? b.wz[j] : NAN);
          cell_.push_back(real ? b.cell[j] : -1);
          if (!real) continue;
          a0 = std::min(a0, az[j]);
          a1 = std::max(a1, az[j]);
          e0 = std::min(e0, el[j]);
          e1 = std::max(e1, el[j]);
          r0 = std::min(r0, range[j]);
          r1 = std::max(r1, range[j]);
        }
        const Block blk{round_down(a0), round_up(a1), round_down(e0), round_up(e1),
                        round_down(r0), round_up(r1), static_cast<int32_t>(e - f)};
        rg.el_min_rad = std::min(rg.el_min_rad, blk.el_min_rad);
        rg.el_max_rad = std::max(rg.el_max_rad, blk.el_max_rad);
        rg.r_min_m = std::min(rg.r_min_m, blk.r_min_m);
        rg.r_max_m = std::max(rg.r_max_m, blk.r_max_m);
        blocks_.push_back(blk);
        ++rg.blocks;
      }
      Block* blk = blocks_.data() + rg.first_block;
      for (int u = rg.blocks - 2; u >= 0; --u) blk[u].az_lo_rad = std::min(blk[u].az_lo_rad, blk[u + 1].az_lo_rad);
      for (int u = 1; u < rg.blocks; ++u) blk[u].az_hi_rad = std::max(blk[u].az_hi_rad, blk[u - 1].az_hi_rad);
      for (int g = 0; g < rg.blocks; g += kGroup) {
        Group gr{kFInf, -kFInf, kFInf, 0.0f};
        for (int u = g; u < std::min(rg.blocks, g + kGroup); ++u) {
          gr.el_min_rad = std::min(gr.el_min_rad, blk[u].el_min_rad);
          gr.el_max_rad = std::max(gr.el_max_rad, blk[u].el_max_rad);
          gr.r_min_m = std::min(gr.r_min_m, blk[u].r_min_m);
          gr.r_max_m = std::max(gr.r_max_m, blk[u].r_max_m);
        }
        groups_.push_back(gr);
      }
      if (rg.blocks > 0) {
        s.r_min_m = std::min<double>(s.r_min_m, rg.r_min_m);
        s.r_max_m = std::max<double>(s.r_max_m, rg.r_max_m);
      }
      // start table: a hint only, the query walks to the exact start block from it
      int32_t* st = s.start.data() + static_cast<size_t>(ring) * kBuckets;
      int u = 0;
      for (int k = 0; k < kBuckets; ++k) {
        const double a = kTwoPi * k / kBuckets;
        while (u < rg.blocks && blk[u].az_hi_rad < a) ++u;
        st[k] = u;
      }
      s.rings.push_back(rg);
      j0 = j1;
    }
    std::vector<Ring>& rs = s.rings;
    for (size_t i = 0; i < rs.size(); ++i) {
      rs[i].el_lo_rad = rs[i].el_min_rad;
      rs[i].el_hi_rad = i > 0 ? std::max(rs[i].el_max_rad, rs[i - 1].el_hi_rad) : rs[i].el_max_rad;
    }
    for (size_t i = rs.size(); i-- > 1;) rs[i - 1].el_lo_rad = std::min(rs[i - 1].el_lo_rad, rs[i].el_lo_rad);
    bases_.push_back(std::move(s));
  }
  build_ms_ = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

void ExactSearch::query(const double* q, size_t n, const QueryOptions& opt, QueryResult& out) const {
  check_options(opt);
  out.reset(n, opt.k);
  const double limit = opt.max_distance_m * opt.max_distance_m;
  const size_t nb = bases_.size();
  const Block* blocks = blocks_.data();
  const Group* groups = groups_.data();
  const double *px = px_.data(), *py = py_.data(), *pz = pz_.data();
  const int32_t* cells = cell_.data();
  parallel_for(n, opt.threads, [&](size_t begin, size_t end) {
    std::vector<std::pair<double, int>> base_order(nb);
    KBest best;
    for (size_t qi = begin; qi < end; ++qi) {
      const double qx = q[3 * qi], qy = q[3 * qi + 1], qz = q[3 * qi + 2];
      if (!finite3(q + 3 * qi)) continue;
      best.init(opt.k, limit);
      int64_t computations = 0;
      const double q_norm_w = std::sqrt(qx * qx + qy * qy + qz * qz);
      // nearest base origin first: its points shrink the radius for the others
      for (size_t bi = 0; bi < nb; ++bi) {
        const double* o = bases_[bi].origin_w;
        base_order[bi] = {sq_dist_m2(qx, qy, qz, o[0], o[1], o[2]), static_cast<int>(bi)};
      }
      std::sort(base_order.begin(), base_order.end());
      for (const auto& [unused_d, bi] : base_order) {
        const SearchBase& s = bases_[bi];
        const double* M = s.R_bw;
        const double bx = M[0] * qx + M[1] * qy + M[2] * qz + s.t_bw[0];
        const double by = M[3] * qx + M[4] * qy + M[5] * qz + s.t_bw[1];
        const double bz = M[6] * qx + M[7] * qy + M[8] * qz + s.t_bw[2];
        const double rxy = std::sqrt(bx * bx + by * by);
        const double rq = std::sqrt(bx * bx + by * by + bz * bz);
        const double slack_m = kRelSlack * (1 + q_norm_w + rq + s.slack_scale_m);
        double w = -1, r_lo = 0, r_hi = 0, th_az = 0, th_el = 0;
        auto update = [&] {  // thresholds for the current k-th best
          w = best.worst();
          const double R = std::sqrt(w) * (1 + kRelSlack) + slack_m;
          r_lo = rq - R;
          r_hi = rq + R;
          th_az = angle_threshold_rad(R, rxy);
          th_el = angle_threshold_rad(R, rq);
        };
        update();
        if (s.r_min_m > r_hi || s.r_max_m < r_lo) continue;
        const double az = azimuth_rad(bx, by);
        const double el = atan2_poly(bz, rxy);
        const Ring* rings = s.rings.data();
        const int nr = static_cast<int>(s.rings.size());
        // first ring: the first whose el_hi >= el, or the one below it if nearer
        int ri = static_cast<int>(std::lower_bound(rings, rings + nr, el, [](const Ring& r, double e) {
                                    return r.el_hi_rad < e;
                                  }) - rings);
        if (ri == nr || (ri > 0 && el - rings[ri - 1].el_max_rad < rings[ri].el_min_rad - el)) --ri;
        // then outwards, alternating up and down; a side closes for good once its envelope
        // (el_lo above, el_hi below) is beyond the threshold, which only shrinks
        int up = ri + 1, down = ri - 1;
        bool go_up = true;
        while (ri >= 0) {
          const Ring& rg = rings[ri];
          const double el_gap = std::max(rg.el_min_rad - el, el - rg.el_max_rad);
          if (rg.blocks > 0 && el_gap <= th_el && rg.r_min_m <= r_hi && rg.r_max_m >= r_lo) {
            const Block* blk = blocks + rg.first_block;
            const int m = rg.blocks;
            // exact start block bs: first with az_hi >= az (m if none), from the bucket hint
            const int bucket = std::min(kBuckets - 1, static_cast<int>(az * (kBuckets / kTwoPi)));
            int bs = s.start[static_cast<size_t>(ri) * kBuckets + bucket];
            while (bs > 0 && blk[bs - 1].az_hi_rad >= az) --bs;
            while (bs < m && blk[bs].az_hi_rad < az) ++bs;
            // clockwise from bs and counter-clockwise from bs - 1, interleaved so the radius
            // shrinks early whichever side the neighbour is (see the proof above)
            int ucw = bs, uccw = bs - 1;
            bool cw = true, ccw = true, turn_cw = true;
            for (int visited = 0; visited < m && (cw || ccw);) {
              const bool fwd = cw && (turn_cw || !ccw);
              turn_cw = !turn_cw;
              int v;
              bool beyond;
              if (fwd) {
                v = ucw < m ? ucw : ucw - m;
                beyond = blk[v].az_lo_rad + (ucw < m ? 0.0 : kTwoPi) - az > th_az;
              } else {
                v = uccw >= 0 ? uccw : uccw + m;
                beyond = az - blk[v].az_hi_rad + (uccw >= 0 ? 0.0 : kTwoPi) > th_az;
              }
              if (beyond) {
                (fwd ? cw : ccw) = false;
                continue;
              }
              const int g = v / kGroup;
              const Group& gr = groups[rg.first_group + g];
              if (gr.r_min_m > r_hi || gr.r_max_m < r_lo ||
                  std::max(gr.el_min_rad - el, el - gr.el_max_rad) > th_el) {
                // none of the group can qualify: skip its blocks left in this direction
                const int skip = std::min(m - visited, fwd ? std::min(m, kGroup * (g + 1)) - v
                                                           : v - kGroup * g + 1);
                visited += skip;
                (fwd ? ucw : uccw) += fwd ? skip : -skip;
                continue;
              }
              ++visited;
              (fwd ? ucw : uccw) += fwd ? 1 : -1;
              const Block& b = blk[v];
              if (b.r_min_m > r_hi || b.r_max_m < r_lo ||
                  std::max(b.el_min_rad - el, el - b.el_max_rad) > th_el)
                continue;
              const size_t p0 = static_cast<size_t>(rg.first_block + v) * kBlock;
              double d[kBlock];
              for (int j = 0; j < kBlock; ++j)  // vectorised; NaN padding never passes <=
                d[j] = sq_dist_m2(qx, qy, qz, px[p0 + j], py[p0 + j], pz[p0 + j]);
              computations += b.count;
              bool offered = false;
              for (int j = 0; j < kBlock; ++j)
                if (d[j] <= w) {
                  best.offer(d[j], bi, cells[p0 + j]);
                  offered = true;
                }
              if (offered && best.worst() != w) update();
            }
          }
          if (up < nr && rings[up].el_lo_rad - el > th_el) up = nr;
          if (down >= 0 && el - rings[down].el_hi_rad > th_el) down = -1;
          if (up < nr && (go_up || down < 0)) {
            ri = up++;
            go_up = false;
          } else if (down >= 0) {
            ri = down--;
            go_up = true;
          } else {
            ri = -1;
          }
        }
      }
      best.store(out, qi);
      out.computations[qi] = computations;
    }
  });
}

}  // namespace lidarnn::nn
