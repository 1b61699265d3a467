// The exact engine's query: runs of queries over the threads, groups of close queries, seeds,
// and one walk of the tree per group (the bound that makes it exact: exact/kernels.hpp).
#include <algorithm>
#include <cstdint>
#include <limits>

#include "lidarnn/nn/brute_force.hpp"
#include "lidarnn/nn/exact/walker.hpp"

namespace lidarnn::nn {

void ExactSearch::query(const double* q, size_t n, const QueryOptions& opt,
                        QueryResult& out) const {
  check_options(opt);
  out.reset(n, opt.k);
  if (leaves_.empty()) return;
  Walker::Query Q{q,
                  n,
                  opt,
                  out,
                  cutoff_m2(opt),
                  static_cast<int>(boxes_.size()) - 1,
                  opt.hint_base != nullptr && opt.hint_index != nullptr,
                  opt.state != nullptr ? &opt.state->kept<ExactCarry>() : nullptr,
                  false,
                  0.0,
                  0.0,
                  false};
  const size_t n_runs = (n + Walker::kHintRun - 1) / Walker::kHintRun;
  Walker::start_carry(*this, Q, n_runs);
  std::vector<uint32_t> order;  // walk position -> the caller's index (empty: the same)
  std::vector<double> walk_q;   // the queries in that order
  Walker::start_order(Q, order, walk_q);
  parallel_for(n_runs, opt.threads, [&](size_t run_begin, size_t run_end) {
    Walker walker(*this, Q);
    for (size_t run = run_begin; run < run_end; ++run) walker.search_run(run);
  });
  if (opt.state != nullptr) {
    opt.state->reused = Q.reused;
    opt.state->walked = Q.walked;
  }
}

ExactSearch::Walker::Walker(const ExactSearch& e, Query& Q) : e_(e), Q_(Q) {
  // + one vector's spill
  const size_t cap = static_cast<size_t>(kFanout) * (Q.top + 2) + kFanout;
  st_lb_.resize(cap);
  st_node_.resize(cap);
}

void ExactSearch::Walker::search_run(size_t run) {
  run_stop_ = std::min(Q_.n, (run + 1) * kHintRun);
  n_prev_ = 0;
  old_run_ = Q_.from_carry ? &Q_.carry->runs[run] : nullptr;
  new_run_.clear();
  old_group_ = 0;
  lazy_ = old_run_ != nullptr;
  kept_ = 0;
  qi_ = run * kHintRun;
  // The group span adapts to the density: a group walks every leaf within its radius of the
  // group's box, and where the bases are dense (the Helios capture: 44,000 points within
  // 0.5 m of the sensor) that box costs far more leaves than the walks it saves. After a
  // group whose queries needed many distances the span halves, after a cheap one it doubles
  // back, up to kGroupSpanM (per run of queries: results and counts stay independent of the
  // thread split).
  span_m_ = kGroupSpanM;
  while (qi_ < run_stop_) {
    if (!form_group()) continue;
    set_margins();
    if (carried_ && answer_from_carry()) continue;
    walk_group();
  }
  if (Q_.carry != nullptr && !lazy_)
    std::swap(Q_.carry->runs[run], new_run_);  // new_run_: the old storage
}

// 1. A group: up to kGroup consecutive finite queries whose box stays within the span
// (consecutive points of a scan are close; a depth edge or a sparse query set ends it); with a
// carry, the same queries as the carried group. false: no query (the group is recorded empty).
bool ExactSearch::Walker::form_group() {
  g_ = 0;
  carried_ = old_run_ != nullptr && old_group_ < old_run_->group_end.size();
  const size_t group_stop =
      carried_ ? std::min<size_t>(run_stop_, old_run_->group_end[old_group_]) : run_stop_;
  for (; qi_ < group_stop && g_ < kGroup; ++qi_) {
    const double* p = Q_.q + 3 * qi_;
    if (!finite3(p)) continue;  // left unfound
    if (g_ > 0 && !carried_) {
      bool fits = true;
      for (int a = 0; a < 3; ++a)
        fits &= std::max(ghi_[a], p[a]) - std::min(glo_[a], p[a]) <= span_m_;
      if (!fits) break;
      for (int a = 0; a < 3; ++a)
        glo_[a] = std::min(glo_[a], p[a]), ghi_[a] = std::max(ghi_[a], p[a]);
    } else if (g_ > 0) {
      for (int a = 0; a < 3; ++a)
        glo_[a] = std::min(glo_[a], p[a]), ghi_[a] = std::max(ghi_[a], p[a]);
    } else {
      for (int a = 0; a < 3; ++a) glo_[a] = ghi_[a] = p[a];
    }
    best_[g_].init(Q_.opt.k, Q_.limit);
    w_[g_] = Q_.limit;  // best.worst() while empty (k >= 1)
    comps_[g_] = 0;
    nn_leaf_[g_] = SIZE_MAX;
    gq_[g_++] = qi_;
  }
  old_points_begin_ = carried_ && old_group_ > 0 ? old_run_->point_end[old_group_ - 1] : 0;
  old_points_end_ = carried_ ? old_run_->point_end[old_group_] : 0;
  if (carried_) {
    ++old_group_;
    if (qi_ < group_stop) {  // more finite queries than a group holds now: carry no more here
      materialize();
      carried_ = false;
      old_run_ = nullptr;
    }
  }
  if (g_ == 0 && lazy_) {  // (its group in old_run ends at the same query)
    ++kept_;
    return false;
  }
  if (g_ == 0) {
    new_run_.group_end.push_back(static_cast<uint32_t>(qi_));
    new_run_.point_end.push_back(static_cast<uint32_t>(new_run_.x.size()));
    return false;
  }
  wmax_ = Q_.limit;
  thr_ = Q_.limit;
  collect_ = false;
  return true;
}

// 2.-3. The group by a walk of the tree (after seed leaves), then its answers, the span for the
// next group, and with a carry what this walk reached.
void ExactSearch::Walker::walk_group() {
  collect_ = false;
  for (int j = 0; j < g_; ++j) collect_ |= margin_[j] > 0;  // else nothing worth carrying
  collected_.clear();
  thr_ = grow(wmax_);
  seed();
  walk_tree();
  finish();
  adapt_span();
  if (Q_.carry != nullptr) keep_for_carry();
}

// 2. A first radius for each query, from seed leaves: given hints (each query's earlier
// neighbour, e.g. from the last ICP iteration), their leaves. For a query still without k
// candidates: the leaves of the previous group's nearest neighbours, if that group was near
// (queries in scan order usually are; subsampled ones are not). The walk then starts with
// small radii; without a seed its own first descent, nearest box first, is what finds the first
// radius (a separate greedy descent before it, measured, only evaluated those boxes twice).
void ExactSearch::Walker::seed() {
  n_seeds_ = 0;
  auto seed_leaf = [&](size_t leaf) {
    for (int s = 0; s < n_seeds_; ++s)
      if (seeds_[s] == leaf) return;
    seeds_[n_seeds_++] = leaf;
    visit_leaf(leaf);
  };
  auto short_of_k = [&] {
    for (int j = 0; j < g_; ++j)
      if (best_[j].n < Q_.opt.k) return true;
    return false;
  };
  if (Q_.hinted)
    for (int j = 0; j < g_; ++j) {
      const size_t c = caller(gq_[j]);
      const int32_t hb = Q_.opt.hint_base[c], hc = Q_.opt.hint_index[c];
      if (hb >= 0 && static_cast<size_t>(hb) < e_.base_leaves_.size() && hc >= 0 &&
          static_cast<size_t>(hc) < e_.base_leaves_[hb]->run_of_cell.size()) {
        const int32_t run = e_.base_leaves_[hb]->run_of_cell[hc];
        if (run >= 0) seed_leaf(static_cast<size_t>(e_.leaf_of_run_[e_.run_first_[hb] + run]));
      }
    }
  if (short_of_k()) {
    bool near = true;
    for (int a = 0; a < 3; ++a)
      near &= std::max(glo_[a] - prev_at_[a], prev_at_[a] - ghi_[a]) <= kGroupSpanM;
    if (near)
      for (int s = 0; s < n_prev_; ++s) seed_leaf(prev_[s]);
  }
}

// 3. The exact walk from the root, nearest box first, skipping every node whose bound to the
// group's box exceeds the largest radius of the group. From a node it goes straight on into its
// nearest qualifying child and stacks the others (in child order) for later: with small radii
// most nodes have one such child, and then nothing is stacked at all.
void ExactSearch::Walker::walk_tree() {
  static_assert(sizeof(Leaf) == 192 && sizeof(Siblings) == 192, "three cache lines each");
  const exact::GroupBox box(glo_, ghi_);
  exact::Stack st{st_lb_.data(), st_node_.data(), 0};
  int level = Q_.top;  // the root (its own box is never needed: lb 0)
  size_t node = 0;
  for (;;) {
    if (level == 0) {
      bool seen = false;
      for (int s = 0; s < n_seeds_; ++s) seen |= seeds_[s] == node;
      if (!seen) visit_leaf(node);
    } else {
      const uint32_t first_child = static_cast<uint32_t>(node * kFanout);
      const uint32_t cl = static_cast<uint32_t>(level - 1);
      const int real =
          static_cast<int>(std::min<size_t>(kFanout, e_.level_size_[cl] - node * kFanout));
      const int lane = exact::descend(
          box, e_.boxes_[cl][node], real, thr_, first_child, cl, st, [this, cl](size_t c) {
            return cl == 0 ? reinterpret_cast<const char*>(e_.leaves_[c])
                           : reinterpret_cast<const char*>(&e_.boxes_[cl - 1][c]);
          });
      if (lane >= 0) {
        node = first_child + lane;
        level = static_cast<int>(cl);
        continue;
      }
    }
    // the next stacked node that can still qualify (thr shrank since it was stacked)
    while (st.sp > 0 && st.lb[st.sp - 1] > thr_) --st.sp;
    if (st.sp == 0) break;
    --st.sp;
    level = static_cast<int>(st.node[st.sp] & 31u);
    node = st.node[st.sp] >> 5;
  }
}

// The group's answers, and its nearest-neighbour leaves as the next group's seeds.
void ExactSearch::Walker::finish() {
  n_prev_ = 0;
  for (int j = 0; j < g_; ++j) {
    best_[j].store(Q_.out, caller(gq_[j]));
    Q_.out.computations[caller(gq_[j])] = comps_[j];
    if (nn_leaf_[j] != SIZE_MAX && (n_prev_ == 0 || prev_[n_prev_ - 1] != nn_leaf_[j]))
      prev_[n_prev_++] = nn_leaf_[j];
  }
  std::copy(Q_.q + 3 * gq_[g_ - 1], Q_.q + 3 * gq_[g_ - 1] + 3, prev_at_);
}

// The span of the next group: halved after a group that needed many distances a query,
// doubled back after a cheap one (see search_run).
void ExactSearch::Walker::adapt_span() {
  if (g_ > 1 || span_m_ < kGroupSpanM) {
    int64_t c = 0;
    for (int j = 0; j < g_; ++j) c += comps_[j];
    constexpr int64_t kDense = 24 * kBlock, kSparse = 8 * kBlock;  // distances per query
    if (c > kDense * g_)
      span_m_ = std::max(0.25 * span_m_, kMinSpanM);
    else if (c < kSparse * g_)
      span_m_ = std::min(2 * span_m_, kGroupSpanM);
  }
}

}  // namespace lidarnn::nn
