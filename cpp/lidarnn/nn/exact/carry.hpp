// The exact engine's carry: what one query of a set of points keeps for the next query of the
// same points moved a little (an ICP iteration), so that most groups are answered without a walk.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "lidarnn/nn/base_set.hpp"

namespace lidarnn::nn {

/// What an exact query leaves for the next query of the same points moved a little (the next
/// ICP iteration), as its part of QueryOptions::state. Per group of queries every base point
/// within `reach_m` of where each query was (its k-th best distance plus a margin, see
/// QueryState::follow_step), taken from the leaves its walk reached. A query that has moved by
/// delta since, and finds its k-th best within reach - delta among those points alone, has its
/// exact answer without a walk; any other group walks the tree again (and is carried anew). Tied
/// to one engine and to n and k: a carry from another is ignored and replaced.
struct ExactCarry final : QueryState::Kept {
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
  /// the walk order of these queries (empty: the caller's), kept while the carry is: the runs
  /// and the per-query arrays above are by walk position
  std::vector<uint32_t> order;
  /// Forget what is carried (the next query walks for every group) but keep the memory.
  void reset() override { build_id = 0; }
};

}  // namespace lidarnn::nn
