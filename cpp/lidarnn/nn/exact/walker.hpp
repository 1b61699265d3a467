// One thread's share of an exact query: its runs of queries, each cut into groups, each group
// answered from the carry or by one walk of the tree. Internal to nn/exact/ (walk.cpp, carry.cpp).
#pragma once

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <vector>

#include "lidarnn/nn/exact/carry.hpp"
#include "lidarnn/nn/exact/kernels.hpp"
#include "lidarnn/nn/exact_search.hpp"

namespace lidarnn::nn {

class ExactSearch::Walker {
 public:
  /// Queries go in runs of kHintRun: groups and seeds start afresh with every run, so results
  /// and computation counts do not depend on how the runs are split between threads.
  static constexpr size_t kHintRun = 64;

  /// What every thread of one query shares.
  struct Query {
    const double* q;  ///< the queries in walk order (order_queries)
    size_t n;
    const QueryOptions& opt;
    QueryResult& out;
    double limit;       ///< cutoff_m2
    int top;            ///< boxes_[top] holds the root's box
    bool hinted;        ///< opt has hints
    ExactCarry* carry;  ///< opt.state's part, or null
    bool from_carry;    ///< the carry came from this engine for these queries (see start_carry)
    double margin_cap, first_margin;
    bool follow_step;
    std::atomic<size_t> reused{0}, walked{0};
    /// walk position i is the caller's query order[i] (null: the caller's order); the carry is
    /// kept by walk position
    const uint32_t* order = nullptr;
  };
  /// The order to walk n queries in (q: n x 3, the caller's order): true and `order` (walk
  /// position -> caller's index) if a Morton curve through their positions puts more consecutive
  /// queries within a group's span than the caller's order does (order.cpp).
  static bool order_queries(const double* q, size_t n, std::vector<uint32_t>& order);
  /// Q's walk order: the carry's if Q continues it, else order_queries' (kept in the carry);
  /// where it is not the caller's, walk_q gets the queries in that order and Q reads them.
  static void start_order(Query& Q, std::vector<uint32_t>& order, std::vector<double>& walk_q);
  /// The carry (QueryOptions::state) of Q, used if it came from engine e for these queries, and
  /// made ready to be written anew for the next query either way (carry.cpp).
  static void start_carry(const ExactSearch& e, Query& Q, size_t n_runs);

  Walker(const ExactSearch& e, Query& Q);
  /// Answers the queries of run `run` (and keeps their carry).
  void search_run(size_t run);

 private:
  // a group's steps (walk.cpp)
  bool form_group();
  void walk_group();
  void seed();
  void walk_tree();
  void finish();
  void adapt_span();
  // the carry's (carry.cpp)
  void set_margins();
  void materialize();
  bool answer_from_carry();
  void visit_carried(const ExactCarry::Run& cr, size_t begin, size_t end);
  void keep_for_carry();
  size_t caller(size_t i) const { return Q_.order != nullptr ? Q_.order[i] : i; }

  // The pruning radius^2 of the walk: wmax, or with a carry max_j (sqrt(w_j) + margin_j)^2
  // rounded up (see set_margins).
  double grow(double m) const {
    if (!collect_) return m;
    double t = 0;
    for (int j = 0; j < g_; ++j) {
      const double r = std::sqrt(w_[j]) + margin_[j];
      t = std::max(t, r * r * (1 + 1e-12));
    }
    return t;
  }
  // Every leaf visited is offered to every query of the group: distances of its kBlock points
  // to each query (the same operations as sq_dist_m2), each query keeping its own k best. With
  // k = 1 only the leaf's nearest point can enter (exact::leaf_nearest): one compare a query,
  // not one a point.
  void visit_leaf(size_t leaf) {
    const Leaf& lf = *e_.leaves_[leaf];
    const LeafIds& ids = e_.leaf_ids_[leaf];
    double m = 0;
    for (int j = 0; j < g_; ++j) {
      const double* p = Q_.q + 3 * gq_[j];
      if (Q_.opt.k == 1) {
        const exact::Nearest nb = exact::leaf_nearest(p, lf);
        if (nb.d <= w_[j]) offer(j, nb.d, ids.base, ids.cell[nb.lane], leaf);
      } else {
        exact::leaf_candidates(p, lf, w_[j],
                               [&](int l, double d) { offer(j, d, ids.base, ids.cell[l], leaf); });
      }
      comps_[j] += ids.count;
      m = std::max(m, w_[j]);
    }
    wmax_ = m;
    thr_ = grow(m);
    if (collect_) collected_.push_back(static_cast<uint32_t>(leaf));
  }
  void offer(int j, double d, int32_t base, int32_t cell, size_t leaf) {
    best_[j].offer(d, base, cell);
    w_[j] = best_[j].worst();
    if (best_[j].d[0] == d) nn_leaf_[j] = leaf;
  }

  const ExactSearch& e_;
  Query& Q_;
  // the walk's stack
  std::vector<double> st_lb_;
  std::vector<uint32_t> st_node_;
  // the group: its queries, each one's k best, radius^2, nearest-neighbour leaf so far and
  // distance computations, their box
  int g_ = 0;
  KBest best_[kGroup];
  double w_[kGroup];
  size_t gq_[kGroup];
  size_t nn_leaf_[kGroup];
  int64_t comps_[kGroup];
  double glo_[3], ghi_[3];
  double wmax_ = 0;           ///< the largest w of the group: what a node must beat
  double thr_ = 0;            ///< what it must beat with a carry's margins (grow)
  size_t seeds_[2 * kGroup];  ///< the leaves visited before the walk (not offered twice)
  int n_seeds_ = 0;
  // the previous group's nearest-neighbour leaves (seeds), and where its last query was
  size_t prev_[kGroup];
  double prev_at_[3] = {0, 0, 0};
  int n_prev_ = 0;
  // the run: its end, the next query, the group span (adapt_span)
  size_t run_stop_ = 0, qi_ = 0;
  double span_m_ = kGroupSpanM;
  // the carry: the group's margins, whether its walk collects leaves, and those leaves
  bool collect_ = false;
  double margin_[kGroup];
  std::vector<uint32_t> collected_;
  // The run carried from the last query and its next group; the group's points in it
  const ExactCarry::Run* old_run_ = nullptr;
  size_t old_group_ = 0;
  bool carried_ = false;  ///< the group is answered from old_run_ if it can be
  size_t old_points_begin_ = 0, old_points_end_ = 0;
  // While every group so far is answered from old_run, new_run is not written: a run whose
  // groups all are keeps old_run as it is (ICP's last iterations), no point is copied.
  bool lazy_ = false;
  size_t kept_ = 0;          ///< groups of old_run kept so far while lazy
  ExactCarry::Run new_run_;  ///< its storage passes from run to run (the old runs' recycled)
};

}  // namespace lidarnn::nn
