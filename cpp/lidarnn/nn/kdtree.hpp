// The k-d tree engine: a k-d tree over every base's points through nanoflann (the dependency, not a
// hand-written tree). Build time is separate from query time, as the paper's Table II counts it.
#pragma once

#include <memory>

#include "lidarnn/nn/base_set.hpp"

namespace lidarnn::nn {

class KdTree {
 public:
  explicit KdTree(const BaseSet& bases, int leaf_size = 10);
  ~KdTree();
  /// Exact k nearest (nanoflann with eps = 0); the k results are re-ranked with the common
  /// float64 distance and (base, index) tie rule.
  void query(const double* q_world, size_t n, const QueryOptions& opt, QueryResult& out) const;
  double build_ms() const { return build_ms_; }

 private:
  struct Impl;
  const BaseSet& set_;
  std::unique_ptr<Impl> impl_;
  double build_ms_ = 0;
};

}  // namespace lidarnn::nn
