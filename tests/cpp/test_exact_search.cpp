// ExactSearch against the oracle: every case must equal BruteForce bit for bit, on the ray-cast
// scenes of nn_scenes.hpp.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "lidarnn/error.hpp"
#include "lidarnn/nn/brute_force.hpp"
#include "lidarnn/nn/engine.hpp"
#include "lidarnn/nn/exact_search.hpp"
#include "lidarnn/nn/kdtree.hpp"
#include "nn_scenes.hpp"

namespace {

using namespace lidarnn::nn;
using namespace nn_scenes;

// exact equals the oracle for these options, and gives the same answers and computation counts
// on two threads; want and got are left for further checks.
void expect_oracle_and_two_threads(const ExactSearch& exact, const BruteForce& oracle,
                                   const std::vector<double>& q, QueryOptions opt,
                                   const std::string& what, QueryResult& want, QueryResult& got) {
  const size_t n = q.size() / 3;
  oracle.query(q.data(), n, opt, want);
  exact.query(q.data(), n, opt, got);
  expect_same(got, want, what.c_str());
  opt.threads = 2;
  QueryResult got2;
  exact.query(q.data(), n, opt, got2);
  expect_same(got2, got, (what + " threads 2").c_str());
  EXPECT_EQ(got2.computations, got.computations) << what;
}

// ExactSearch over `set` equals the oracle for k = 1 and k = 5.
void expect_oracle_k1_k5(const BaseSet& set, const std::vector<double>& q, const char* what) {
  const ExactSearch exact(set);
  const BruteForce oracle(set);
  for (int k : {1, 5}) {
    QueryOptions opt;
    opt.k = k;
    QueryResult want, got;
    oracle.query(q.data(), q.size() / 3, opt, want);
    exact.query(q.data(), q.size() / 3, opt, got);
    expect_same(got, want, (std::string(what) + (k == 1 ? " k 1" : " k 5")).c_str());
  }
}

struct Stats {
  double mean = 0;
  int64_t p99 = 0, max = 0;
};

// Over finite queries only (a non-finite one must cost nothing, checked here too).
Stats computation_stats(const QueryResult& r, const std::vector<double>& q) {
  std::vector<int64_t> c;
  for (size_t i = 0; i < r.n; ++i) {
    const bool finite =
        std::isfinite(q[3 * i]) && std::isfinite(q[3 * i + 1]) && std::isfinite(q[3 * i + 2]);
    if (finite)
      c.push_back(r.computations[i]);
    else
      EXPECT_EQ(r.computations[i], 0) << "non-finite query " << i;
  }
  Stats s;
  if (c.empty()) return s;
  std::sort(c.begin(), c.end());
  for (int64_t v : c) s.mean += static_cast<double>(v) / c.size();
  s.p99 = c[std::min(c.size() - 1, c.size() * 99 / 100)];
  s.max = c.back();
  return s;
}

struct Case {
  Sensor sensor;
  int bases = 1;
  bool any_rotation = false;
  double shift_m = 3;
  size_t step = 4;  // query subsampling
};

// Runs k = 1 and 5, with and without a cut-off, threads 1 and 2; every result must equal the
// oracle's and cost fewer distance computations on average.
void check_case(const Case& cs, unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<Frame> frames;
  for (int b = 0; b < cs.bases; ++b)
    frames.push_back(scan(cs.sensor, random_pose(rng, cs.shift_m, cs.any_rotation), rng));
  const Frame qf = scan(cs.sensor, random_pose(rng, cs.shift_m, cs.any_rotation), rng);
  std::vector<double> all;
  add_frame_queries(qf, Eigen::Isometry3d::Identity(), all);  // on the surfaces
  std::uniform_real_distribution<double> u(-1, 1);
  Eigen::Isometry3d err = Eigen::Isometry3d::Identity();  // an ICP-like initial error
  err.translation() = Eigen::Vector3d(0.3 * u(rng), 0.3 * u(rng), 0.1 * u(rng));
  err.linear() = Eigen::AngleAxisd(3 * kDeg * u(rng), Eigen::Vector3d::UnitZ()).toRotationMatrix();
  add_frame_queries(qf, err, all);
  std::vector<double> q = subsample(all, cs.step);
  add_special_queries(frames, 1.0, 20, rng, q);
  const size_t n = q.size() / 3;

  const BaseSet set(views(frames));
  const BruteForce oracle(set);
  const ExactSearch exact(set);
  for (int k : {1, 5})
    for (double max_d : {kInf, 0.5}) {
      QueryOptions opt = options(k, max_d);
      QueryResult want, got;
      char what[96];
      std::snprintf(what, sizeof what, "seed %u bases %d k %d max %.1f", seed, cs.bases, k, max_d);
      expect_oracle_and_two_threads(exact, oracle, q, opt, what, want, got);
      opt.threads = 2;  // the hinted queries below on two threads too
      // hints (QueryOptions::hint_*) change where the walk starts, never the answer: the
      // right neighbours, other queries' neighbours, and out-of-range or invalid cells
      std::vector<int32_t> hb(n), hi(n);
      std::uniform_int_distribution<int32_t> any(-3, 40000);
      for (int variant = 0; variant < 3; ++variant) {
        for (size_t i = 0; i < n; ++i) {
          const size_t src = variant == 1 ? (i * 7 + 3) % n : i;
          hb[i] = variant == 2 ? any(rng) % 8 - 1 : want.base[src * k];
          hi[i] = variant == 2 ? any(rng) : want.index[src * k];
        }
        QueryOptions ho = opt;
        ho.hint_base = hb.data();
        ho.hint_index = hi.data();
        QueryResult hinted;
        exact.query(q.data(), n, ho, hinted);
        expect_same(hinted, want, "hinted");
      }
      const Stats s = computation_stats(got, q);
      // a rotated sensor sees other walls than the bases: far neighbours, wide searches
      EXPECT_LT(s.mean, (cs.any_rotation ? 0.5 : 0.1) * set.points()) << what;
      std::printf("  %-32s computations mean %.1f p99 %lld max %lld (brute force %zu)\n", what,
                  s.mean, static_cast<long long>(s.p99), static_cast<long long>(s.max),
                  set.points());
    }
}

TEST(ExactSearch, OneBaseNominalDirections) {
  Case c;
  c.sensor.dropped_columns = 40;
  check_case(c, 1);
}

TEST(ExactSearch, FiveBasesLensAndChannelOffsets) {
  Case c;
  c.sensor.lens_m = 0.04;
  c.sensor.offsets = true;
  c.sensor.dropped_columns = 60;
  c.bases = 5;
  c.step = 8;
  check_case(c, 2);
}

TEST(ExactSearch, FineColumnsThreeBases) {
  Case c;
  c.sensor.columns = 1800;
  c.sensor.offsets = true;
  c.sensor.holes = 0.05;
  c.sensor.dropped_columns = 100;
  c.bases = 3;
  c.step = 12;
  check_case(c, 3);
}

TEST(ExactSearch, AnyRotationAndLargeShifts) {
  for (unsigned seed : {4u, 5u}) {
    Case c;
    c.sensor.lens_m = seed == 4 ? 0.04 : 0.0;
    c.sensor.offsets = seed == 4;
    c.any_rotation = true;
    c.shift_m = 8;
    c.bases = 2;
    c.step = 6;
    check_case(c, seed);
  }
}

// Exact ties: the same frame twice (equal distances in two bases) and queries on base points.
// Queries searched in groups (ExactSearch::kGroup within kGroupSpanM): clusters of close
// queries larger than a group, clusters straddling the group span, non-finite queries inside a
// group, and clusters cut by the 64-query runs; each query keeps its own answer.
TEST(ExactSearch, GroupsOfNearbyQueriesEachGetTheirOwnAnswer) {
  std::mt19937 rng(23);
  Sensor sensor;
  std::vector<Frame> frames;
  for (int b = 0; b < 3; ++b) frames.push_back(scan(sensor, random_pose(rng, 2.0, false), rng));
  const BaseSet set(views(frames));
  std::uniform_real_distribution<double> u(-1, 1);
  std::uniform_int_distribution<size_t> pick(0, set.points() - 1);
  std::vector<double> q;
  for (int c = 0; c < 300; ++c) {
    const size_t j = pick(rng);
    const Eigen::Vector3d centre(set.wx()[j], set.wy()[j], set.wz()[j]);
    const double spread = c % 3 == 0   ? 0.02
                          : c % 3 == 1 ? 0.3
                                       : 2.0;  // within, around, beyond the span
    const int size = 1 + c % 13;
    for (int i = 0; i < size; ++i) {
      if ((c + i) % 11 == 5) {
        q.insert(q.end(), {NAN, 1.0, 2.0});
        continue;
      }
      const Eigen::Vector3d p = centre + spread * Eigen::Vector3d(u(rng), u(rng), u(rng));
      q.insert(q.end(), {p.x(), p.y(), p.z()});
    }
  }
  const ExactSearch exact(set);
  const BruteForce oracle(set);
  for (int k : {1, 5})
    for (double max_d : {kInf, 0.05}) {
      QueryOptions opt = options(k, max_d);
      QueryResult want, got;
      expect_oracle_and_two_threads(exact, oracle, q, opt,
                                    "k " + std::to_string(k) + " max " + std::to_string(max_d),
                                    want, got);
      computation_stats(got, q);  // non-finite queries cost nothing
    }
}

// Bases dense near the sensor (as the Helios capture: most of its points within 1 m): a group's
// walk covers its radius around the whole group's box, so there the group span shrinks. Every
// answer still equals the oracle's (k 1 and 5, a cut-off, two threads), and the distances per
// query fall well below what a fixed span costs (measured: 498 per query; 1,177 with the span
// fixed at kGroupSpanM).
TEST(ExactSearch, DenseClusterShrinksTheGroups) {
  std::mt19937 rng(29);
  std::uniform_real_distribution<double> u(0, 1);
  const int rings = 16, columns = 900;
  std::vector<float> xyz(3 * rings * columns);
  for (int r = 0; r < rings; ++r)
    for (int c = 0; c < columns; ++c) {
      const double az = 2 * M_PI * c / columns, el = (r - 7.5) * 2 * M_PI / 180;
      const double range = c % 10 == 0 ? 10 + 5 * u(rng) : 0.3 + 0.3 * u(rng);  // most within 0.6 m
      float* p = xyz.data() + 3 * (r * columns + c);
      p[0] = static_cast<float>(range * std::cos(el) * std::cos(az));
      p[1] = static_cast<float>(range * std::cos(el) * std::sin(az));
      p[2] = static_cast<float>(range * std::sin(el));
    }
  BaseFrameView v;
  v.rings = rings;
  v.columns = columns;
  v.xyz_m = xyz.data();
  const BaseSet set({v, v});  // two bases at the same pose, as the repeated Helios revolution
  std::vector<double> q;
  for (size_t i = 0; i < set.points() / 2; ++i)
    q.insert(q.end(), {set.wx()[i] + 0.01, set.wy()[i] - 0.01, set.wz()[i] + 0.005});
  const ExactSearch exact(set);
  const BruteForce oracle(set);
  for (int k : {1, 5})
    for (double max_d : {kInf, 0.2}) {
      QueryResult want, got;
      expect_oracle_and_two_threads(exact, oracle, q, options(k, max_d),
                                    "k " + std::to_string(k) + " max " + std::to_string(max_d),
                                    want, got);
      if (k == 1 && max_d == kInf) {
        const Stats st = computation_stats(got, q);
        EXPECT_LT(st.mean, 700) << st.mean;
      }
    }
}

// A carry (QueryOptions::state) answers the next query of the same points moved a little from
// the leaves collected before: ICP-like steps of a few millimetres to centimetres, then a jump
// far beyond the margin, then steps again; every answer equals the oracle's, for k 1 and 5 and
// a cut-off, on one and two threads; a carry of another engine or query count is not used.
TEST(ExactSearch, CarryAcrossSmallMovesEqualsOracle) {
  std::mt19937 rng(29);
  Sensor sensor;
  sensor.offsets = true;
  std::vector<Frame> frames;
  for (int b = 0; b < 3; ++b) frames.push_back(scan(sensor, random_pose(rng, 2.0, false), rng));
  const Frame qf = scan(sensor, random_pose(rng, 2.0, false), rng);
  std::vector<double> q0;
  add_frame_queries(qf, Eigen::Isometry3d::Identity(), q0);
  q0 = subsample(q0, 3);
  add_special_queries(frames, 1.0, 10, rng, q0);
  const size_t n = q0.size() / 3;
  const BaseSet set(views(frames));
  const ExactSearch exact(set);
  const BruteForce oracle(set);
  std::uniform_real_distribution<double> u(-1, 1);
  const std::vector<double> steps = {0.003, 0.01, 0.002, 0.03, 1.5, 0.004, 0.001, 0.02};
  for (int k : {1, 5})
    for (double max_d : {kInf, 0.3})
      for (int threads : {1, 2}) {
        QueryState carry;
        carry.follow_step = (k + threads) % 2 == 0;  // both margin rules
        carry.first_margin_m = max_d > 1 ? 0.05 : 0.0;
        std::vector<double> q = q0;
        Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
        size_t reused = 0;
        for (size_t it = 0; it <= steps.size(); ++it) {
          QueryOptions opt = options(k, max_d);
          opt.threads = threads;
          opt.state = &carry;
          QueryResult want, got;
          oracle.query(q.data(), n, opt, want);
          exact.query(q.data(), n, opt, got);
          const std::string what = "k " + std::to_string(k) + " max " + std::to_string(max_d) +
                                   " threads " + std::to_string(threads) + " step " +
                                   std::to_string(it);
          expect_same(got, want, what.c_str());
          // beyond the margin almost every group walks again (a query far from every point may not)
          if (it > 0 && steps[it - 1] > 1.0) EXPECT_GT(carry.walked, 20 * carry.reused) << what;
          reused += carry.reused;
          if (it == steps.size()) break;
          // a small rigid motion of the query set (rotation about a point near the sensor)
          Eigen::Isometry3d step = Eigen::Isometry3d::Identity();
          step.translation() =
              steps[it] * Eigen::Vector3d(u(rng), u(rng), 0.3 * u(rng)).normalized();
          step.linear() = Eigen::AngleAxisd(0.1 * steps[it] * u(rng), Eigen::Vector3d::UnitZ())
                              .toRotationMatrix();
          T = step * T;
          for (size_t i = 0; i < n; ++i) {
            const Eigen::Vector3d p = T * Eigen::Vector3d(q0[3 * i], q0[3 * i + 1], q0[3 * i + 2]);
            for (int a = 0; a < 3; ++a)
              q[3 * i + a] = std::isfinite(q0[3 * i + a]) ? p[a] : q0[3 * i + a];
          }
        }
        EXPECT_GT(reused, 0u) << "k " << k << " max " << max_d;  // small steps use the carry
      }
  // a carry from another engine, or for another number of queries, is replaced, not used
  const ExactSearch other(set);
  QueryState carry;
  carry.first_margin_m = 0.05;
  QueryOptions opt;
  opt.state = &carry;
  QueryResult want, got;
  oracle.query(q0.data(), n, opt, want);
  other.query(q0.data(), n, opt, got);
  exact.query(q0.data(), n, opt, got);
  EXPECT_EQ(carry.reused, 0u);
  expect_same(got, want, "carry of another engine");
  exact.query(q0.data(), n - 7, opt, got);
  EXPECT_EQ(carry.reused, 0u);
  exact.query(q0.data(), n - 7, opt, got);
  EXPECT_GT(carry.reused, 0u);  // the same points again: answered from the carry
  // reset() forgets what is carried (its memory is kept and written anew): the next query walks,
  // then carries again; more queries than before, into the recycled runs, stay exact
  carry.reset();
  exact.query(q0.data(), n - 7, opt, got);
  EXPECT_EQ(carry.reused, 0u);
  oracle.query(q0.data(), n - 7, QueryOptions{}, want);
  expect_same(got, want, "after reset");
  exact.query(q0.data(), n - 7, opt, got);
  EXPECT_GT(carry.reused, 0u);
  expect_same(got, want, "carried after reset");
  oracle.query(q0.data(), n, QueryOptions{}, want);
  exact.query(q0.data(), n, opt, got);
  expect_same(got, want, "recycled runs, more queries");
}

// The queries, or one query's results, in the order `perm` (position i: the original perm[i]).
std::vector<double> permuted(const std::vector<double>& q, const std::vector<size_t>& perm) {
  std::vector<double> out(q.size());
  for (size_t i = 0; i < perm.size(); ++i)
    std::copy(q.begin() + 3 * perm[i], q.begin() + 3 * perm[i] + 3, out.begin() + 3 * i);
  return out;
}
QueryResult permuted(const QueryResult& r, const std::vector<size_t>& perm) {
  QueryResult out;
  out.reset(r.n, r.k);
  for (size_t i = 0; i < perm.size(); ++i) {
    for (int s = 0; s < r.k; ++s) {
      const size_t to = i * r.k + s, from = perm[i] * r.k + s;
      out.sq_dist_m2[to] = r.sq_dist_m2[from];
      out.base[to] = r.base[from];
      out.index[to] = r.index[from];
      out.found[to] = r.found[from];
    }
    out.computations[i] = r.computations[perm[i]];
  }
  return out;
}

// How many walks of the tree (groups) a first query of q takes.
size_t walks(const ExactSearch& exact, const std::vector<double>& q) {
  QueryState state;
  QueryOptions opt;
  opt.state = &state;
  QueryResult r;
  exact.query(q.data(), q.size() / 3, opt, r);
  return state.walked;
}

// The engine walks an incoherent query set in an order of its own: any permutation of the
// queries gets the same permutation of the oracle's answers, plain, hinted, on two threads and
// across the iterations of a carry; and it forms groups of close queries in any order.
TEST(ExactSearch, PermutedQueriesGetThePermutedAnswers) {
  std::mt19937 rng(41);
  Sensor sensor;
  sensor.offsets = true;
  std::vector<Frame> frames;
  for (int b = 0; b < 3; ++b) frames.push_back(scan(sensor, random_pose(rng, 2.0, false), rng));
  const Frame qf = scan(sensor, random_pose(rng, 2.0, false), rng);
  std::vector<double> q;  // ring-major, as the frame stores them (NaN where invalid)
  add_frame_queries(qf, Eigen::Isometry3d::Identity(), q);
  add_special_queries(frames, 1.0, 10, rng, q);
  const size_t n = q.size() / 3;
  const BaseSet set(views(frames));
  const ExactSearch exact(set);
  const BruteForce oracle(set);
  std::vector<size_t> firing(n), shuffled(n);  // column by column; a random permutation
  for (size_t i = 0; i < n; ++i) shuffled[i] = i;
  std::shuffle(shuffled.begin(), shuffled.end(), rng);
  size_t at = 0;
  for (int c = 0; c < qf.columns; ++c)
    for (int r = 0; r < qf.rings; ++r) firing[at++] = static_cast<size_t>(r) * qf.columns + c;
  for (size_t i = at; i < n; ++i) firing[i] = i;  // the special queries last
  for (int k : {1, 5}) {
    QueryResult want;
    oracle.query(q.data(), n, options(k, kInf), want);
    for (const auto* perm : {&firing, &shuffled}) {
      const std::string what =
          std::string(perm == &firing ? "firing" : "shuffled") + " k " + std::to_string(k);
      const std::vector<double> qp = permuted(q, *perm);
      const QueryResult want_p = permuted(want, *perm);
      if (k == 1) {
        const size_t w = walks(exact, qp), w_scan = walks(exact, q);
        std::printf("  %s: %zu walks, scan order %zu\n", what.c_str(), w, w_scan);
        EXPECT_LT(static_cast<double>(w), 1.3 * static_cast<double>(w_scan)) << what;
      }
      for (int threads : {1, 2}) {
        QueryOptions opt = options(k, kInf);
        opt.threads = threads;
        QueryResult got;
        exact.query(qp.data(), n, opt, got);
        expect_same(got, want_p, (what + " threads " + std::to_string(threads)).c_str());
        std::vector<int32_t> hb(n), hi(n);  // the answers as hints, in the caller's order
        for (size_t i = 0; i < n; ++i) hb[i] = want_p.base[i * k], hi[i] = want_p.index[i * k];
        opt.hint_base = hb.data();
        opt.hint_index = hi.data();
        exact.query(qp.data(), n, opt, got);
        expect_same(got, want_p, (what + " hinted").c_str());
      }
    }
  }
  // a carry across small moves of the shuffled set, then the same carry given another order of
  // the same points (its slots then hold other queries: slower, still exact)
  QueryState carry;
  carry.first_margin_m = 0.05;
  QueryOptions opt = options(1, kInf);
  opt.state = &carry;
  opt.threads = 2;
  std::vector<double> qp = permuted(q, shuffled);
  size_t reused = 0;
  for (int it = 0; it < 4; ++it) {
    for (double& v : qp) v += 0.002;
    QueryResult want, got;
    oracle.query(qp.data(), n, QueryOptions{}, want);
    exact.query(qp.data(), n, opt, got);
    expect_same(got, want, ("carried shuffled, iteration " + std::to_string(it)).c_str());
    reused += carry.reused;
  }
  EXPECT_GT(reused, 0u);
  const std::vector<double> qf2 = permuted(qp, firing);
  QueryResult want, got;
  oracle.query(qf2.data(), n, QueryOptions{}, want);
  exact.query(qf2.data(), n, opt, got);
  expect_same(got, want, "carry given another order");
}

TEST(ExactSearch, TiesGoToTheLowestBaseAndIndex) {
  std::mt19937 rng(6);
  Sensor s;
  s.lens_m = 0.04;
  s.offsets = true;
  const Frame f = scan(s, random_pose(rng, 2, false), rng);
  const Frame g = scan(s, random_pose(rng, 2, false), rng);
  const std::vector<Frame> frames = {g, f, f};
  const BaseSet set(views(frames));
  std::vector<double> q;
  for (size_t i = 0; i < set.points(); i += 7)
    q.insert(q.end(), {set.wx()[i], set.wy()[i], set.wz()[i]});
  std::vector<double> around;
  add_frame_queries(f, Eigen::Isometry3d::Identity(), around);
  around = subsample(around, 9);
  q.insert(q.end(), around.begin(), around.end());
  expect_oracle_k1_k5(set, q, "ties");
}

// A base without a valid point, fewer points than k, invalid cells with finite xyz.
TEST(ExactSearch, EmptyBasesAndMoreNeighboursThanPoints) {
  std::mt19937 rng(7);
  Sensor s;
  Frame empty{4, 10, std::vector<float>(120, NAN), random_pose(rng, 2, false)};
  Frame few{2, 3, std::vector<float>(18, NAN), random_pose(rng, 2, true)};
  for (int c : {0, 2, 4}) {
    few.xyz[3 * c] = 1.0f + c;
    few.xyz[3 * c + 1] = -0.5f * c;
    few.xyz[3 * c + 2] = 0.25f;
  }
  std::vector<uint8_t> valid(6, 1);
  valid[2] = 0;  // finite but invalid: never a neighbour
  const std::vector<Frame> frames = {empty, few};
  std::vector<BaseFrameView> v = views(frames);
  v[1].valid = valid.data();
  const BaseSet set(v);
  ASSERT_EQ(set.points(), 2u);
  std::vector<double> q;
  add_special_queries(frames, 5.0, 30, rng, q);
  const size_t n = q.size() / 3;
  for (int k : {1, 3, 64})
    for (double max_d : {kInf, 1.0}) {
      QueryOptions opt = options(k, max_d);
      QueryResult want, got;
      BruteForce(set).query(q.data(), n, opt, want);
      ExactSearch(set).query(q.data(), n, opt, got);
      expect_same(got, want, "few points");
      computation_stats(got, q);
    }
  const std::vector<Frame> only_empty = {empty};
  const BaseSet none(views(only_empty));
  QueryResult got;
  ExactSearch(none).query(q.data(), n, QueryOptions{}, got);
  EXPECT_TRUE(std::all_of(got.found.begin(), got.found.end(), [](uint8_t f) { return f == 0; }));
}

// The tree's own paths: leaves cut at depth edges, far queries (whose walk opens most of the
// tree), world coordinates far from the origin (float box bounds coarser than the points'
// spacing: they must still enclose them), queries in shuffled order (the previous query's leaf,
// where a query starts, then tells nothing), tiny bases (fewer leaves than one node's fanout).
TEST(ExactSearch, FarQueriesFarFromTheOriginAndShuffled) {
  std::mt19937 rng(10);
  Sensor s;
  s.lens_m = 0.04;
  s.offsets = true;
  s.holes = 0.1;
  for (double offset_m : {0.0, 3.0e6}) {
    std::vector<Frame> frames;
    for (int b = 0; b < 3; ++b) {
      frames.push_back(scan(s, random_pose(rng, 3, b == 2), rng));
      frames.back().T_world_sensor.translation() +=
          Eigen::Vector3d(offset_m, -0.7 * offset_m, 0.01 * offset_m);
    }
    const BaseSet set(views(frames));
    std::vector<double> q;
    add_frame_queries(frames[1], Eigen::Isometry3d::Identity(), q);
    q = subsample(q, 5);
    std::uniform_real_distribution<double> u(-1, 1);
    const Eigen::Vector3d centre = frames[0].T_world_sensor.translation();
    for (int i = 0; i < 300; ++i) {  // inside the scene, far above it, and kilometres away
      const double scale = i < 100 ? 40.0 : i < 200 ? 300.0 : 5000.0;
      const Eigen::Vector3d p =
          centre + scale * Eigen::Vector3d(u(rng), u(rng), i < 100 ? 0.1 * u(rng) : u(rng));
      q.insert(q.end(), {p.x(), p.y(), p.z()});
    }
    std::vector<size_t> perm(q.size() / 3);
    for (size_t i = 0; i < perm.size(); ++i) perm[i] = i;
    std::shuffle(perm.begin(), perm.end(), rng);
    std::vector<double> shuffled;
    for (size_t i : perm) shuffled.insert(shuffled.end(), q.begin() + 3 * i, q.begin() + 3 * i + 3);
    const size_t n = q.size() / 3;
    const ExactSearch exact(set);
    for (int k : {1, 5})
      for (double max_d : {kInf, 1.0}) {
        QueryOptions opt = options(k, max_d);
        for (const std::vector<double>* qs : {&q, &shuffled}) {
          QueryResult want, got;
          BruteForce(set).query(qs->data(), n, opt, want);
          exact.query(qs->data(), n, opt, got);
          char what[96];
          std::snprintf(what, sizeof what, "offset %.0f k %d max %.1f %s", offset_m, k, max_d,
                        qs == &q ? "scan order" : "shuffled");
          expect_same(got, want, what);
        }
      }
  }
  // 1 to 20 points: one leaf, a root with fewer than kFanout leaves, two levels
  for (int points : {1, 3, 9, 20}) {
    Frame few{1, 20, std::vector<float>(60, NAN), random_pose(rng, 2, true)};
    for (int c = 0; c < points; ++c) {
      few.xyz[3 * c] = 2.0f + 0.3f * c;  // 0.3 m apart, and a depth edge every 4 points
      few.xyz[3 * c + 1] = (c % 4 == 3) ? 5.0f : 0.1f * c;
      few.xyz[3 * c + 2] = -0.5f;
    }
    const std::vector<Frame> frames = {few};
    const BaseSet set(views(frames));
    std::vector<double> q;
    add_special_queries(frames, 8.0, 50, rng, q);
    expect_oracle_k1_k5(set, q, "few points");
  }
}

// An engine rebuilt over bases it shares by key with an earlier one (the odometry's sliding
// window) answers exactly as a fresh engine, computation counts included.
TEST(ExactSearch, RebuildReusingKeyedBasesEqualsFreshEngine) {
  std::mt19937 rng(21);
  Sensor sensor;
  sensor.dropped_columns = 30;
  std::vector<Frame> frames;
  for (int b = 0; b < 4; ++b) frames.push_back(scan(sensor, random_pose(rng, 2.0, false), rng));
  std::vector<BaseFrameView> all = views(frames);
  for (size_t b = 0; b < all.size(); ++b) all[b].key = 100 + b;
  const std::vector<BaseFrameView> first(all.begin(), all.begin() + 3);  // keys 100..102
  const std::vector<BaseFrameView> next(all.begin() + 1, all.end());     // 101..103
  std::vector<double> q;
  add_frame_queries(frames[0], Eigen::Isometry3d(Eigen::Translation3d(0.05, -0.03, 0.01)), q);
  q = subsample(q, 5);
  const size_t n = q.size() / 3;
  const Engine old_engine("exact", first);
  const Engine reused("exact", next, {}, &old_engine), fresh("exact", next);
  for (double max_d : {kInf, 0.5}) {
    QueryOptions opt;
    opt.max_distance_m = max_d;
    QueryResult a, b;
    reused.query(q.data(), n, opt, a);
    fresh.query(q.data(), n, opt, b);
    expect_same(a, b, "reused vs fresh");
    EXPECT_EQ(a.computations, b.computations);
  }
  // the brute-force and k-d tree engines share the reused world points
  for (const char* m : {"brute", "kdtree"}) {
    const Engine o(m, first), r(m, next, {}, &o), f(m, next);
    QueryResult a, b;
    r.query(q.data(), n, QueryOptions{}, a);
    f.query(q.data(), n, QueryOptions{}, b);
    expect_same(a, b, m);
  }
  // a key given to another grid is refused, not trusted
  std::vector<BaseFrameView> wrong = next;
  wrong[0].columns /= 2;
  wrong[0].rings *= 2;
  EXPECT_THROW(Engine("exact", wrong, {}, &old_engine), lidarnn::Error);
}

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

// The project's case: 14,400 queries (one 16 x 900 frame) against 5 bases, one thread.
// Prints computations and times; asserts only equality with the oracle.
TEST(ExactSearch, StatsAgainstBruteForceAndKdTree) {
  std::mt19937 rng(8);
  Sensor s;
  s.lens_m = 0.04;
  s.offsets = true;
  s.dropped_columns = 40;
  std::vector<Frame> frames;
  for (int b = 0; b < 5; ++b) frames.push_back(scan(s, random_pose(rng, 3, false), rng));
  const Frame qf = scan(s, random_pose(rng, 3, false), rng);
  std::vector<double> q;
  add_frame_queries(qf, Eigen::Isometry3d::Identity(), q);
  const size_t n = q.size() / 3;
  const BaseSet set(views(frames));
  for (int k : {1, 5}) {
    QueryOptions opt;
    opt.k = k;
    QueryResult want, got, kd;
    auto t0 = std::chrono::steady_clock::now();
    BruteForce(set).query(q.data(), n, opt, want);
    const double bf_ms = ms_since(t0);
    double kd_build = 1e300, kd_query = 1e300, ex_build = 1e300, ex_query = 1e300;
    for (int rep = 0; rep < 3; ++rep) {  // best of 3
      const KdTree tree(set);
      t0 = std::chrono::steady_clock::now();
      tree.query(q.data(), n, opt, kd);
      kd_query = std::min(kd_query, ms_since(t0));
      kd_build = std::min(kd_build, tree.build_ms());
      const ExactSearch exact(set);
      t0 = std::chrono::steady_clock::now();
      exact.query(q.data(), n, opt, got);
      ex_query = std::min(ex_query, ms_since(t0));
      ex_build = std::min(ex_build, exact.build_ms());
    }
    expect_same(got, want, "stats");
    const Stats se = computation_stats(got, q), sk = computation_stats(kd, q);
    std::printf("k %d, %zu queries (%zu finite) x %zu base points:\n", k, n,
                static_cast<size_t>(std::count_if(got.computations.begin(), got.computations.end(),
                                                  [](int64_t c) { return c > 0; })),
                set.points());
    std::printf("  exact   computations mean %.1f p99 %lld max %lld; build %.2f ms query %.2f ms\n",
                se.mean, static_cast<long long>(se.p99), static_cast<long long>(se.max), ex_build,
                ex_query);
    std::printf("  kd-tree computations mean %.1f p99 %lld max %lld; build %.2f ms query %.2f ms\n",
                sk.mean, static_cast<long long>(sk.p99), static_cast<long long>(sk.max), kd_build,
                kd_query);
    std::printf(
        "  brute force %.1f ms; exact query is %.0fx faster than brute force, build+query %.1fx"
        " faster than the k-d tree's\n",
        bf_ms, bf_ms / ex_query, (kd_build + kd_query) / (ex_build + ex_query));
  }
}

}  // namespace
