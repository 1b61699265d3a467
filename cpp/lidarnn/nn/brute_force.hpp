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

/// Shared checks of every engine's options (k in 1..64, max distance > 0, threads >= 1).
void check_options(const QueryOptions& opt);

}  // namespace lidarnn::nn
