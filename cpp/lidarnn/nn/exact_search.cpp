// The bound, and why skipping is safe without any rounding slack.
//
// Every box holds float bounds lo <= hi per axis with lo <= v <= hi for the double world
// coordinate v of every point below it (leaf bounds are the points' min / max rounded outwards
// to float, parents' the min / max of their children's, both exact). For a query q (double)
// the box's lower bound is computed in float64, in the order sq_dist_m2 uses:
//   a_x = max(0, lo_x - q_x, q_x - hi_x) (each difference rounded), lb = (a_x*a_x + a_y*a_y) +
//   a_z*a_z.
// Claim: lb <= sq_dist_m2(q, p), both as computed, for every point p in the box. Per axis:
// if q_x < lo_x <= p_x then p_x - q_x >= lo_x - q_x exactly, and IEEE round-to-nearest is
// monotone, so fl(lo_x - q_x) <= fl(p_x - q_x) = |fl(q_x - p_x)| (rounding is sign-symmetric);
// the same with hi_x when q_x > hi_x; otherwise both differences are <= 0, so a_x = 0. Hence
// 0 <= a_x <= |dx| as computed, and fl(a*a) and fl(a + b) are monotone in nonnegative operands
// (gradual underflow keeps this; the library is built without fast-math and with
// -ffp-contract=off, so no fused operation differs between the two formulas). So the computed
// lb is below every computed candidate distance of the box, not only the exact one.
// Groups: queries searched together (ExactSearch::kGroup) use the bound of the box [glo, ghi]
// of their coordinates (the exact min / max of doubles), a_x = max(0, lo_x - ghi_x, glo_x - hi_x).
// For each query q of the group glo_x <= q_x <= ghi_x, so lo_x - ghi_x <= lo_x - q_x exactly and,
// rounding being monotone, fl(lo_x - ghi_x) <= fl(lo_x - q_x) (the same for hi_x): the group's lb
// is below each query's own lb, hence below every computed candidate distance of the box for
// every query. A node is skipped only if its group lb exceeds the largest w of the group, so it
// could change no query's answer; every leaf reached is offered to each query against its own w.
// A candidate enters the KBest only if its distance is <= w = KBest::worst() (the k-th best, or
// the cut-off max_distance^2 while fewer than k are known; an equal distance can still win on
// the (base, index) tie rule), so a box with lb > w (strict) holds no point that could change the
// answer, and skipping it is exact. w only shrinks during a query, so a box skipped stays
// skippable; a box taken from the stack is tested again against the current w.
//
// The order of the walk (nearest box first, the k-d order of the leaves, where a leaf ends,
// the seed leaves visited first: a caller's hint, the previous group's leaves)
// only decides how fast w shrinks, never which points can be skipped.
#include "lidarnn/nn/exact_search.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>

#if defined(__AVX512F__) && defined(__AVX512VL__)
#if defined(__GNUC__) && !defined(__clang__)
// GCC 12's AVX-512 headers trip -Wmaybe-uninitialized on their own masked intrinsics (GCC bug
// 105593)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
#include <immintrin.h>
#define LIDARNN_EXACT_AVX512 1
#endif

#include "lidarnn/nn/brute_force.hpp"
#include "lidarnn/nn/kd_order.hpp"

namespace lidarnn::nn {

namespace {

constexpr float kFInf = std::numeric_limits<float>::infinity();

// float bounds of a double: round_down(v) <= v <= round_up(v), by one step of the float's
// bit pattern where the conversion (round to nearest) went the wrong way
float step_float(float f, bool up) {
  if (f == 0)
    return up ? std::numeric_limits<float>::denorm_min()
              : -std::numeric_limits<float>::denorm_min();
  if (std::isinf(f))
    return f == kFInf ? (up ? f : std::numeric_limits<float>::max())
                      : (up ? -std::numeric_limits<float>::max() : f);
  uint32_t bits;
  std::memcpy(&bits, &f, 4);
  bits += ((f > 0) == up) ? 1 : -1;  // away from zero if up and positive, or down and negative
  std::memcpy(&f, &bits, 4);
  return f;
}
inline float round_down(double v) {
  const float f = static_cast<float>(v);
  return static_cast<double>(f) > v ? step_float(f, false) : f;
}
inline float round_up(double v) {
  const float f = static_cast<float>(v);
  return static_cast<double>(f) < v ? step_float(f, true) : f;
}

void clear(ExactSearch::Siblings& s) {
  std::fill(std::begin(s.lo_x), std::end(s.lo_x), kFInf);
  std::fill(std::begin(s.lo_y), std::end(s.lo_y), kFInf);
  std::fill(std::begin(s.lo_z), std::end(s.lo_z), kFInf);
  std::fill(std::begin(s.hi_x), std::end(s.hi_x), -kFInf);
  std::fill(std::begin(s.hi_y), std::end(s.hi_y), -kFInf);
  std::fill(std::begin(s.hi_z), std::end(s.hi_z), -kFInf);
}

}  // namespace

ExactSearch::ExactSearch(const BaseSet& set, const ExactSearch* reuse) {
  const auto t0 = std::chrono::steady_clock::now();

  // 1. Leaves: runs of consecutive valid points of one ring of one base, at most kBlock, cut
  // at depth edges; their boxes rounded outwards to float, their points in Leaf form. They
  // depend on their base alone: a keyed base of `reuse` shares them.
  base_leaves_.clear();
  for (size_t bi = 0; bi < set.size(); ++bi) {
    const Base& b = set.base(bi);
    std::shared_ptr<const BaseLeaves> old;
    if (reuse != nullptr && b.key != 0)
      for (const auto& o : reuse->base_leaves_)
        if (o->key == b.key) old = o;
    if (old != nullptr) {
      base_leaves_.push_back(std::move(old));
      continue;
    }
    auto bl = std::make_shared<BaseLeaves>();
    bl->key = b.key;
    Buffer<Run>& runs = bl->runs;
    runs.reserve(b.cell.size() / 2 + 64);
    auto close_run = [&](size_t first, size_t count, const double* lo, const double* hi) {
      runs.push_back({{round_down(lo[0]), round_down(lo[1]), round_down(lo[2])},
                      {round_up(hi[0]), round_up(hi[1]), round_up(hi[2])},
                      static_cast<uint32_t>(first),
                      static_cast<uint32_t>(count)});
    };
    const size_t m = b.cell.size();
    const Eigen::Vector3d origin = b.T_world_base.translation();  // the base's sensor, in world
    int32_t ring_end = -1;  // first cell past the current point's ring
    size_t first = 0, count = 0;
    double lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};
    for (size_t j = 0; j < m; ++j) {
      const double x = b.wx[j], y = b.wy[j], z = b.wz[j];
      const bool new_ring = b.cell[j] >= ring_end;
      if (new_ring) ring_end = (b.cell[j] / b.columns + 1) * b.columns;
      const double jump2 =
          std::max(kJumpM * kJumpM, kJumpPerRange * kJumpPerRange *
                                        sq_dist_m2(x, y, z, origin.x(), origin.y(), origin.z()));
      const bool fresh = count == 0 || new_ring || count == kBlock ||
                         !(sq_dist_m2(x, y, z, b.wx[j - 1], b.wy[j - 1], b.wz[j - 1]) <= jump2);
      if (fresh) {
        if (count > 0) close_run(first, count, lo, hi);
        first = j;
        count = 0;
        lo[0] = hi[0] = x;
        lo[1] = hi[1] = y;
        lo[2] = hi[2] = z;
      }
      ++count;
      lo[0] = std::min(lo[0], x);
      lo[1] = std::min(lo[1], y);
      lo[2] = std::min(lo[2], z);
      hi[0] = std::max(hi[0], x);
      hi[1] = std::max(hi[1], y);
      hi[2] = std::max(hi[2], z);
    }
    if (count > 0) close_run(first, count, lo, hi);
    bl->leaves.resize(runs.size());
    bl->ids.resize(runs.size());
    bl->run_of_cell.assign(static_cast<size_t>(b.rings) * b.columns, -1);
    for (size_t r = 0; r < runs.size(); ++r) {
      const Run& u = runs[r];
      Leaf& lf = bl->leaves[r];
      LeafIds& li = bl->ids[r];
      li.count = static_cast<int32_t>(u.count);
      li.base = -1;
      for (int j = 0; j < kBlock; ++j) {
        const bool real = j < li.count;
        const size_t src = real ? u.first + j : u.first;
        lf.x[j] = real ? b.wx[src] : NAN;  // NaN padding: its distance never passes <=
        lf.y[j] = real ? b.wy[src] : NAN;
        lf.z[j] = real ? b.wz[src] : NAN;
        li.cell[j] = real ? b.cell[src] : -1;
        if (real) bl->run_of_cell[b.cell[src]] = static_cast<int32_t>(r);
      }
    }
    base_leaves_.push_back(std::move(bl));
  }
  // every base's runs, by their centres (of the float box: only the order uses them)
  std::vector<uint32_t> run_first(1, 0);  // per base: its first run over all bases
  for (const auto& bl : base_leaves_)
    run_first.push_back(run_first.back() + static_cast<uint32_t>(bl->runs.size()));
  const size_t nl = run_first.back();
  KdItems cs;
  cs.resize(nl);
  Buffer<uint32_t> run_base(nl);
  {
    size_t g = 0;
    for (size_t bi = 0; bi < base_leaves_.size(); ++bi)
      for (const Run& u : base_leaves_[bi]->runs) {
        for (int a = 0; a < 3; ++a) cs.c[a][g] = 0.5f * u.lo[a] + 0.5f * u.hi[a];
        cs.id[g] = static_cast<uint32_t>(g);
        run_base[g++] = static_cast<uint32_t>(bi);
      }
  }
  // 2. The order of the leaves, so that every run of kFanout^l leaves starting at a multiple of
  // kFanout^l (a node of the implicit tree) is compact: k-d median splits of their centres
  // (nn/kd_order.hpp).
  kd_order(cs, kFanout);

  // 3. Leaves in that order, and their boxes (level 0). A one-off engine copies the leaves
  // there from their bases, so that the leaves of a node are next to each other in memory too
  // (measured: twice as fast on the 145,000-point Helios bases as reading the points in scan
  // order from the BaseSet). An engine built with `reuse` is one of a sequence of rebuilds (an
  // odometry, at every new base), where the copy is paid again and again for the kept bases: it
  // points at its bases' leaves instead (measured on the simulated drives at 10 and 20 m/s: the
  // rebuild over 12,000 leaves 0.3-0.4 ms shorter, the same search time; but the whole-scan
  // query on the dense Helios bases 17 % slower that way, hence the copy for one-off engines).
  const bool share = reuse != nullptr;
  own_leaves_.clear();
  if (!share) own_leaves_.resize(nl);
  leaves_.resize(nl);  // every element is written below (Buffer leaves them uninitialised)
  leaf_ids_.resize(nl);
  leaf_of_run_.resize(nl);
  run_first_ = std::move(run_first);
  boxes_.clear();
  level_size_.clear();
  boxes_.emplace_back((nl + kFanout - 1) / kFanout);
  level_size_.push_back(nl);
  for (Siblings& s : boxes_[0]) clear(s);
  for (size_t i = 0; i < nl; ++i) {
    const uint32_t g = cs.id[i], bi = run_base[g], r = g - run_first_[bi];
    const BaseLeaves& bl = *base_leaves_[bi];
    leaf_of_run_[g] = static_cast<int32_t>(i);
    if (share) {
      leaves_[i] = &bl.leaves[r];
    } else {
      std::memcpy(&own_leaves_[i], &bl.leaves[r], sizeof(Leaf));
      leaves_[i] = &own_leaves_[i];
    }
    leaf_ids_[i] = bl.ids[r];
    leaf_ids_[i].base = static_cast<int32_t>(bi);
    const Run& u = bl.runs[r];
    Siblings& s = boxes_[0][i / kFanout];
    const size_t o = i % kFanout;
    s.lo_x[o] = u.lo[0];
    s.lo_y[o] = u.lo[1];
    s.lo_z[o] = u.lo[2];
    s.hi_x[o] = u.hi[0];
    s.hi_y[o] = u.hi[1];
    s.hi_z[o] = u.hi[2];
  }

  // 4. Parents: the box of every kFanout consecutive nodes, up to a single root.
  while (level_size_.back() > 1) {
    const Buffer<Siblings>& below = boxes_.back();
    const size_t n_up = below.size();
    Buffer<Siblings> up((n_up + kFanout - 1) / kFanout);
    for (Siblings& s : up) clear(s);
    for (size_t i = 0; i < n_up; ++i) {
      const Siblings& c = below[i];
      Siblings& s = up[i / kFanout];
      const size_t o = i % kFanout;
      s.lo_x[o] = *std::min_element(c.lo_x, c.lo_x + kFanout);
      s.lo_y[o] = *std::min_element(c.lo_y, c.lo_y + kFanout);
      s.lo_z[o] = *std::min_element(c.lo_z, c.lo_z + kFanout);
      s.hi_x[o] = *std::max_element(c.hi_x, c.hi_x + kFanout);
      s.hi_y[o] = *std::max_element(c.hi_y, c.hi_y + kFanout);
      s.hi_z[o] = *std::max_element(c.hi_z, c.hi_z + kFanout);
    }
    boxes_.push_back(std::move(up));
    level_size_.push_back(n_up);
  }
  static std::atomic<uint64_t> builds{0};
  build_id_ = ++builds;
  build_ms_ =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

void ExactSearch::query(const double* q, size_t n, const QueryOptions& opt,
                        QueryResult& out) const {
  check_options(opt);
  out.reset(n, opt.k);
  if (leaves_.empty()) return;
  const double limit = cutoff_m2(opt);
  const int top = static_cast<int>(boxes_.size()) - 1;  // boxes_[top] holds the root's box
  // Queries go in runs of kHintRun: groups and seeds start afresh with every run, so results
  // and computation counts do not depend on how the runs are split between threads.
  constexpr size_t kHintRun = 64;
  const bool hinted = opt.hint_base != nullptr && opt.hint_index != nullptr;
#if LIDARNN_EXACT_AVX512
  // the lanes of node `node`'s children that exist
  auto real_mask = [this](int level, size_t node) {
    const size_t real = std::min<size_t>(kFanout, level_size_[level - 1] - node * kFanout);
    return static_cast<__mmask8>((1u << real) - 1u);
  };
#endif
  const size_t n_runs = (n + kHintRun - 1) / kHintRun;
  // the carry (QueryOptions::carry): used if it came from this engine for these queries, and
  // written anew for the next query either way
  ExactCarry* carry = opt.carry;
  const bool from_carry = carry != nullptr && carry->build_id == build_id_ && carry->n == n &&
                          carry->k == opt.k && carry->runs.size() == n_runs;
  const double margin_cap = carry != nullptr ? std::max(0.0, carry->margin_m) : 0.0;
  const double first_margin =
      carry != nullptr ? std::clamp(carry->first_margin_m, 0.0, margin_cap) : 0.0;
  constexpr double kMarginFloorM = 0.005;  // a query that has all but stopped still collects this
  const bool follow_step = carry != nullptr && carry->follow_step;
  if (carry != nullptr && !from_carry) {
    carry->build_id = build_id_;
    carry->n = n;
    carry->k = opt.k;
    carry->runs.resize(n_runs);
    for (ExactCarry::Run& r : carry->runs) r.clear();
    carry->where.assign(3 * n, 0.0);
    carry->reach_m.assign(n, 0.0);
    carry->last.assign(3 * n, NAN);
    carry->margin_used.assign(n, 0.0);
  }
  std::atomic<size_t> reused{0}, walked{0};
  parallel_for(n_runs, opt.threads, [&](size_t run_begin, size_t run_end) {
    // the walk's stack: lower bound, and node << 5 | level (levels < 32)
    const size_t cap = static_cast<size_t>(kFanout) * (top + 2) + kFanout;  // + one vector's spill
    std::vector<double> st_lb(cap);
    std::vector<uint32_t> st_node(cap);
    KBest best[kGroup];
    double w[kGroup];
    size_t gq[kGroup];       // the group's queries
    size_t nn_leaf[kGroup];  // the leaf of each one's nearest neighbour so far
    int64_t comps[kGroup];
    size_t prev[kGroup];            // the previous group's nearest-neighbour leaves: seeds
    double prev_at[3] = {0, 0, 0};  // where the previous group's last query was
    int n_prev = 0;
    std::vector<uint32_t> collected;  // the leaves a carried walk reached
    ExactCarry::Run new_run;  // its storage passes from run to run (the old runs' memory recycled)
    for (size_t run = run_begin; run < run_end; ++run) {
      const size_t run_stop = std::min(n, (run + 1) * kHintRun);
      n_prev = 0;
      const ExactCarry::Run* old_run = from_carry ? &carry->runs[run] : nullptr;
      new_run.clear();
      size_t old_group = 0;  // the next group of old_run
      // While every group so far is answered from old_run, new_run is not written: a run whose
      // groups all are keeps old_run as it is (ICP's last iterations), no point is copied.
      bool lazy = old_run != nullptr;
      size_t kept = 0;  // groups of old_run kept so far while lazy
      auto materialize = [&] {
        if (!lazy) return;
        lazy = false;
        new_run.group_end.assign(old_run->group_end.begin(), old_run->group_end.begin() + kept);
        new_run.point_end.assign(old_run->point_end.begin(), old_run->point_end.begin() + kept);
        new_run.append(*old_run, 0, kept > 0 ? old_run->point_end[kept - 1] : 0);
      };
      size_t qi = run * kHintRun;
      // The group span adapts to the density: a group walks every leaf within its radius of the
      // group's box, and where the bases are dense (the Helios capture: 44,000 points within
      // 0.5 m of the sensor) that box costs far more leaves than the walks it saves. After a
      // group whose queries needed many distances the span halves, after a cheap one it doubles
      // back, up to kGroupSpanM (per run of queries: results and counts stay independent of the
      // thread split).
      double span_m = kGroupSpanM;
      while (qi < run_stop) {
        // 1. A group: up to kGroup consecutive finite queries whose box stays within kGroupSpanM
        // (consecutive points of a scan are close; a depth edge or a sparse query set ends it);
        // with a carry, the same queries as the carried group.
        int g = 0;
        double glo[3], ghi[3];
        bool carried = old_run != nullptr && old_group < old_run->group_end.size();
        const size_t group_stop =
            carried ? std::min<size_t>(run_stop, old_run->group_end[old_group]) : run_stop;
        for (; qi < group_stop && g < kGroup; ++qi) {
          const double* p = q + 3 * qi;
          if (!finite3(p)) continue;  // left unfound
          if (g > 0 && !carried) {
            bool fits = true;
            for (int a = 0; a < 3; ++a)
              fits &= std::max(ghi[a], p[a]) - std::min(glo[a], p[a]) <= span_m;
            if (!fits) break;
            for (int a = 0; a < 3; ++a)
              glo[a] = std::min(glo[a], p[a]), ghi[a] = std::max(ghi[a], p[a]);
          } else if (g > 0) {
            for (int a = 0; a < 3; ++a)
              glo[a] = std::min(glo[a], p[a]), ghi[a] = std::max(ghi[a], p[a]);
          } else {
            for (int a = 0; a < 3; ++a) glo[a] = ghi[a] = p[a];
          }
          best[g].init(opt.k, limit);
          w[g] = limit;  // best.worst() while empty (k >= 1)
          comps[g] = 0;
          nn_leaf[g] = SIZE_MAX;
          gq[g++] = qi;
        }
        const size_t old_points_begin =
            carried && old_group > 0 ? old_run->point_end[old_group - 1] : 0;
        const size_t old_points_end = carried ? old_run->point_end[old_group] : 0;
        if (carried) {
          ++old_group;
          if (qi < group_stop) {  // more finite queries than a group holds now: carry no more here
            materialize();
            carried = false;
            old_run = nullptr;
          }
        }
        if (g == 0 && lazy) {  // (its group in old_run ends at the same query)
          ++kept;
          continue;
        }
        if (g == 0) {
          new_run.group_end.push_back(static_cast<uint32_t>(qi));
          new_run.point_end.push_back(static_cast<uint32_t>(new_run.x.size()));
          continue;
        }
        double wmax = limit;  // the largest w of the group: what a node must beat
        // With a carry, the walk collects every leaf within a margin beyond each query's k-th
        // best: it prunes against thr = max_j (sqrt(w_j) + margin_j)^2, rounded up, instead of
        // wmax. A query's margin is margin_m, or with follow_step 1.5 times how far it moved since
        // its last query (an ICP step is smaller than the one before, and the k-th best moves by
        // at most the step, so the next query is likely answered from them), none if that exceeds
        // margin_m (the next step is not likely to stay within it). Of those leaves, the points
        // within reach are kept (every leaf reached was collected, and a point within a query's
        // final reach lies in a leaf the walk reached: thr only shrinks to that reach).
        bool collect = false;
        double margin[kGroup];
        for (int j = 0; j < g; ++j) {
          margin[j] = 0;
          if (carry == nullptr) continue;
          const double* p = q + 3 * gq[j];
          const double* o = carry->last.data() + 3 * gq[j];
          const double moved =
              1.5 * std::sqrt((p[0] - o[0]) * (p[0] - o[0]) + (p[1] - o[1]) * (p[1] - o[1]) +
                              (p[2] - o[2]) * (p[2] - o[2]));
          margin[j] = std::isnan(moved)    ? first_margin  // its first query with this carry
                      : !follow_step       ? margin_cap
                      : moved > margin_cap ? 0.0
                                           : std::max(moved, std::min(kMarginFloorM, margin_cap));
        }
        auto grow = [&](double m) {
          if (!collect) return m;
          double t = 0;
          for (int j = 0; j < g; ++j) {
            const double r = std::sqrt(w[j]) + margin[j];
            t = std::max(t, r * r * (1 + 1e-12));
          }
          return t;
        };
        double thr = limit;
        // Every leaf visited is offered to every query of the group: distances of its kBlock
        // points to each query (the same operations as sq_dist_m2), each query keeping its own k
        // best.
        auto visit_leaf = [&](size_t leaf) {
          const Leaf& lf = *leaves_[leaf];
          const LeafIds& ids = leaf_ids_[leaf];
          double m = 0;
          for (int j = 0; j < g; ++j) {
            const double* p = q + 3 * gq[j];
            double d[kBlock];
#if LIDARNN_EXACT_AVX512
            const __m512d dx = _mm512_sub_pd(_mm512_set1_pd(p[0]), _mm512_load_pd(lf.x));
            const __m512d dy = _mm512_sub_pd(_mm512_set1_pd(p[1]), _mm512_load_pd(lf.y));
            const __m512d dz = _mm512_sub_pd(_mm512_set1_pd(p[2]), _mm512_load_pd(lf.z));
            const __m512d dv = _mm512_add_pd(
                _mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy)), _mm512_mul_pd(dz, dz));
            _mm512_storeu_pd(d, dv);
            // only the lanes that can enter the k best (NaN padding never passes <=)
            for (unsigned lanes = _mm512_cmp_pd_mask(dv, _mm512_set1_pd(w[j]), _CMP_LE_OQ);
                 lanes != 0; lanes &= lanes - 1) {
              const int l = __builtin_ctz(lanes);
#else
            for (int l = 0; l < kBlock; ++l)  // vectorised; NaN padding never passes <=
              d[l] = sq_dist_m2(p[0], p[1], p[2], lf.x[l], lf.y[l], lf.z[l]);
            for (int l = 0; l < kBlock; ++l) {
#endif
              if (d[l] <= w[j]) {
                best[j].offer(d[l], ids.base, ids.cell[l]);
                w[j] = best[j].worst();
                if (best[j].d[0] == d[l]) nn_leaf[j] = leaf;
              }
            }
            comps[j] += ids.count;
            m = std::max(m, w[j]);
          }
          wmax = m;
          thr = grow(m);
          if (collect) collected.push_back(static_cast<uint32_t>(leaf));
        };
        // The points a carried group kept (the same distances and order of candidates as a
        // leaf's, so the same answers)
        auto visit_carried = [&](const ExactCarry::Run& cr, size_t begin, size_t end) {
          double m = 0;
          for (int j = 0; j < g; ++j) {
            const double* p = q + 3 * gq[j];
            for (size_t s = begin; s < end; ++s) {
              const double d = sq_dist_m2(p[0], p[1], p[2], cr.x[s], cr.y[s], cr.z[s]);
              if (d <= w[j]) {
                best[j].offer(d, cr.base[s], cr.cell[s]);
                w[j] = best[j].worst();
                if (best[j].d[0] == d) nn_leaf[j] = cr.leaf[s];
              }
            }
            comps[j] += static_cast<int64_t>(end - begin);
            m = std::max(m, w[j]);
          }
          wmax = m;
          thr = grow(m);
        };
        // lower bounds of node `node`'s children (of level `level`) to the group's box: below
        // every query's own bound (proof at the top)
#if LIDARNN_EXACT_AVX512
        const __m512d vlo_x = _mm512_set1_pd(glo[0]), vlo_y = _mm512_set1_pd(glo[1]),
                      vlo_z = _mm512_set1_pd(glo[2]);
        const __m512d vhi_x = _mm512_set1_pd(ghi[0]), vhi_y = _mm512_set1_pd(ghi[1]),
                      vhi_z = _mm512_set1_pd(ghi[2]);
        const __m512d vzero = _mm512_setzero_pd();
        auto bounds_v = [&](const Siblings& sb) {
          const __m512d ax = _mm512_max_pd(
              vzero, _mm512_max_pd(_mm512_sub_pd(_mm512_cvtps_pd(_mm256_load_ps(sb.lo_x)), vhi_x),
                                   _mm512_sub_pd(vlo_x, _mm512_cvtps_pd(_mm256_load_ps(sb.hi_x)))));
          const __m512d ay = _mm512_max_pd(
              vzero, _mm512_max_pd(_mm512_sub_pd(_mm512_cvtps_pd(_mm256_load_ps(sb.lo_y)), vhi_y),
                                   _mm512_sub_pd(vlo_y, _mm512_cvtps_pd(_mm256_load_ps(sb.hi_y)))));
          const __m512d az = _mm512_max_pd(
              vzero, _mm512_max_pd(_mm512_sub_pd(_mm512_cvtps_pd(_mm256_load_ps(sb.lo_z)), vhi_z),
                                   _mm512_sub_pd(vlo_z, _mm512_cvtps_pd(_mm256_load_ps(sb.hi_z)))));
          return _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(ax, ax), _mm512_mul_pd(ay, ay)),
                               _mm512_mul_pd(az, az));
        };
        // the first lane of `keep` holding the least of `lb` over `keep` (keep != 0)
        auto least_lane = [](__m512d lb, __mmask8 keep) {
          const double m = _mm512_mask_reduce_min_pd(keep, lb);
          return __builtin_ctz(_mm512_mask_cmp_pd_mask(keep, lb, _mm512_set1_pd(m), _CMP_EQ_OQ));
        };
#else
        double lb[kFanout];
        auto bounds = [&](int level, size_t node) {
          const Siblings& s = boxes_[level - 1][node];
          for (int o = 0; o < kFanout; ++o) {  // vectorised
            const double ax = std::max(0.0, std::max(static_cast<double>(s.lo_x[o]) - ghi[0], glo[0] - static_cast<double>(s.hi_x[o])));
            const double ay = std::max(0.0, std::max(static_cast<double>(s.lo_y[o]) - ghi[1], glo[1] - static_cast<double>(s.hi_y[o])));
            const double az = std::max(0.0, std::max(static_cast<double>(s.lo_z[o]) - ghi[2], glo[2] - static_cast<double>(s.hi_z[o])));
            lb[o] = ax * ax + ay * ay + az * az;
          }
          return static_cast<int>(std::min<size_t>(kFanout, level_size_[level - 1] - node * kFanout));
        };
#endif
        // the group's answers, and its nearest-neighbour leaves as the next group's seeds
        auto finish = [&] {
          n_prev = 0;
          for (int j = 0; j < g; ++j) {
            best[j].store(out, gq[j]);
            out.computations[gq[j]] = comps[j];
            if (nn_leaf[j] != SIZE_MAX && (n_prev == 0 || prev[n_prev - 1] != nn_leaf[j]))
              prev[n_prev++] = nn_leaf[j];
          }
          std::copy(q + 3 * gq[g - 1], q + 3 * gq[g - 1] + 3, prev_at);
        };
        // 2a. The carried points: answer enough if each query's k-th best lies within its reach
        // less how far it moved (with slack for rounding: every point not carried was farther
        // than reach from where the query was, so farther than reach - delta from it now)
        if (carried) {
          bool ok = true;
          double delta[kGroup];
          for (int j = 0; j < g && ok; ++j) {
            const double* p = q + 3 * gq[j];
            const double* o = carry->where.data() + 3 * gq[j];
            delta[j] = std::sqrt((p[0] - o[0]) * (p[0] - o[0]) + (p[1] - o[1]) * (p[1] - o[1]) +
                                 (p[2] - o[2]) * (p[2] - o[2]));
            // following the steps: moved beyond its margin, its k-th best would have to come nearer
            // than before, not likely enough to pay for visiting the leaves
            ok =
                carry->reach_m[gq[j]] > 0 && (!follow_step || delta[j] < carry->margin_used[gq[j]]);
          }
          if (ok) {
            visit_carried(*old_run, old_points_begin, old_points_end);
            for (int j = 0; j < g && ok; ++j)
              ok = std::sqrt(w[j]) + delta[j] + 1e-9 <= carry->reach_m[gq[j]] * (1 - 1e-9);
          }
          if (ok) {
            if (lazy) {
              ++kept;
            } else {
              new_run.append(*old_run, old_points_begin, old_points_end);
              new_run.group_end.push_back(static_cast<uint32_t>(qi));
              new_run.point_end.push_back(static_cast<uint32_t>(new_run.x.size()));
            }
            ++reused;
            for (int j = 0; j < g; ++j)
              std::copy(q + 3 * gq[j], q + 3 * gq[j] + 3, carry->last.begin() + 3 * gq[j]);
            finish();
            continue;
          }
          for (int j = 0; j < g; ++j) {  // start afresh (the distances computed still count)
            best[j].init(opt.k, limit);
            w[j] = limit;
            nn_leaf[j] = SIZE_MAX;
          }
          wmax = thr = limit;
        }
        collect = false;
        for (int j = 0; j < g; ++j) collect |= margin[j] > 0;  // else nothing worth carrying
        collected.clear();
        thr = grow(wmax);
        // 2. A first radius for each query, from seed leaves: given hints (each query's earlier
        // neighbour, e.g. from the last ICP iteration), their leaves. For a query still without
        // k candidates: the leaves of the previous group's nearest neighbours, if that group was
        // near (queries in scan order usually are; subsampled ones are not). The walk below then
        // starts with small radii; without a seed its own first descent, nearest box first, is
        // what finds the first radius (a separate greedy descent before it, measured, only
        // evaluated those boxes twice).
        size_t seeds[2 * kGroup];  // the leaves visited before the walk (not offered twice)
        int n_seeds = 0;
        auto seed_leaf = [&](size_t leaf) {
          for (int s = 0; s < n_seeds; ++s)
            if (seeds[s] == leaf) return;
          seeds[n_seeds++] = leaf;
          visit_leaf(leaf);
        };
        auto short_of_k = [&] {
          for (int j = 0; j < g; ++j)
            if (best[j].n < opt.k) return true;
          return false;
        };
        if (hinted)
          for (int j = 0; j < g; ++j) {
            const int32_t hb = opt.hint_base[gq[j]], hc = opt.hint_index[gq[j]];
            if (hb >= 0 && static_cast<size_t>(hb) < base_leaves_.size() && hc >= 0 &&
                static_cast<size_t>(hc) < base_leaves_[hb]->run_of_cell.size()) {
              const int32_t run = base_leaves_[hb]->run_of_cell[hc];
              if (run >= 0) seed_leaf(static_cast<size_t>(leaf_of_run_[run_first_[hb] + run]));
            }
          }
        if (short_of_k()) {
          bool near = true;
          for (int a = 0; a < 3; ++a)
            near &= std::max(glo[a] - prev_at[a], prev_at[a] - ghi[a]) <= kGroupSpanM;
          if (near)
            for (int s = 0; s < n_prev; ++s) seed_leaf(prev[s]);
        }
        // 3. The exact walk from the root, nearest box first, skipping every node whose bound to
        // the group's box exceeds the largest radius of the group. From a node it goes straight
        // on into its nearest qualifying child and stacks the others (in child order) for later:
        // with small radii most nodes have one such child, and then nothing is stacked at all.
        size_t sp = 0;
        int level = top;  // the root (its own box is never needed: lb 0)
        size_t node = 0;
        for (;;) {
          if (level == 0) {
            bool seen = false;
            for (int s = 0; s < n_seeds; ++s) seen |= seeds[s] == node;
            if (!seen) visit_leaf(node);
          } else {
            const uint32_t first_child = static_cast<uint32_t>(node * kFanout);
            const uint32_t cl = static_cast<uint32_t>(level - 1);
#if LIDARNN_EXACT_AVX512
            const __m512d lbv = bounds_v(boxes_[level - 1][node]);
            unsigned keep = _mm512_mask_cmp_pd_mask(real_mask(level, node), lbv,
                                                    _mm512_set1_pd(thr), _CMP_LE_OQ);
            if (keep != 0) {
              // every qualifying child's memory requested at once (the walk reaches most of them
              // soon, and their loads then overlap instead of following each other; measured:
              // the odometry's search about 10 % faster on the 10 m/s street)
              for (unsigned pk = keep; pk != 0; pk &= pk - 1) {
                const size_t c = first_child + __builtin_ctz(pk);
                const char* a = cl == 0 ? reinterpret_cast<const char*>(leaves_[c])
                                        : reinterpret_cast<const char*>(&boxes_[cl - 1][c]);
                static_assert(sizeof(Leaf) == 192 && sizeof(Siblings) == 192,
                              "three cache lines each");
                _mm_prefetch(a, _MM_HINT_T0);
                _mm_prefetch(a + 64, _MM_HINT_T0);
                _mm_prefetch(a + 128, _MM_HINT_T0);
              }
              const int lane = (keep & (keep - 1)) == 0
                                   ? __builtin_ctz(keep)
                                   : least_lane(lbv, static_cast<__mmask8>(keep));
              keep &= ~(1u << lane);
              if (keep != 0) {
                const __m256i ids =
                    _mm256_add_epi32(_mm256_set1_epi32(static_cast<int>(first_child)),
                                     _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
                _mm512_mask_compressstoreu_pd(st_lb.data() + sp, static_cast<__mmask8>(keep), lbv);
                _mm256_mask_compressstoreu_epi32(
                    st_node.data() + sp, static_cast<__mmask8>(keep),
                    _mm256_or_si256(_mm256_slli_epi32(ids, 5),
                                    _mm256_set1_epi32(static_cast<int>(cl))));
                sp += __builtin_popcount(keep);
              }
              node = first_child + lane;
              level = static_cast<int>(cl);
              continue;
            }
#else
            const int real = bounds(level, node);
            int lane = -1;
            for (int o = 0; o < real; ++o)  // the first of the least
              if (lb[o] <= thr && (lane < 0 || lb[o] < lb[lane])) lane = o;
            if (lane >= 0) {
              for (int o = 0; o < real; ++o) {  // branch-free
                st_lb[sp] = lb[o];
                st_node[sp] = (first_child + o) << 5 | cl;
                sp += lb[o] <= thr && o != lane;
              }
              node = first_child + lane;
              level = static_cast<int>(cl);
              continue;
            }
#endif
          }
          // the next stacked node that can still qualify (thr shrank since it was stacked)
          while (sp > 0 && st_lb[sp - 1] > thr) --sp;
          if (sp == 0) break;
          --sp;
          level = static_cast<int>(st_node[sp] & 31u);
          node = st_node[sp] >> 5;
        }
        finish();
        if (g > 1 || span_m < kGroupSpanM) {
          int64_t c = 0;
          for (int j = 0; j < g; ++j) c += comps[j];
          constexpr int64_t kDense = 24 * kBlock, kSparse = 8 * kBlock;  // distances per query
          if (c > kDense * g)
            span_m = std::max(0.25 * span_m, kMinSpanM);
          else if (c < kSparse * g)
            span_m = std::min(2 * span_m, kGroupSpanM);
        }
        if (carry != nullptr) {  // every base point within reach of here is in the leaves collected
          double keep2[kGroup];
          for (int j = 0; j < g; ++j) {
            std::copy(q + 3 * gq[j], q + 3 * gq[j] + 3, carry->where.begin() + 3 * gq[j]);
            std::copy(q + 3 * gq[j], q + 3 * gq[j] + 3, carry->last.begin() + 3 * gq[j]);
            const double reach = collect ? std::sqrt(w[j]) + margin[j] : 0.0;  // 0: none kept
            carry->reach_m[gq[j]] = reach;
            carry->margin_used[gq[j]] = collect ? margin[j] : 0.0;
            // generous: a point kept beyond the reach costs a distance, one dropped within it
            // would break the guarantee
            keep2[j] = reach * reach * (1 + 1e-6) + 1e-12;
          }
          materialize();
          // of the leaves collected, the points within some query's reach of where it is now
          for (const uint32_t leaf : collected) {
            const Leaf& lf = *leaves_[leaf];
            const LeafIds& ids = leaf_ids_[leaf];
            for (int l = 0; l < ids.count; ++l) {
              bool keep = false;
              for (int j = 0; j < g; ++j) {
                const double* p = q + 3 * gq[j];
                keep |= sq_dist_m2(p[0], p[1], p[2], lf.x[l], lf.y[l], lf.z[l]) <= keep2[j];
              }
              if (keep) new_run.push(lf.x[l], lf.y[l], lf.z[l], ids.base, ids.cell[l], leaf);
            }
          }
          new_run.group_end.push_back(static_cast<uint32_t>(qi));
          new_run.point_end.push_back(static_cast<uint32_t>(new_run.x.size()));
          ++walked;
        }
      }
      if (carry != nullptr && !lazy)
        std::swap(carry->runs[run], new_run);  // new_run: the old storage
    }
  });
  if (carry != nullptr) {
    carry->reused = reused;
    carry->walked = walked;
  }
}

}  // namespace lidarnn::nn
