// The base frames every NN engine searches (paper §II-B: up to n = 5 "Base" frames), built once
// per set of bases and shared by the engines.
//
// Conventions every engine follows, so that results are comparable bit for bit:
//   * a candidate's squared distance is computed in float64 as dx*dx + dy*dy + dz*dz with
//     d = q_world - b_world, b_world = T_world_base * p_base computed once here in float64
//     from the frame's float32 sensor-frame point (sq_dist_m2);
//   * ties (equal sq_dist_m2) go to the lowest (base, index); index = ring * columns + column
//     (the Frame arrays' row-major cell index).
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <cstdint>
#include <functional>
#include <algorithm>
#include <limits>
#include <memory>
#include <vector>

#include "lidarnn/nn/buffer.hpp"
#include "lidarnn/nn/parallel.hpp"

namespace lidarnn::nn {

/// One organized base frame as the caller holds it (no copy is kept of these pointers).
struct BaseFrameView {
  int rings = 0, columns = 0;
  const float* xyz_m = nullptr;    ///< rings * columns * 3, sensor frame; NaN where invalid
  const uint8_t* valid = nullptr;  ///< rings * columns; null = valid wherever xyz is finite
  Eigen::Isometry3d T_world_base = Eigen::Isometry3d::Identity();
  /// Names these points at this pose across rebuilds (0: none). An engine rebuilt over a base
  /// set that shares keyed frames with an earlier engine reuses their prepared data (world
  /// points, leaves) instead of recomputing it; the caller keeps a key for one content only.
  uint64_t key = 0;
};

/// One base frame as the engines hold it; immutable once built, so engines rebuilt over a set
/// that keeps this frame share it (BaseFrameView::key) instead of copying it.
struct Base {
  int rings = 0, columns = 0;
  Eigen::Isometry3d T_world_base, T_base_world;
  Buffer<float> xyz_m;    ///< sensor frame, all cells (NaN where invalid)
  Buffer<uint8_t> valid;  ///< all cells
  // valid points only, in cell order (row-major), world frame, structure of arrays
  Buffer<double> wx, wy, wz;
  Buffer<int32_t> cell;  ///< cell index of each valid point
  uint64_t key = 0;      ///< BaseFrameView::key
};

class BaseSet {
 public:
  /// Throws lidarnn::Error on inconsistent shapes or non-finite poses. flat: also lay every
  /// base's points out in the flat arrays below (brute force and the k-d tree read those; the
  /// exact and paper engines read the bases, and a rebuild without them copies nothing).
  explicit BaseSet(const std::vector<BaseFrameView>& frames, const BaseSet* reuse = nullptr,
                   bool flat = true);
  /// The base of `reuse` with this key (nullptr: none or key 0).
  std::shared_ptr<const Base> find(uint64_t key) const;
  const Base& base(size_t b) const { return *bases_[b]; }
  size_t size() const { return bases_.size(); }
  size_t points() const { return points_; }  ///< valid points over all bases
  // all bases' valid points in (base, cell) order: the oracle's scan order (flat sets only)
  const Buffer<double>& wx() const { return flat(wx_); }
  const Buffer<double>& wy() const { return flat(wy_); }
  const Buffer<double>& wz() const { return flat(wz_); }
  const Buffer<int32_t>& base_of() const { return flat(base_of_); }
  const Buffer<int32_t>& cell_of() const { return flat(cell_of_); }

 private:
  template <typename V>
  const V& flat(const V& v) const {
    if (!flat_) throw_not_flat();
    return v;
  }
  [[noreturn]] static void throw_not_flat();
  std::vector<std::shared_ptr<const Base>> bases_;
  size_t points_ = 0;
  bool flat_ = true;
  Buffer<double> wx_, wy_, wz_;
  Buffer<int32_t> base_of_, cell_of_;
};

inline constexpr double kInf = std::numeric_limits<double>::infinity();

/// Parameters given when an engine is built (as nanoflann's index parameters), not per query;
/// only the paper engine reads any.
struct BuildOptions {
  double nnt_m = 0.0;  ///< paper engine: early-stop threshold (not a cut-off)
  int lookahead = 50;  ///< paper engine: candidates checked after the first NNT hit
};
/// Throws lidarnn::Error naming the first option out of range (nnt_m, lookahead).
void check_build_options(const BuildOptions& opt);

/// The user-facing options of BuildOptions, each once: v(flat name, field, doc).
template <class V>
void visit_options(BuildOptions& o, V&& v) {
  v("nnt_m", o.nnt_m, "paper engine: early-stop threshold (NNT), m");
  v("lookahead", o.lookahead, "paper engine: candidates checked after an NNT hit");
}

/// What one query leaves for the next query of the same points moved a little (the next ICP
/// iteration), through QueryOptions::state. The caller keeps it across those queries and says
/// how the points move; what an engine keeps in it is that engine's own (the exact engine's
/// carry, nn/exact/carry.hpp; the others keep nothing), replaced when another engine or another
/// set of queries uses the state. No answer depends on it.
class QueryState {
 public:
  /// An engine's part, derived per engine.
  struct Kept {
    virtual ~Kept() = default;
    virtual void reset() = 0;  ///< forget what is kept, keep the memory
  };
  /// The widest margin beyond each query's k-th best neighbour within which base points are
  /// kept for the next query.
  double margin_m = 0.05;
  /// The margin of a query's first query with this state (how far it moves is not known yet):
  /// 0 unless the caller expects small steps from the start (ICP after a good prediction).
  double first_margin_m = 0.0;
  /// true: a query's margin is 1.5 times how far it moved since its query before (at least
  /// 5 mm), none if that exceeds margin_m; false: margin_m always. Which pays depends on the
  /// queries (measured): a dense scan's groups already share their walks, and a wide margin costs
  /// more leaves than it saves walks (true); a sparse, subsampled one (odometry) walks for every
  /// query, and a wide margin saves more walks (false).
  bool follow_step = true;
  size_t reused = 0, walked = 0;  ///< groups answered from what was kept / by a search, last query

  /// Forget what is kept (the next query searches afresh) but keep the memory: one state can
  /// serve query after query (odometry frames) without allocating again.
  void reset() {
    if (kept_) kept_->reset();
  }
  /// The engine's part: the K this state holds, else a new one in place of any other.
  template <class K>
  K& kept() {
    if (K* k = dynamic_cast<K*>(kept_.get())) return *k;
    kept_ = std::make_unique<K>();
    return static_cast<K&>(*kept_);
  }

 private:
  std::unique_ptr<Kept> kept_;
};

struct QueryOptions {
  int k = 1;
  double max_distance_m = kInf;  ///< cut-off: no neighbour beyond it is returned
  int threads = 1;
  /// Optional, one per query (-1: none): a neighbour found before, e.g. by the previous ICP
  /// iteration. The exact engine starts its walk there; no engine's answer depends on them.
  const int32_t* hint_base = nullptr;
  const int32_t* hint_index = nullptr;
  /// Optional: where the engine keeps what this query found for the next query of the same
  /// points moved a little (see QueryState); no answer depends on it.
  QueryState* state = nullptr;
};

/// The most neighbours a query may ask for (KBest's fixed capacity).
inline constexpr int kMaxNeighbours = 64;
/// The most worker threads a query may ask for.
inline constexpr int kMaxQueryThreads = 1024;
/// Throws lidarnn::Error naming the first option out of range (k, threads, max_distance_m).
void check_query_options(const QueryOptions& opt);

/// The squared cut-off every engine prunes with: finite even without a cut-off, so a candidate
/// whose squared distance overflows float64 (a query near 1e300 m) is no neighbour in any engine.
inline double cutoff_m2(const QueryOptions& opt) {
  return std::min(opt.max_distance_m * opt.max_distance_m, std::numeric_limits<double>::max());
}

/// Results for n queries, k neighbours each, row-major (n, k); unfound slots: sq_dist inf,
/// base -1, index -1, found 0.
struct QueryResult {
  size_t n = 0;
  int k = 0;
  std::vector<double> sq_dist_m2;
  std::vector<int32_t> base, index;
  std::vector<uint8_t> found;
  std::vector<int64_t> computations;  ///< distance computations per query

  void reset(size_t n_queries, int k_neighbours);
};

/// The k best (sq_dist, base, index) of one query, ties to the lowest (base, index): insert only
/// if strictly better than the current k-th (candidates are offered in any order, so ties are
/// compared on (base, index) too).
struct KBest {
  int k = 1;
  double limit_m2 = kInf;  ///< max_distance^2: nothing beyond is kept
  int n = 0;
  double d[64];
  int32_t b[64], i[64];

  void init(int k_, double limit) {
    k = k_;
    limit_m2 = limit;
    n = 0;
  }
  /// the current pruning radius^2: k-th best, or the cut-off while fewer than k are known
  double worst() const { return n < k ? limit_m2 : d[n - 1]; }
  static bool before(double d1, int32_t b1, int32_t i1, double d2, int32_t b2, int32_t i2) {
    return d1 < d2 || (d1 == d2 && (b1 < b2 || (b1 == b2 && i1 < i2)));
  }
  void offer(double dist, int32_t base, int32_t idx) {
    if (dist > limit_m2) return;
    if (n == k && !before(dist, base, idx, d[n - 1], b[n - 1], i[n - 1])) return;
    int j = n < k ? n++ : n - 1;
    while (j > 0 && before(dist, base, idx, d[j - 1], b[j - 1], i[j - 1])) {
      d[j] = d[j - 1];
      b[j] = b[j - 1];
      i[j] = i[j - 1];
      --j;
    }
    d[j] = dist;
    b[j] = base;
    i[j] = idx;
  }
  void store(QueryResult& r, size_t q) const;
};

/// A query (or point) every engine answers: all three coordinates finite.
template <typename T>
inline bool finite3(const T* p) {
  return std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]);
}

inline double sq_dist_m2(double qx, double qy, double qz, double bx, double by, double bz) {
  const double dx = qx - bx, dy = qy - by, dz = qz - bz;
  return dx * dx + dy * dy + dz * dz;
}

}  // namespace lidarnn::nn
