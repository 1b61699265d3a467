// Engine 4 of issue B: the exact search over the organized bases. The frames are already in scan
// order, so runs of up to kBlock consecutive points of one ring (cut at depth edges) are
// spatially tight without sorting any point: they are the leaves. Only the leaves (one per ~8
// points) are ordered, by k-d median splits of their centres, so that every aligned run of
// kFanout^l leaves is compact: an implicit kFanout-ary tree of axis-aligned boxes over that
// order. Queries go in groups of close consecutive ones (a scan's neighbours). A group starts at
// the leaves of its queries' earlier neighbours when given as hints, else at those of the
// previous group's neighbours when that group was near, then walks the tree once, nearest
// box first, skipping every box whose lower bound to the group exceeds each query's current
// k-th best (or the cut-off); every leaf reached is offered to each query of the group. The answer
// equals BruteForce's bit for bit (same sq_dist_m2 on the same world coordinates, same (base,
// index) tie rule); the bound, and why it needs no rounding slack, is at the top of
// exact_search.cpp.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "lidarnn/nn/base_set.hpp"
#include "lidarnn/nn/buffer.hpp"

namespace lidarnn::nn {

/// What an exact query leaves for the next query of the same points moved a little (the next
/// ICP iteration), through QueryOptions::carry. Per group of queries every base point within
/// `reach_m` of where each query was (its k-th best distance plus a margin, see follow_step),
/// taken from the leaves its walk reached. A query that has moved by delta since, and finds its
/// k-th best within reach - delta among those points alone, has its exact answer without a walk;
/// any other group walks the tree again (and is carried anew). Tied to one engine and to n and k: a
/// carry from another is ignored and replaced.
struct ExactCarry {
  double margin_m = 0.05;  ///< the widest margin a walk collects leaves in
  /// The margin of a query's first walk with this carry (how far it moved is not known yet):
  /// 0 unless the caller expects small steps from the start (ICP after a good prediction).
  double first_margin_m = 0.0;
  /// true: a query's margin is 1.5 times how far it moved since its query before (at least
  /// 5 mm), none if that exceeds margin_m; false: margin_m always. Which pays depends on the
  /// queries (measured): a dense scan's groups already share their walks, and a wide margin costs
  /// more leaves than it saves walks (true); a sparse, subsampled one (odometry) walks for every
  /// query, and a wide margin saves more walks (false).
  bool follow_step = true;
  size_t reused = 0, walked = 0;  ///< groups answered from the carry / by a walk, last query
  // filled by ExactSearch::query
  uint64_t build_id = 0;
  size_t n = 0;
  int k = 0;
  /// The groups of one run of queries: query range ends, point list ends, and the points each
  /// group keeps (those of its leaves within some query's reach: read from here, contiguous,
  /// a group's next query costs a few distances, not a few leaves' cache lines).
  struct Run {
    std::vector<uint32_t> group_end, point_end;
    std::vector<double> x, y, z;
    std::vector<int32_t> base, cell;
    std::vector<uint32_t> leaf;  ///< the leaf holding the point (the next group's seed)
    void push(double px, double py, double pz, int32_t b, int32_t c, uint32_t l) {
      x.push_back(px), y.push_back(py), z.push_back(pz);
      base.push_back(b), cell.push_back(c), leaf.push_back(l);
    }
    void clear() {  // keeps the capacity: a carry reused across queries allocates once
      group_end.clear(), point_end.clear(), x.clear(), y.clear(), z.clear();
      base.clear(), cell.clear(), leaf.clear();
    }
    void append(const Run& o, size_t begin, size_t end) {
      x.insert(x.end(), o.x.begin() + begin, o.x.begin() + end);
      y.insert(y.end(), o.y.begin() + begin, o.y.begin() + end);
      z.insert(z.end(), o.z.begin() + begin, o.z.begin() + end);
      base.insert(base.end(), o.base.begin() + begin, o.base.begin() + end);
      cell.insert(cell.end(), o.cell.begin() + begin, o.cell.begin() + end);
      leaf.insert(leaf.end(), o.leaf.begin() + begin, o.leaf.begin() + end);
    }
  };
  std::vector<Run> runs;
  std::vector<double> where;        ///< 3 per query: its position when its leaves were collected
  std::vector<double> reach_m;      ///< per query (0: nothing carried)
  std::vector<double> last;         ///< 3 per query: its position at the last query (NaN: none)
  std::vector<double> margin_used;  ///< per query: the margin its leaves were collected with
  /// Forget what is carried (the next query walks for every group) but keep the memory: one
  /// carry can serve query after query (odometry frames) without allocating again.
  void reset() { build_id = 0; }
};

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
  /// queries (a subsampled frame) form groups of one.
  static constexpr int kGroup = 8;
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
