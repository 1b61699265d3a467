// The paper engine's search (HA-BFNN), on organized 16 x 900 frames ray-cast here
// analytically (ground plane + walls of a room, holes), against the oracle (BruteForce).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <vector>

#include "lidarnn/error.hpp"
#include "lidarnn/nn/brute_force.hpp"
#include "lidarnn/nn/paper_search.hpp"

namespace {

using namespace lidarnn::nn;

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;
constexpr int kRings = 16, kColumns = 900;  // RS-16 at 20 Hz: 0.4 deg columns
constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

struct Frame {
  int rings = kRings, columns = kColumns;
  std::vector<float> xyz_m;
  std::vector<uint8_t> valid;
  Eigen::Isometry3d T_world_sensor = Eigen::Isometry3d::Identity();
  BaseFrameView view() const {
    return {rings, columns, xyz_m.data(), valid.data(), T_world_sensor};
  }
  size_t valid_count() const {
    size_t n = 0;
    for (uint8_t v : valid) n += v;
    return n;
  }
};

Eigen::Isometry3d pose(double x_m, double y_m, double yaw_deg) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translate(Eigen::Vector3d(x_m, y_m, 0));
  T.rotate(Eigen::AngleAxisd(yaw_deg * kDeg, Eigen::Vector3d::UnitZ()));
  return T;
}

// Sensor 1.8 m above the ground (z = -1.8 m in the world); walls x = -12 / 20 m, y = -9 / 14 m,
// 4 m high, so the upper rings see over the near walls (holes), plus `hole_fraction` dropouts.
// Rays are at column centres, ring elevations -15..+15 deg in 2 deg steps (ring 0 lowest).
Frame render(const Eigen::Isometry3d& T_world_sensor, uint32_t seed, double hole_fraction,
             double range_noise_m = 0.0) {
  constexpr double kGroundZ = -1.8, kTopZ = 2.2;
  const double walls_x[2] = {-12.0, 20.0}, walls_y[2] = {-9.0, 14.0};
  Frame f;
  f.T_world_sensor = T_world_sensor;
  f.xyz_m.assign(3 * kRings * kColumns, kNaN);
  f.valid.assign(kRings * kColumns, 0);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, 1.0);
  const Eigen::Vector3d o = T_world_sensor.translation();
  for (int ring = 0; ring < kRings; ++ring)
    for (int col = 0; col < kColumns; ++col) {
      const double w = (-15.0 + 2.0 * ring) * kDeg, a = (col + 0.5) * (360.0 / kColumns) * kDeg;
      const Eigen::Vector3d d_s(std::cos(w) * std::cos(a), -std::cos(w) * std::sin(a),
                                std::sin(w));  // azimuth clockwise
      const Eigen::Vector3d d = T_world_sensor.linear() * d_s;
      double range_m = std::numeric_limits<double>::infinity();
      if (d.z() < 0) range_m = (kGroundZ - o.z()) / d.z();
      for (int axis = 0; axis < 2; ++axis)
        for (double wall : axis == 0 ? walls_x : walls_y) {
          const double t = (wall - o[axis]) / d[axis];
          const double z = o.z() + t * d.z();
          if (t > 0 && z >= kGroundZ && z <= kTopZ && t < range_m) range_m = t;
        }
      const double r_noise = range_noise_m * noise(rng);
      if (!std::isfinite(range_m) || u(rng) < hole_fraction) continue;
      const size_t c = static_cast<size_t>(ring) * kColumns + col;
      for (int k = 0; k < 3; ++k)
        f.xyz_m[3 * c + k] = static_cast<float>((range_m + r_noise) * d_s[k]);
      f.valid[c] = 1;
    }
  return f;
}

std::vector<double> world_points(const Frame& f) {
  return PaperSearch::frame_to_world(f.xyz_m.data(), f.valid.data(), f.valid.size(),
                                     f.T_world_sensor);
}

QueryResult paper_frame(const PaperSearch& ps, const Frame& q, const QueryOptions& opt) {
  QueryResult r;
  ps.query_frame(q.xyz_m.data(), q.valid.data(), q.rings, q.columns, q.T_world_sensor, opt, r);
  return r;
}

QueryResult brute(const BaseSet& set, const std::vector<double>& q, const QueryOptions& opt) {
  QueryResult r;
  BruteForce(set).query(q.data(), q.size() / 3, opt, r);
  return r;
}

void expect_same(const QueryResult& a, const QueryResult& b) {
  ASSERT_EQ(a.n, b.n);
  ASSERT_EQ(a.k, b.k);
  for (size_t j = 0; j < a.sq_dist_m2.size(); ++j) {
    ASSERT_EQ(a.found[j], b.found[j]) << j;
    if (!a.found[j]) continue;
    ASSERT_EQ(a.sq_dist_m2[j], b.sq_dist_m2[j]) << j;  // bit for bit, not near
    ASSERT_EQ(a.base[j], b.base[j]) << j;
    ASSERT_EQ(a.index[j], b.index[j]) << j;
  }
}

// every 7th cell's world point: keeps the full walks of the tests short
std::vector<double> every_7th(const std::vector<double>& q) {
  std::vector<double> s;
  for (size_t c = 0; 3 * c < q.size(); c += 7) s.insert(s.end(), &q[3 * c], &q[3 * c] + 3);
  return s;
}

TEST(PaperSearch, PaperFullWalkEqualsBruteForce) {
  const Frame a = render(pose(0, 0, 0), 1, 0.05), b = render(pose(1.0, -0.5, 10), 2, 0.05);
  const Frame q = render(pose(0.5, 0.2, 5), 3, 0.05);
  const BaseSet set({a.view(), b.view()});
  const PaperSearch ps(set, BuildOptions{0.0, 50});  // nnt 0: no early stop
  QueryOptions opt;
  opt.threads = 2;
  const std::vector<double> qw = world_points(q);
  expect_same(paper_frame(ps, q, opt), brute(set, qw, opt));

  opt.k = 3;
  opt.max_distance_m = 0.3;  // cut-off: some queries keep fewer than 3
  const std::vector<double> qs = every_7th(qw);
  QueryResult r;
  ps.query(qs.data(), qs.size() / 3, opt, r);
  expect_same(r, brute(set, qs, opt));
  for (size_t i = 0; i < r.n; ++i)
    if (std::isfinite(qs[3 * i]))
      EXPECT_EQ(r.computations[i], PaperSearch::worst_case_computations(set));
}

TEST(PaperSearch, PaperSelfQueryFindsItselfWithinLookahead) {
  const Frame moved = render(pose(1.0, -0.5, 10), 2, 0.05), self = render(pose(0, 0, 0), 1, 0.05);
  const BaseSet set({moved.view(), self.view()});
  const PaperSearch ps(set, BuildOptions{0.2, 50});
  QueryOptions opt;
  opt.threads = 2;
  const QueryResult r = paper_frame(ps, self, opt);
  const int64_t max_computations =
      (1 + ps.build_options().lookahead) * static_cast<int64_t>(set.size());
  for (size_t c = 0; c < r.n; ++c) {
    if (!self.valid[c]) {
      EXPECT_FALSE(r.found[c]);
      EXPECT_EQ(r.computations[c], 0);
      continue;
    }
    ASSERT_TRUE(r.found[c]) << c;
    EXPECT_EQ(r.sq_dist_m2[c], 0.0) << c;
    EXPECT_EQ(r.base[c], 1) << c;
    EXPECT_EQ(r.index[c], static_cast<int32_t>(c)) << c;
    EXPECT_LE(r.computations[c], max_computations) << c;
  }
}

// Queries whose true NN is beyond the NNT can never stop early (the paper's worst case); the
// others show what the NNT buys. Both are printed.
TEST(PaperSearch, PaperRecallRisesWithLookahead) {
  const Frame a = render(pose(0, 0, 0), 1, 0.05);
  const BaseSet set({a.view()});
  const double worst = static_cast<double>(PaperSearch::worst_case_computations(set));
  constexpr double kNntM = 0.2;
  // The sensor turns clockwise, so a frame turned by -5 deg sees the scene 5 deg further along
  // its storage order (the walk finds it ahead), +5 deg behind (the walk must go round).
  for (double yaw_deg : {-5.0, 5.0}) {
    const Frame q = render(pose(0.5, 0, yaw_deg), 4, 0.05);
    QueryOptions opt;
    opt.threads = 2;
    const QueryResult truth = brute(set, world_points(q), opt);
    double previous_recall = 0, min_recall = 1;
    for (int lookahead : {10, 50, 200}) {
      const PaperSearch ps(set, BuildOptions{kNntM, lookahead});
      const QueryResult r = paper_frame(ps, q, opt);
      size_t same = 0, n = 0, n_near = 0;
      double computations = 0, computations_near = 0;
      for (size_t c = 0; c < r.n; ++c) {
        if (!q.valid[c]) continue;
        ++n;
        same += r.found[c] && r.sq_dist_m2[c] == truth.sq_dist_m2[c];
        computations += static_cast<double>(r.computations[c]);
        if (truth.sq_dist_m2[c] <= kNntM * kNntM) {
          ++n_near;
          computations_near += static_cast<double>(r.computations[c]);
        }
      }
      const double recall = static_cast<double>(same) / n, mean = computations / n;
      const double mean_near = computations_near / n_near;
      std::printf(
          "[paper] yaw %+.0f deg, 0.5 m, nnt 0.2 m, lookahead %3d: recall %.4f, mean "
          "computations %.0f = %.1f%% of brute force %.0f; the %.1f%% of queries with "
          "a NN within the NNT: %.0f = %.1f%%\n",
          yaw_deg, lookahead, recall, mean, 100 * mean / worst, worst, 100.0 * n_near / n,
          mean_near, 100 * mean_near / worst);
      EXPECT_GE(recall, previous_recall);  // a longer look-ahead visits a superset
      previous_recall = recall;
      min_recall = std::min(min_recall, recall);
      if (yaw_deg < 0) EXPECT_LT(mean_near, 0.1 * worst);
    }
    EXPECT_LT(min_recall, 1.0);  // the paper's misses are real
  }
}

// Three 2 x 8 bases of hand-placed points; the query is one cell of a 2 x 8 frame at storage
// position 2 (ring 0, column 1), so every walk starts there and round t visits position 2 + t.
TEST(PaperSearch, PaperRoundRobinAcrossThreeBases) {
  constexpr int kR = 2, kC = 8;
  const Eigen::Vector3d q(1.0, 2.0, 3.0);
  std::vector<std::vector<float>> xyz(3, std::vector<float>(3 * kR * kC));
  auto put = [&](int base, int storage, const Eigen::Vector3d& p) {
    const size_t cell = static_cast<size_t>(storage % kR) * kC + storage / kR;
    for (int k = 0; k < 3; ++k) xyz[base][3 * cell + k] = static_cast<float>(p[k]);
  };
  for (int b = 0; b < 3; ++b)
    for (int s = 0; s < kR * kC; ++s) put(b, s, q + Eigen::Vector3d(50.0 + 10 * b + s, 0, 0));
  put(2, 2 + 3, q + Eigen::Vector3d(0.1, 0, 0));   // round 3: the first NNT hit, in base 2
  put(0, 2 + 3, q + Eigen::Vector3d(0.5, 0, 0));   // round 3 too, polled before it: no hit
  put(1, 2 + 4, q + Eigen::Vector3d(0.15, 0, 0));  // round 4: look-ahead 1 of 2
  put(0, 2 + 5, q + Eigen::Vector3d(0.05, 0, 0));  // round 5: look-ahead 2 of 2, the result
  put(1, 2 + 6, q + Eigen::Vector3d(0.01, 0, 0));  // round 6: beyond the look-ahead, missed
  std::vector<BaseFrameView> views;
  for (int b = 0; b < 3; ++b)
    views.push_back({kR, kC, xyz[b].data(), nullptr, Eigen::Isometry3d::Identity()});
  const BaseSet set(views);
  const PaperSearch ps(set, BuildOptions{0.2, 2});
  std::vector<float> query_xyz(3 * kR * kC, kNaN);
  for (int k = 0; k < 3; ++k) query_xyz[3 * (0 * kC + 1) + k] = static_cast<float>(q[k]);
  QueryOptions opt;
  opt.k = 2;
  QueryResult r;
  ps.query_frame(query_xyz.data(), nullptr, kR, kC, Eigen::Isometry3d::Identity(), opt, r);
  const size_t row = 0 * kC + 1;
  EXPECT_EQ(r.computations[row], (3 + 1 + 2) * 3);  // rounds 0..3, then 2 look-ahead rounds
  EXPECT_EQ(r.base[2 * row], 0);
  EXPECT_EQ(r.index[2 * row], (7 % kR) * kC + 7 / kR);
  EXPECT_EQ(r.base[2 * row + 1], 2);  // the hit itself is second
  EXPECT_EQ(r.index[2 * row + 1], (5 % kR) * kC + 5 / kR);
  EXPECT_EQ(r.computations[0], 0);  // an invalid cell costs nothing

  const PaperSearch ps3(set, BuildOptions{0.2, 3});  // one round more reaches base 1's closer point
  ps3.query_frame(query_xyz.data(), nullptr, kR, kC, Eigen::Isometry3d::Identity(), opt, r);
  EXPECT_EQ(r.computations[row], (3 + 1 + 3) * 3);
  EXPECT_EQ(r.base[2 * row], 1);
  EXPECT_EQ(r.index[2 * row], (8 % kR) * kC + 8 / kR);
}

TEST(PaperSearch, PaperWorstCaseNoHitWalksEveryBase) {
  const Frame a = render(pose(0, 0, 0), 1, 0.05), b = render(pose(1.0, -0.5, 10), 2, 0.05);
  const Frame q = render(pose(0.5, 0.2, 5), 3, 0.05);
  const BaseSet set({a.view(), b.view()});
  const PaperSearch ps(set, BuildOptions{1e-9, 50});  // no point of a moved frame comes this close
  EXPECT_EQ(PaperSearch::worst_case_computations(set),
            static_cast<int64_t>(a.valid_count() + b.valid_count()));
  QueryOptions opt;
  opt.threads = 2;
  const std::vector<double> qs = every_7th(world_points(q));
  QueryResult r;
  ps.query(qs.data(), qs.size() / 3, opt, r);
  for (size_t i = 0; i < r.n; ++i)
    EXPECT_EQ(r.computations[i],
              std::isfinite(qs[3 * i]) ? PaperSearch::worst_case_computations(set) : 0);
  expect_same(r, brute(set, qs, opt));  // having walked everything, it is exact
}

TEST(PaperSearch, PaperBarePointsStartWhereFrameCellsStart) {
  const Frame a = render(pose(0, 0, 0), 1, 0.05), b = render(pose(0, 0, 0), 2, 0.3);
  const Frame q = render(pose(0, 0, 0), 5, 0.05, 0.05);  // same pose, other ranges and holes
  const BaseSet set({a.view(), b.view()});
  const PaperSearch ps(set, BuildOptions{0.2, 50});
  const std::vector<double> qw = world_points(q);
  for (size_t c = 0; c < q.valid.size(); ++c) {
    if (!q.valid[c]) continue;
    const int32_t own = static_cast<int32_t>((c % kColumns) * kRings + c / kColumns);
    for (size_t base = 0; base < set.size(); ++base)
      ASSERT_EQ(ps.start_position(base, &qw[3 * c]), own) << "cell " << c << " base " << base;
  }
  QueryOptions opt;
  opt.threads = 2;
  QueryResult bare;
  ps.query(qw.data(), qw.size() / 3, opt, bare);
  const QueryResult frame = paper_frame(ps, q, opt);
  expect_same(bare, frame);
  EXPECT_EQ(bare.computations, frame.computations);

  Frame small = q;
  small.columns = kColumns / 2;
  small.rings = 2 * kRings;
  EXPECT_THROW(paper_frame(ps, small, opt), lidarnn::Error);  // its storage positions differ
}

}  // namespace
