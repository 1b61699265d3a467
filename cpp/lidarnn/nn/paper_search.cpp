// The paper's search (HA-BFNN), as §II-B/C describe it. The choices the paper leaves open:
//
// * Storage order is the sensor's output order: firing after firing from 0 deg, the lasers of a
//   firing in ring order, so storage position s = column * rings + ring. The paper stores the
//   data "according to the laser data output format" and searches in that order; a base's
//   row-major cells (ring * columns + column) are only our range-image layout. Results still
//   name the row-major cell (index), as every engine does.
// * Start. A whole frame queried with its pose starts, in every base, at its own storage
//   position: both frames begin at 0 deg, which is why the paper needs no sorting. A bare world
//   point starts at the cell it projects to in each base: into the base's sensor frame with
//   T_base_world, column = floor(azimuth / (360 deg / columns)) with azimuth = atan2(-y, x)
//   clockwise from the split at 0 deg (the frame contract; exact whenever 360 deg is a multiple
//   of the column step, as for the RS-16's 0.2 / 0.4 deg), ring = the ring whose median
//   elevation (over the base's valid points, computed once here) is nearest, ties to the lower.
//   The walk begins at the first valid cell at or after the start position.
// * Walk. Forward in storage order, wrapping at the end of the frame, invalid cells skipped
//   (they are not in storage), every candidate costs one canonical float64 world-frame
//   sq_dist_m2. The bases are polled round robin, one candidate each per round (base 0, 1, ...,
//   n-1), as the FPGA feeds its base buffers in parallel; a base whose points are all visited
//   drops out of the rounds.
// * NNT and look-ahead. The first candidate of ANY base with sq_dist <= nnt^2 is the hit; its
//   round is completed (the array computes the whole round in the same cycle), then `lookahead`
//   more rounds follow: the look-ahead is counted in rounds over the bases, so every base gets
//   the paper's "following 50" candidates. The k best of every candidate visited are kept
//   (KBest: ties to the lowest (base, index)), so the NNT point itself need not be the result
//   and the true NN may be missed: the paper's misses are kept, not repaired.
// * No hit: the walk covers each base once entirely, the paper's worst case t = p n / (i k).
// * nnt = 0 means no early stop (always a full walk, the oracle's result): a hit at distance 0
//   would otherwise stop exact-duplicate queries after the look-ahead, which is not what a zero
//   threshold asks for.
// * max_distance is only a cut-off on the results; the NNT alone decides when the walk stops.
// * computations counts the distance computations of each query (0 for a non-finite query).
#include "lidarnn/nn/paper_search.hpp"

#include <algorithm>
#include <cmath>

#include "lidarnn/error.hpp"
#include "lidarnn/nn/brute_force.hpp"

namespace lidarnn::nn {

namespace {
constexpr double kPi = 3.14159265358979323846;

double elevation_rad(double x, double y, double z) { return std::atan2(z, std::hypot(x, y)); }
}  // namespace

PaperSearch::PaperSearch(const BaseSet& bases, const BuildOptions& build) : build_(build) {
  check_build_options(build_);
  walks_.reserve(bases.size());
  for (size_t bi = 0; bi < bases.size(); ++bi) {
    const Base& b = bases.base(bi);
    Walk w;
    w.rings = b.rings;
    w.columns = b.columns;
    w.T_base_world = b.T_base_world;
    const size_t cells = static_cast<size_t>(b.rings) * b.columns;
    // Base's points are in row-major cell order; index them by cell to read them in storage order
    std::vector<int32_t> point_of_cell(cells, -1);
    for (size_t j = 0; j < b.cell.size(); ++j) point_of_cell[b.cell[j]] = static_cast<int32_t>(j);
    for (int col = 0; col < b.columns; ++col)
      for (int ring = 0; ring < b.rings; ++ring) {
        const int32_t j = point_of_cell[static_cast<size_t>(ring) * b.columns + col];
        if (j < 0) continue;
        w.x.push_back(b.wx[j]);
        w.y.push_back(b.wy[j]);
        w.z.push_back(b.wz[j]);
        w.cell.push_back(b.cell[j]);
      }
    // first_at[s]: walk index of the first valid storage position >= s, wrapping to 0
    const size_t n_valid = w.x.size();
    w.first_at.resize(cells);
    size_t seen = 0;  // valid points at storage positions < s
    for (size_t s = 0; s < cells; ++s) {
      w.first_at[s] = static_cast<int32_t>(seen < n_valid ? seen : 0);
      if (point_of_cell[(s % b.rings) * b.columns + s / b.rings] >= 0) ++seen;
    }
    std::vector<std::vector<double>> elev(b.rings);
    for (size_t c = 0; c < cells; ++c) {
      if (!b.valid[c]) continue;
      const float* p = b.xyz_m.data() + 3 * c;
      elev[c / b.columns].push_back(elevation_rad(p[0], p[1], p[2]));
    }
    w.ring_elev_rad.assign(b.rings, std::nan(""));
    for (int r = 0; r < b.rings; ++r) {
      std::vector<double>& e = elev[r];
      if (e.empty()) continue;
      std::nth_element(e.begin(), e.begin() + e.size() / 2, e.end());
      w.ring_elev_rad[r] = e[e.size() / 2];
    }
    walks_.push_back(std::move(w));
  }
}

int64_t PaperSearch::worst_case_computations(const BaseSet& bases) {
  return static_cast<int64_t>(bases.points());
}

std::vector<double> PaperSearch::frame_to_world(const float* xyz, const uint8_t* valid,
                                                size_t cells, const Eigen::Isometry3d& T) {
  std::vector<double> q(3 * cells, std::nan(""));
  for (size_t c = 0; c < cells; ++c) {
    const float* p = xyz + 3 * c;
    if (!finite3(p) || (valid && !valid[c])) continue;
    const Eigen::Vector3d w = T * Eigen::Vector3d(p[0], p[1], p[2]);
    q[3 * c] = w.x();
    q[3 * c + 1] = w.y();
    q[3 * c + 2] = w.z();
  }
  return q;
}

int32_t PaperSearch::start_position(size_t b, const double* q) const {
  const Walk& w = walks_.at(b);
  const Eigen::Vector3d p = w.T_base_world * Eigen::Vector3d(q[0], q[1], q[2]);
  double az_deg = std::atan2(-p.y(), p.x()) * (180.0 / kPi);
  if (az_deg < 0) az_deg += 360.0;
  const int col =
      std::clamp(static_cast<int>(std::floor(az_deg * w.columns / 360.0)), 0, w.columns - 1);
  const double e = elevation_rad(p.x(), p.y(), p.z());
  int ring = 0;
  double best = kInf;
  for (int r = 0; r < w.rings; ++r) {
    const double d = std::abs(e - w.ring_elev_rad[r]);  // NaN (empty ring) never wins
    if (d < best) {
      best = d;
      ring = r;
    }
  }
  return col * w.rings + ring;
}

// Distances are computed a block of rounds at a time, per base over contiguous storage (so the
// loop vectorises), then the block is read in round-robin order. Only the candidates the paper's
// walk reaches are counted and offered; a block's distances past the look-ahead's end are
// discarded. The result cannot depend on the order of offers (KBest's total order), only on
// which candidates are reached, which depends only on the round of the first hit.
void PaperSearch::search(double qx, double qy, double qz, const int32_t* starts, KBest& best,
                         int64_t& computations, double* d_m2) const {
  const double nnt_m2 = build_.nnt_m > 0 ? build_.nnt_m * build_.nnt_m : -1.0;  // -1: never a hit
  size_t end_round = 0;  // a full walk unless a hit shortens it
  for (const Walk& w : walks_) end_round = std::max(end_round, w.x.size());
  bool hit = false;
  for (size_t t0 = 0; t0 < end_round; t0 += kBlockRounds) {
    size_t t1 = std::min(t0 + kBlockRounds, end_round);
    size_t first_hit = t1;  // round of the first hit in this block
    for (size_t b = 0; b < walks_.size(); ++b) {
      const Walk& w = walks_[b];
      const size_t n = w.x.size(), tb = std::min(t1, n);
      if (t0 >= tb) continue;               // this base is walked entirely
      double* d = d_m2 + b * kBlockRounds;  // d[t - t0]: round t
      size_t j = static_cast<size_t>(starts[b]) + t0;
      if (j >= n) j -= n;
      for (size_t t = t0; t < tb;) {  // at most two contiguous runs: before and after the wrap
        const size_t run = std::min(tb - t, n - j);
        const double* x = w.x.data() + j;
        const double* y = w.y.data() + j;
        const double* z = w.z.data() + j;
        double* dt = d + (t - t0);
        for (size_t u = 0; u < run; ++u) dt[u] = sq_dist_m2(qx, qy, qz, x[u], y[u], z[u]);
        t += run;
        j = 0;
      }
      if (!hit)
        for (size_t t = t0; t < std::min(tb, first_hit); ++t)
          if (d[t - t0] <= nnt_m2) {
            first_hit = t;
            break;
          }
    }
    if (first_hit < t1) {
      hit = true;
      end_round = std::min(end_round, first_hit + 1 + static_cast<size_t>(build_.lookahead));
      t1 = std::min(t1, end_round);
    }
    for (size_t b = 0; b < walks_.size(); ++b) {
      const Walk& w = walks_[b];
      const size_t n = w.x.size(), tb = std::min(t1, n);
      if (t0 >= tb) continue;
      const double* d = d_m2 + b * kBlockRounds;
      computations += static_cast<int64_t>(tb - t0);
      for (size_t t = t0; t < tb; ++t)
        if (d[t - t0] <= best.worst()) {
          size_t j = static_cast<size_t>(starts[b]) + t;
          if (j >= n) j -= n;
          best.offer(d[t - t0], static_cast<int32_t>(b), w.cell[j]);
        }
    }
  }
}

void PaperSearch::query(const double* q, size_t n, const QueryOptions& opt,
                        QueryResult& out) const {
  check_options(opt);
  out.reset(n, opt.k);
  const double limit = cutoff_m2(opt);
  parallel_for(n, opt.threads, [&](size_t begin, size_t end) {
    std::vector<int32_t> starts(walks_.size());
    std::vector<double> d_m2(walks_.size() * kBlockRounds);
    KBest best;
    for (size_t i = begin; i < end; ++i) {
      const double* p = q + 3 * i;
      if (!finite3(p)) continue;
      for (size_t b = 0; b < walks_.size(); ++b)
        starts[b] = walks_[b].first_at[start_position(b, p)];
      best.init(opt.k, limit);
      search(p[0], p[1], p[2], starts.data(), best, out.computations[i], d_m2.data());
      best.store(out, i);
    }
  });
}

void PaperSearch::query_frame(const float* xyz, const uint8_t* valid, int rings, int columns,
                              const Eigen::Isometry3d& T_world_query, const QueryOptions& opt,
                              QueryResult& out) const {
  check_options(opt);
  if (rings <= 0 || columns <= 0 || !xyz) throw Error("query frame: empty or unshaped");
  if (!T_world_query.matrix().allFinite()) throw Error("query frame: pose is not finite");
  for (size_t b = 0; b < walks_.size(); ++b)
    if (walks_[b].rings != rings || walks_[b].columns != columns)
      throw Error("query frame is " + std::to_string(rings) + " x " + std::to_string(columns) +
                  ", base " + std::to_string(b) + " is " + std::to_string(walks_[b].rings) + " x " +
                  std::to_string(walks_[b].columns) +
                  ": a frame query needs the bases' shape (its own storage position)");
  const size_t cells = static_cast<size_t>(rings) * columns;
  const std::vector<double> q = frame_to_world(xyz, valid, cells, T_world_query);
  out.reset(cells, opt.k);
  const double limit = cutoff_m2(opt);
  parallel_for(cells, opt.threads, [&](size_t begin, size_t end) {
    std::vector<int32_t> starts(walks_.size());
    std::vector<double> d_m2(walks_.size() * kBlockRounds);
    KBest best;
    for (size_t c = begin; c < end; ++c) {
      const double* p = q.data() + 3 * c;
      if (std::isnan(p[0])) continue;                        // invalid cell
      const size_t s = (c % columns) * rings + c / columns;  // own storage position
      for (size_t b = 0; b < walks_.size(); ++b) starts[b] = walks_[b].first_at[s];
      best.init(opt.k, limit);
      search(p[0], p[1], p[2], starts.data(), best, out.computations[c], d_m2.data());
      best.store(out, c);
    }
  });
}

}  // namespace lidarnn::nn
