// The brute-force engine, the oracle: every valid point of every base. A vectorised pass finds each
// query's least float32 distance to every block of base points (a chunk of queries takes each block
// in turn while it stays in L1); then each query scans its blocks nearest first, the float32 test
// with a proven margin, then the float64 distance: the answer is the float64 one bit for bit (the
// proofs are in brute_force.cpp).
#pragma once

#include "lidarnn/nn/base_set.hpp"

namespace lidarnn::nn {

class BruteForce {
 public:
  explicit BruteForce(const BaseSet& bases);
  /// q_world: n x 3 row-major. Throws lidarnn::Error on bad options.
  void query(const double* q_world, size_t n, const QueryOptions& opt, QueryResult& out) const;

 private:
  const BaseSet& set_;
  // the points minus centre_m_, rounded to float32, NaN-padded to whole blocks; empty when
  // their spread is too large for the float pass to be worth its margin (then d_, the float64
  // coordinates padded alike, serve both phases)
  std::vector<float> f_[3];
  std::vector<double> d_[3];
  double centre_m_[3] = {0, 0, 0};
  double float_err_m_ = 0;  ///< bound of the float coordinates' error (see brute_force.cpp)
};

/// The ceiling brute force is measured against: its own inner loop (the least distance of a
/// 4-query tile to a block of base points, the very function query() runs, in float32 and in
/// float64) on data that stays in L1, without memory traffic or candidate bookkeeping; the
/// faster of the two. Pairs/s of one run, one thread.
double brute_force_peak_pairs_per_s();

/// Shared checks of every engine's options (k in 1..64, max distance > 0, threads >= 1).
void check_options(const QueryOptions& opt);

}  // namespace lidarnn::nn
