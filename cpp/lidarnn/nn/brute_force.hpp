// Engine 1, the oracle: every valid point of every base, float64, vectorised over blocks of base
// points and tiled over queries so a block stays in L1 while several queries use it.
#pragma once

#include "lidarnn/nn/base_set.hpp"

namespace lidarnn::nn {

class BruteForce {
 public:
  explicit BruteForce(const BaseSet& bases) : set_(bases) {}
  /// q_world: n x 3 row-major. Throws lidarnn::Error on bad options.
  void query(const double* q_world, size_t n, const QueryOptions& opt, QueryResult& out) const;

 private:
  const BaseSet& set_;
};

/// The ceiling brute force is measured against: its own inner loop (a 4-query tile against a
/// block of base points, the same float64 operations, compiled the same way) on data that stays
/// in L1, without memory traffic or candidate bookkeeping. Pairs/s of one run, one thread.
double brute_force_peak_pairs_per_s();

/// Shared checks of every engine's options (k in 1..64, max distance > 0, threads >= 1).
void check_options(const QueryOptions& opt);

}  // namespace lidarnn::nn
