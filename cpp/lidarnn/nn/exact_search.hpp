// The exact engine: an exact search over the organized bases. The frames are already in scan
// order, so runs of up to kBlock consecutive points of one ring (cut at depth edges) are
// spatially tight without sorting any point: they are the leaves. Only the leaves (one per ~8
// points) are ordered, by k-d median splits of their centres, so that every aligned run of
// kFanout^l leaves is compact: an implicit kFanout-ary tree of axis-aligned boxes over that
// order. Queries go in groups of close consecutive ones (a scan's neighbours; an incoherent
// query set is walked along a Morton curve instead, nn/exact/order.cpp). A group starts at
// the leaves of its queries' earlier neighbours when given as hints, else at those of the
// previous group's neighbours when that group was near, then walks the tree once, nearest
// box first, skipping every box whose lower bound to the group exceeds each query's current
// k-th best (or the cut-off); every leaf reached is offered to each query of the group. The answer
// equals BruteForce's bit for bit (same sq_dist_m2 on the same world coordinates, same (base,
// index) tie rule); the bound, and why it needs no rounding slack, is at the top of
// nn/exact/kernels.hpp. The parts are under nn/exact/: build.cpp (leaves, order, boxes),
// walk.cpp (the groups and the walk), order.cpp (the walk order), kernels.hpp (scalar, AVX2
// and AVX-512), carry.cpp (ExactCarry).
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "lidarnn/nn/base_set.hpp"
#include "lidarnn/nn/buffer.hpp"

namespace lidarnn::nn {

struct KdItems;  // nn/kd_order.hpp

class ExactSearch {
 public:
  /// reuse: an earlier engine; the leaves of bases with the same BaseFrameView::key are taken
  /// from it, not recomputed (the tree over all leaves is always built anew), and the new engine
  /// reads every leaf where its base keeps it instead of copying it into the tree's order.
  explicit ExactSearch(const BaseSet& bases, const ExactSearch* reuse = nullptr);
  /// q_world: n x 3 row-major. Throws lidarnn::Error on bad options.
  void query(const double* q_world, size_t n, const QueryOptions& opt, QueryResult& out) const;
  double build_ms() const { return build_ms_; }
  uint64_t build_id() const { return build_id_; }  ///< unique per engine built in this process

  static constexpr int kBlock = 8;   ///< points per leaf: one AVX-512 vector of float64
  static constexpr int kFanout = 8;  ///< children per tree node: one vector of box bounds
  /// A leaf ends early where consecutive scan points are farther apart than kJumpM or, farther
  /// out, kJumpPerRange times the point's range from its base's sensor (a depth edge), so a
  /// leaf box does not span foreground and background. The part relative to range: beyond
  /// 12.5 m a ring's neighbours are that far apart anyway (and more so in a thinned base), and
  /// with 0.5 m alone 44 % of the leaves of the simulated streets' thinned bases held a single
  /// point (10 % of the points); with 0.04 the leaves fell from 2,200 to 1,400 a base, the
  /// odometry's rebuild at 10 m/s from 2.1 to 1.6 ms (the search the same).
  static constexpr double kJumpM = 0.5;
  static constexpr double kJumpPerRange = 0.04;
  /// Queries are searched in groups of up to kGroup consecutive ones whose box stays within
  /// kGroupSpanM on every axis (less where the bases are dense: the span adapts, down to
  /// kMinSpanM): one walk of the tree serves the group (a node is skipped only
  /// if its bound to the group's box exceeds every query's radius), and every leaf it reaches
  /// is offered to each query. A full scan in storage order forms groups of neighbours; sparse
  /// queries (a subsampled frame) form groups of one. Four: the group's bound is that of its
  /// box, so a larger group offers each query leaves its own bound would skip, and with the k = 1
  /// leaf kernel a walk shared by fewer queries costs less than those leaves (measured with
  /// eight on the dense Helios bases: 501 distances a query against 300, a 15-20 % longer query;
  /// the other bench workloads and the odometry within the noise).
  static constexpr int kGroup = 4;
  static constexpr double kGroupSpanM = 0.5;
  static constexpr double kMinSpanM = 1.0 / 64;  ///< the least the span adapts to (see query)

  /// The boxes of kFanout sibling nodes, bounds rounded outwards to float (unused slots empty:
  /// lo = +inf, hi = -inf).
  struct alignas(64) Siblings {
    float lo_x[kFanout], lo_y[kFanout], lo_z[kFanout];
    float hi_x[kFanout], hi_y[kFanout], hi_z[kFanout];
  };
  /// One leaf: up to kBlock points of one ring of one base, consecutive in scan order (NaN
  /// padding after `count`). Three cache lines: the walk reads these for every leaf it visits.
  struct alignas(64) Leaf {
    double x[kBlock], y[kBlock], z[kBlock];
  };
  /// What a leaf's points are (base and cell -1 in the padding), read only for a candidate that
  /// enters the k best: apart from Leaf, so that the leaves the walk reads fit the caches better.
  struct LeafIds {
    int32_t cell[kBlock];
    int32_t base, count;  ///< a leaf lies in one base
  };

  /// A leaf's extent before ordering: points first .. first + count - 1 of its base (in that
  /// base's valid-point order), bounds rounded outwards to float.
  struct Run {
    float lo[3], hi[3];
    uint32_t first, count;
  };

  /// What a base contributes, in its own run order; it depends on that base alone, so an
  /// engine built with `reuse` shares it for every base it keeps (a new base at each odometry
  /// frame then costs its own leaves, not all of them).
  struct BaseLeaves {
    uint64_t key = 0;  ///< the base's BaseFrameView::key
    Buffer<Run> runs;
    Buffer<Leaf> leaves;
    Buffer<LeafIds> ids;          ///< base is set when copied into the engine
    Buffer<int32_t> run_of_cell;  ///< per cell of the base: its run (-1: not searched)
  };

  size_t leaves() const { return leaves_.size(); }
  int levels() const { return static_cast<int>(boxes_.size()); }

 private:
  class Walker;  // one thread's queries: nn/exact/walker.hpp
  // the build's steps (nn/exact/build.cpp)
  void take_base_leaves(const BaseSet& set, const ExactSearch* reuse);
  void order_leaves(KdItems& cs, Buffer<uint32_t>& run_base);
  void place_leaves(const KdItems& cs, const Buffer<uint32_t>& run_base, bool share);
  void build_parents();

  // boxes_[l][s]: boxes of the nodes s * kFanout .. s * kFanout + kFanout - 1 of level l
  // (level 0: the leaves); node i of level l + 1 is their parent, i = s. The top level has one
  // node.
  std::vector<Buffer<Siblings>> boxes_;
  std::vector<size_t> level_size_;  ///< real nodes per level
  /// in the tree's order: each in own_leaves_ (a one-off engine) or in its base's BaseLeaves
  Buffer<const Leaf*> leaves_;
  Buffer<Leaf> own_leaves_;   ///< copies in the tree's order (empty for an engine built with reuse)
  Buffer<LeafIds> leaf_ids_;  ///< the same order
  // for QueryOptions::hint_base / hint_index: cell c of base b is in run
  // base_leaves_[b]->run_of_cell[c] of that base, that is leaf leaf_of_run_[run_first_[b] + run]
  Buffer<int32_t> leaf_of_run_;
  std::vector<uint32_t> run_first_;
  std::vector<std::shared_ptr<const BaseLeaves>> base_leaves_;  ///< per base, for `reuse`
  double build_ms_ = 0;
  uint64_t build_id_ = 0;
};

}  // namespace lidarnn::nn
