// The exact engine's carry (ExactCarry): a group answered from the points the last query of the
// same queries kept, and what a walk keeps for the next query.
#include <algorithm>
#include <cmath>

#include "lidarnn/nn/exact/walker.hpp"

namespace lidarnn::nn {

void ExactSearch::Walker::start_carry(const ExactSearch& e, Query& Q, size_t n_runs) {
  const QueryState* state = Q.opt.state;
  ExactCarry* carry = Q.carry;
  Q.from_carry = carry != nullptr && carry->build_id == e.build_id_ && carry->n == Q.n &&
                 carry->k == Q.opt.k && carry->runs.size() == n_runs;
  Q.margin_cap = carry != nullptr ? std::max(0.0, state->margin_m) : 0.0;
  Q.first_margin = carry != nullptr ? std::clamp(state->first_margin_m, 0.0, Q.margin_cap) : 0.0;
  Q.follow_step = carry != nullptr && state->follow_step;
  if (carry != nullptr && !Q.from_carry) {
    carry->build_id = e.build_id_;
    carry->n = Q.n;
    carry->k = Q.opt.k;
    carry->runs.resize(n_runs);
    for (ExactCarry::Run& r : carry->runs) r.clear();
    carry->where.assign(3 * Q.n, 0.0);
    carry->reach_m.assign(Q.n, 0.0);
    carry->last.assign(3 * Q.n, NAN);
    carry->margin_used.assign(Q.n, 0.0);
  }
}

// With a carry, the walk collects every leaf within a margin beyond each query's k-th best: it
// prunes against thr = max_j (sqrt(w_j) + margin_j)^2, rounded up, instead of wmax. A query's
// margin is margin_m, or with follow_step 1.5 times how far it moved since its last query (an
// ICP step is smaller than the one before, and the k-th best moves by at most the step, so the
// next query is likely answered from them), none if that exceeds margin_m (the next step is not
// likely to stay within it). Of those leaves, the points within reach are kept (every leaf
// reached was collected, and a point within a query's final reach lies in a leaf the walk
// reached: thr only shrinks to that reach).
void ExactSearch::Walker::set_margins() {
  constexpr double kMarginFloorM = 0.005;  // a query that has all but stopped still collects this
  const ExactCarry* carry = Q_.carry;
  for (int j = 0; j < g_; ++j) {
    margin_[j] = 0;
    if (carry == nullptr) continue;
    const double* p = Q_.q + 3 * gq_[j];
    const double* o = carry->last.data() + 3 * gq_[j];
    const double moved =
        1.5 * std::sqrt((p[0] - o[0]) * (p[0] - o[0]) + (p[1] - o[1]) * (p[1] - o[1]) +
                        (p[2] - o[2]) * (p[2] - o[2]));
    margin_[j] = std::isnan(moved)       ? Q_.first_margin  // its first query with this carry
                 : !Q_.follow_step       ? Q_.margin_cap
                 : moved > Q_.margin_cap ? 0.0
                                         : std::max(moved, std::min(kMarginFloorM, Q_.margin_cap));
  }
}

// new_run_ takes the groups of old_run_ kept so far (lazy_ ends).
void ExactSearch::Walker::materialize() {
  if (!lazy_) return;
  lazy_ = false;
  new_run_.group_end.assign(old_run_->group_end.begin(), old_run_->group_end.begin() + kept_);
  new_run_.point_end.assign(old_run_->point_end.begin(), old_run_->point_end.begin() + kept_);
  new_run_.append(*old_run_, 0, kept_ > 0 ? old_run_->point_end[kept_ - 1] : 0);
}

// The points a carried group kept (the same distances and order of candidates as a leaf's, so
// the same answers).
void ExactSearch::Walker::visit_carried(const ExactCarry::Run& cr, size_t begin, size_t end) {
  double m = 0;
  for (int j = 0; j < g_; ++j) {
    const double* p = Q_.q + 3 * gq_[j];
    for (size_t s = begin; s < end; ++s) {
      const double d = sq_dist_m2(p[0], p[1], p[2], cr.x[s], cr.y[s], cr.z[s]);
      if (d <= w_[j]) {
        best_[j].offer(d, cr.base[s], cr.cell[s]);
        w_[j] = best_[j].worst();
        if (best_[j].d[0] == d) nn_leaf_[j] = cr.leaf[s];
      }
    }
    comps_[j] += static_cast<int64_t>(end - begin);
    m = std::max(m, w_[j]);
  }
  wmax_ = m;
  thr_ = grow(m);
}

// 2a. The carried points: answer enough if each query's k-th best lies within its reach less how
// far it moved (with slack for rounding: every point not carried was farther than reach from
// where the query was, so farther than reach - delta from it now). false: the group starts
// afresh (the distances computed still count).
bool ExactSearch::Walker::answer_from_carry() {
  ExactCarry* carry = Q_.carry;
  bool ok = true;
  double delta[kGroup];
  for (int j = 0; j < g_ && ok; ++j) {
    const double* p = Q_.q + 3 * gq_[j];
    const double* o = carry->where.data() + 3 * gq_[j];
    delta[j] = std::sqrt((p[0] - o[0]) * (p[0] - o[0]) + (p[1] - o[1]) * (p[1] - o[1]) +
                         (p[2] - o[2]) * (p[2] - o[2]));
    // following the steps: moved beyond its margin, its k-th best would have to come nearer
    // than before, not likely enough to pay for visiting the leaves
    ok = carry->reach_m[gq_[j]] > 0 && (!Q_.follow_step || delta[j] < carry->margin_used[gq_[j]]);
  }
  if (ok) {
    visit_carried(*old_run_, old_points_begin_, old_points_end_);
    for (int j = 0; j < g_ && ok; ++j)
      ok = std::sqrt(w_[j]) + delta[j] + 1e-9 <= carry->reach_m[gq_[j]] * (1 - 1e-9);
  }
  if (ok) {
    if (lazy_) {
      ++kept_;
    } else {
      new_run_.append(*old_run_, old_points_begin_, old_points_end_);
      new_run_.group_end.push_back(static_cast<uint32_t>(qi_));
      new_run_.point_end.push_back(static_cast<uint32_t>(new_run_.x.size()));
    }
    ++Q_.reused;
    for (int j = 0; j < g_; ++j)
      std::copy(Q_.q + 3 * gq_[j], Q_.q + 3 * gq_[j] + 3, carry->last.begin() + 3 * gq_[j]);
    finish();
    return true;
  }
  for (int j = 0; j < g_; ++j) {
    best_[j].init(Q_.opt.k, Q_.limit);
    w_[j] = Q_.limit;
    nn_leaf_[j] = SIZE_MAX;
  }
  wmax_ = thr_ = Q_.limit;
  return false;
}

// After a walk: every base point within reach of here is in the leaves collected; of those, the
// points within some query's reach of where it is now are kept for the next query.
void ExactSearch::Walker::keep_for_carry() {
  ExactCarry* carry = Q_.carry;
  double keep2[kGroup];
  for (int j = 0; j < g_; ++j) {
    std::copy(Q_.q + 3 * gq_[j], Q_.q + 3 * gq_[j] + 3, carry->where.begin() + 3 * gq_[j]);
    std::copy(Q_.q + 3 * gq_[j], Q_.q + 3 * gq_[j] + 3, carry->last.begin() + 3 * gq_[j]);
    const double reach = collect_ ? std::sqrt(w_[j]) + margin_[j] : 0.0;  // 0: none kept
    carry->reach_m[gq_[j]] = reach;
    carry->margin_used[gq_[j]] = collect_ ? margin_[j] : 0.0;
    // generous: a point kept beyond the reach costs a distance, one dropped within it would
    // break the guarantee
    keep2[j] = reach * reach * (1 + 1e-6) + 1e-12;
  }
  materialize();
  for (const uint32_t leaf : collected_) {
    const Leaf& lf = *e_.leaves_[leaf];
    const LeafIds& ids = e_.leaf_ids_[leaf];
    for (int l = 0; l < ids.count; ++l) {
      bool keep = false;
      for (int j = 0; j < g_; ++j) {
        const double* p = Q_.q + 3 * gq_[j];
        keep |= sq_dist_m2(p[0], p[1], p[2], lf.x[l], lf.y[l], lf.z[l]) <= keep2[j];
      }
      if (keep) new_run_.push(lf.x[l], lf.y[l], lf.z[l], ids.base, ids.cell[l], leaf);
    }
  }
  new_run_.group_end.push_back(static_cast<uint32_t>(qi_));
  new_run_.point_end.push_back(static_cast<uint32_t>(new_run_.x.size()));
  ++Q_.walked;
}

}  // namespace lidarnn::nn
